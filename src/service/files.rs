//! Every file the project reads or writes goes through here, so the layers
//! below stay free of I/O: they take text or bytes and return values or
//! errors that name the file. Writes are atomic (one writer for state
//! files, models and outputs alike).

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::config::eval::Config;
use crate::config::sitl::SitlConfig;
use crate::core::diag::SourceErrors;
use crate::core::formation::{Formation, FormationSet, SetName};
use crate::learn::model::{Model, ModelError};
use crate::mav::url::{EndpointUrl, UrlError};

/// What loading a user file can go wrong with, by exit code: a file's
/// content (2), a path that is neither file nor folder (2), a model (2).
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("{0}")]
    Source(#[from] SourceErrors),
    #[error("{0}")]
    Usage(String),
    #[error("{0}")]
    Model(#[from] ModelError),
}

/// Writes `bytes` to `path` so that a crash at any point leaves either the
/// old file or the new one: a temporary file beside it, flushed to disk,
/// renamed over it, and the directory synced.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)?;
    if let Some(dir) = path.parent() {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Atomic writes off the async threads: a thread of its own takes (path,
/// bytes) and writes each with [`write_atomic`], coalescing writes to one
/// path that queued up meanwhile (the newest wins). `finish` writes what is
/// still queued and returns how many writes failed.
pub struct BackgroundWriter {
    tx: Option<std::sync::mpsc::Sender<(PathBuf, Vec<u8>)>>,
    thread: Option<std::thread::JoinHandle<u64>>,
}

impl BackgroundWriter {
    pub fn start(name: &str) -> std::io::Result<BackgroundWriter> {
        let (tx, rx) = std::sync::mpsc::channel::<(PathBuf, Vec<u8>)>();
        let thread = std::thread::Builder::new()
            .name(format!("writer-{name}"))
            .spawn(move || {
                let mut failed = 0u64;
                while let Ok(first) = rx.recv() {
                    let mut due = std::collections::BTreeMap::new();
                    due.insert(first.0, first.1);
                    while let Ok((p, b)) = rx.try_recv() {
                        due.insert(p, b);
                    }
                    for (path, bytes) in due {
                        if let Err(e) = write_atomic(&path, &bytes) {
                            failed += 1;
                            tracing::error!(file = %path.display(), "cannot write: {e}");
                        }
                    }
                }
                failed
            })?;
        Ok(BackgroundWriter {
            tx: Some(tx),
            thread: Some(thread),
        })
    }

    /// Queues a write; returns at once.
    pub fn write(&self, path: PathBuf, bytes: Vec<u8>) {
        if let Some(tx) = &self.tx {
            let _ = tx.send((path, bytes));
        }
    }

    /// Writes everything queued, then stops the thread (blocks until done).
    pub fn finish(mut self) -> u64 {
        self.tx.take();
        self.thread.take().and_then(|t| t.join().ok()).unwrap_or(1)
    }
}

impl Drop for BackgroundWriter {
    fn drop(&mut self) {
        self.tx.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Reads a user file: (its name as errors print it, its text).
pub fn read_text(path: &Path) -> Result<(String, String), SourceErrors> {
    let origin = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => Ok((origin, text)),
        Err(e) => Err(SourceErrors::whole_file(
            origin,
            format!("cannot read: {e}"),
        )),
    }
}

/// The `*.toml` files of a directory, sorted; none is an error.
pub fn toml_files(dir: &Path) -> Result<Vec<PathBuf>, SourceErrors> {
    let origin = dir.display().to_string();
    let rd = std::fs::read_dir(dir)
        .map_err(|e| SourceErrors::whole_file(&origin, format!("cannot read directory: {e}")))?;
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(SourceErrors::whole_file(
            origin,
            "no formation (*.toml) files in this directory",
        ));
    }
    Ok(files)
}

/// One formation file; its name is the file stem.
pub fn load_formation(path: &Path) -> Result<Formation, SourceErrors> {
    let (origin, text) = read_text(path)?;
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("formation");
    Formation::from_toml_str(&origin, stem, &text)
}

/// Formation files, every error of every file at once.
pub fn load_formation_files(files: &[PathBuf]) -> Result<FormationSet, SourceErrors> {
    FormationSet::from_results(files.iter().map(|f| load_formation(f)))
}

/// Every `*.toml` file of a directory, sorted by file name.
pub fn load_formation_dir(dir: &Path) -> Result<FormationSet, SourceErrors> {
    load_formation_files(&toml_files(dir)?)
}

/// A formation set by name: `train` or `test` (from `library`, else the
/// compiled-in library), or a directory or file of formations.
pub fn formation_set(library: Option<&Path>, set: &str) -> Result<FormationSet, LoadError> {
    if let Ok(name) = set.parse::<SetName>() {
        return Ok(match library {
            Some(dir) => load_formation_dir(&dir.join(name.dir()))?,
            None => FormationSet::embedded(name)?,
        });
    }
    if let Some(made) = crate::core::generate::generated_set(set) {
        return made.map_err(LoadError::Usage);
    }
    let p = Path::new(set);
    if p.is_dir() {
        Ok(load_formation_dir(p)?)
    } else if p.is_file() {
        Ok(load_formation_files(&[p.to_path_buf()])?)
    } else {
        Err(LoadError::Usage(format!(
            "--set `{set}`: use train, test, a directory, a formation file or gen:FAMILY:SEED:COUNT"
        )))
    }
}

/// The formation library the SITL flies: the training set, the test set,
/// then the shapes for any number of vehicles (FORM_ID indexes this order,
/// as `formations list --set all` prints it; the swarm set comes last so
/// the older indices stay). `library` may also be a plain folder of
/// formation files, and a library folder without `swarm/` has no swarm set.
pub fn sitl_library(library: Option<&Path>) -> Result<FormationSet, LoadError> {
    if let Some(dir) = library {
        if !dir.join("train").is_dir() && !dir.join("test").is_dir() {
            return Ok(load_formation_dir(dir)?);
        }
    }
    let mut all = Vec::new();
    for set in library_sets(library) {
        all.extend(formation_set(library, set.dir())?.formations);
    }
    Ok(FormationSet::new(all))
}

/// The sets a library holds, in FORM_ID order.
pub fn library_sets(library: Option<&Path>) -> Vec<SetName> {
    let mut sets = vec![SetName::Train, SetName::Test];
    if library.is_none_or(|d| d.join(SetName::Swarm.dir()).is_dir()) {
        sets.push(SetName::Swarm);
    }
    sets
}

/// An endpoint URL with its `key_file` read: the one way flags and config
/// files turn endpoint text into something an endpoint task can open.
pub fn endpoint(text: &str) -> Result<EndpointUrl, UrlError> {
    let mut url: EndpointUrl = text.parse()?;
    url.resolve_key(|p| std::fs::read_to_string(p).map_err(|e| e.to_string()))?;
    Ok(url)
}

pub fn load_eval_config(path: &Path) -> Result<Config, SourceErrors> {
    let (origin, text) = read_text(path)?;
    Config::from_toml_str(&origin, &text)
}

pub fn load_sitl_config(path: &Path) -> Result<SitlConfig, SourceErrors> {
    let (origin, text) = read_text(path)?;
    SitlConfig::from_toml_str(&origin, &text)
}

pub fn load_preset(path: &Path) -> Result<crate::learn::Preset, SourceErrors> {
    let (origin, text) = read_text(path)?;
    crate::learn::Preset::from_json_str(&origin, &text)
}

pub fn load_model(path: &Path) -> Result<Model, ModelError> {
    let p = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
        path: p.clone(),
        source,
    })?;
    Model::from_bytes(&p, &bytes)
}

/// Writes a model atomically: a crash never leaves half a model.
pub fn save_model(model: &Model, path: &Path) -> anyhow::Result<()> {
    write_atomic(path, &model.to_bytes()?)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_atomic_replaces_whole_files_and_leaves_no_temporary() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("state.json");
        write_atomic(&p, b"old").unwrap();
        write_atomic(&p, b"new contents").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new contents");
        let names: Vec<_> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("state.json")]);
    }

    #[test]
    fn background_writer_writes_everything_queued_before_finish_returns() {
        let d = tempfile::tempdir().unwrap();
        let w = BackgroundWriter::start("test").unwrap();
        for k in 0..200 {
            w.write(
                d.path().join(format!("f{}", k % 7)),
                format!("{k}").into_bytes(),
            );
        }
        assert_eq!(w.finish(), 0);
        for j in 0..7 {
            // The newest write to each path wins.
            let last = (0..200).filter(|k| k % 7 == j).max().unwrap();
            let got = std::fs::read_to_string(d.path().join(format!("f{j}"))).unwrap();
            assert_eq!(got, last.to_string());
        }
        let w = BackgroundWriter::start("test").unwrap();
        w.write(d.path().join("no-such-dir").join("x"), b"x".to_vec());
        assert_eq!(w.finish(), 1, "a failed write is counted");
    }

    #[test]
    fn model_round_trips_through_the_atomic_writer() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.safetensors");
        let m = crate::learn::shipped_model(crate::core::sensors::SensorKind::Landmarks).unwrap();
        save_model(&m, &p).unwrap();
        let back = load_model(&p).unwrap();
        assert!(
            back == m,
            "the model read back differs from the one written"
        );
    }

    #[test]
    fn a_missing_file_names_itself() {
        let e = load_sitl_config(Path::new("/nonexistent/sitl.toml")).unwrap_err();
        assert_eq!(e.0[0].file, "/nonexistent/sitl.toml");
        let e = load_formation_dir(Path::new("/nonexistent")).unwrap_err();
        assert!(e.to_string().contains("cannot read directory"), "{e}");
    }
}
