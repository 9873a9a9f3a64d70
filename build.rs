//! Compiles the shipped formation library into the binary so `swarmgate`
//! runs on its defaults from any directory (embedded defaults: no file needed at run time).
use std::{env, fs, path::Path};

fn main() {
    let root = env::var("CARGO_MANIFEST_DIR").unwrap();
    let mut out = String::from("pub static EMBEDDED_FORMATIONS: &[(&str, &str, &str)] = &[\n");
    for set in ["train", "test", "swarm"] {
        let dir = Path::new(&root).join("formations").join(set);
        println!("cargo:rerun-if-changed={}", dir.display());
        let mut files: Vec<_> = fs::read_dir(&dir)
            .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).collect())
            .unwrap_or_default();
        files.retain(|p: &std::path::PathBuf| p.extension().is_some_and(|x| x == "toml"));
        files.sort();
        for f in files {
            println!("cargo:rerun-if-changed={}", f.display());
            let name = f.file_name().unwrap().to_string_lossy().to_string();
            out.push_str(&format!(
                "    ({set:?}, {name:?}, include_str!({:?})),\n",
                f.display().to_string()
            ));
        }
    }
    out.push_str("];\n");
    fs::write(
        Path::new(&env::var("OUT_DIR").unwrap()).join("embedded_formations.rs"),
        out,
    )
    .unwrap();
}
