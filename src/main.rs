//! The `swarmgate` binary: parse flags, set up logging, hand over to the library.

use clap::Parser;

fn main() {
    let cli = swarmgate::app::cli::Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_new(&cli.log_level).unwrap_or_else(|_| {
        eprintln!(
            "error: --log-level `{}` is not a valid filter",
            cli.log_level
        );
        std::process::exit(2);
    });
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // Colour codes only for a person at a terminal, not in files or CI logs.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    if let Err(e) = swarmgate::app::cli::run(cli) {
        eprintln!("error: {e}");
        std::process::exit(e.exit_code());
    }
}
