//! The one integration test binary (ripgrep style): the CLI as a user runs
//! it, plus property tests of the loaders. Helpers dump the command, stdout
//! and stderr on failure.

mod cli;
mod demos;
mod ensembles;
mod fence;
mod gateway;
mod gcs_client;
mod groups;
mod heldout;
mod invariance;
mod lossy;
mod networks;
mod props;
mod results;
mod rollout;
mod scripts;
mod setpoints;
mod swarm;
mod swarm_flight;
mod tidy;
mod udp;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_swarmgate"))
}

pub struct Run {
    pub cmd: String,
    pub out: Output,
}

impl Run {
    pub fn stdout(&self) -> String {
        String::from_utf8_lossy(&self.out.stdout).into_owned()
    }
    pub fn stderr(&self) -> String {
        String::from_utf8_lossy(&self.out.stderr).into_owned()
    }
    pub fn code(&self) -> i32 {
        self.out.status.code().unwrap_or(-1)
    }
    fn dump(&self) -> String {
        format!(
            "command: {}\nexit: {:?}\n--- stdout\n{}\n--- stderr\n{}",
            self.cmd,
            self.out.status,
            self.stdout(),
            self.stderr()
        )
    }
    pub fn ok(self) -> Run {
        assert!(
            self.out.status.success(),
            "expected success\n{}",
            self.dump()
        );
        self
    }
    pub fn fails_with(self, code: i32) -> Run {
        assert_eq!(self.code(), code, "wrong exit code\n{}", self.dump());
        self
    }
    pub fn stderr_has(self, needle: &str) -> Run {
        assert!(
            self.stderr().contains(needle),
            "stderr lacks {needle:?}\n{}",
            self.dump()
        );
        self
    }
    pub fn stdout_has(self, needle: &str) -> Run {
        assert!(
            self.stdout().contains(needle),
            "stdout lacks {needle:?}\n{}",
            self.dump()
        );
        self
    }
}

pub fn run(args: &[&str]) -> Run {
    run_in(args, None)
}

pub fn run_in(args: &[&str], dir: Option<&Path>) -> Run {
    let mut c = bin();
    c.args(args);
    if let Some(d) = dir {
        c.current_dir(d);
    }
    let out = c.output().expect("spawn swarmgate");
    Run {
        cmd: format!("swarmgate {}", args.join(" ")),
        out,
    }
}

pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// `swarmgate train` of a preset file for 4 episodes, validating every 2,
/// into `d/NAME.safetensors` (with `extra` flags); the model's path.
pub fn train_small(d: &Path, preset: &Path, name: &str, seed: &str, extra: &[&str]) -> PathBuf {
    let out = d.join(format!("{name}.safetensors"));
    let mut args = vec![
        "train",
        "--preset",
        preset.to_str().unwrap(),
        "--episodes",
        "4",
        "--seed",
        seed,
        "--validate-every",
        "2",
        "--validation-seeds",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    run(&args)
        .ok()
        .stdout_has("trained small / localization: 4 episodes");
    out
}
