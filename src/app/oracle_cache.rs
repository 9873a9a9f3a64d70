//! A cache of oracle episodes (`eval --oracle-cache DIR`), so a benchmark
//! over a hundred formations pays for the oracle's search once.
//!
//! The oracle is deterministic: its episode depends only on the slot track
//! it is given, the simulation and evaluation settings, its hold schedule
//! and the episode seed. The cache key is exactly that: a 64-bit FNV-1a
//! hash of every sampled slot position (bit for bit), the settings and
//! [`ORACLE_REVISION`], one JSON file per key; inside it, one entry per
//! (schedule, episode seed). A formation whose file changes in any way that
//! moves a slot gets a new key; renaming a file keeps it.

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::app::eval::EpisodeStats;
use crate::config::eval::EvalSettings;
use crate::core::env::PreparedFormation;
use crate::core::sim::SimParams;
use crate::service::files;

/// Bumped whenever the oracle's planner would choose differently, so old
/// entries are never read for a new planner.
pub const ORACLE_REVISION: u32 = 4;

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Cached {
    mean_return: f64,
    vehicle_returns: Vec<f64>,
    tracking_error: Option<f64>,
    reach_times: Vec<Option<f64>>,
    #[serde(default)]
    min_separation: Option<f64>,
}

#[derive(Debug, Default, Serialize, Deserialize)]
struct CacheFile {
    formation: String,
    revision: u32,
    entries: BTreeMap<String, Cached>,
}

/// The cache directory and what has been read from or added to it.
pub struct OracleCache {
    dir: PathBuf,
    files: Mutex<HashMap<u64, (CacheFile, bool)>>,
}

fn fnv(h: &mut u64, bytes: &[u8]) {
    for b in bytes {
        *h ^= u64::from(*b);
        *h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
}

/// The key of one prepared formation under these settings.
pub fn key(pf: &PreparedFormation, params: &SimParams, settings: &EvalSettings) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    fnv(&mut h, &ORACLE_REVISION.to_le_bytes());
    // Debug prints every field, and f64s exactly (shortest round trip).
    fnv(&mut h, format!("{params:?}|{settings:?}").as_bytes());
    let t = &pf.track;
    fnv(&mut h, &(t.slots as u64).to_le_bytes());
    fnv(&mut h, &(t.len as u64).to_le_bytes());
    for i in 0..t.slots {
        for p in t.path(i) {
            fnv(&mut h, &p.x.to_bits().to_le_bytes());
            fnv(&mut h, &p.y.to_bits().to_le_bytes());
        }
    }
    h
}

fn entry(setting: &str, seed: u64) -> String {
    format!("{setting}/{seed}")
}

impl OracleCache {
    pub fn new(dir: PathBuf) -> OracleCache {
        OracleCache {
            dir,
            files: Mutex::new(HashMap::new()),
        }
    }

    fn path(&self, key: u64) -> PathBuf {
        self.dir.join(format!("{key:016x}.json"))
    }

    fn with_file<T>(&self, key: u64, f: impl FnOnce(&mut (CacheFile, bool)) -> T) -> T {
        let mut files = self.files.lock().unwrap_or_else(|e| e.into_inner());
        let slot = files.entry(key).or_insert_with(|| {
            // A missing, unreadable or stale file is an empty one: the
            // cache only ever saves work, it never changes a figure.
            let loaded = files::read_text(&self.path(key))
                .ok()
                .and_then(|(_, t)| serde_json::from_str::<CacheFile>(&t).ok())
                .filter(|c| c.revision == ORACLE_REVISION)
                .unwrap_or_default();
            (loaded, false)
        });
        f(slot)
    }

    /// A stored episode, if there is one.
    pub fn get(&self, key: u64, setting: &str, seed: u64) -> Option<EpisodeStats> {
        self.with_file(key, |(c, _)| {
            c.entries.get(&entry(setting, seed)).map(|e| EpisodeStats {
                mean_return: e.mean_return,
                vehicle_returns: e.vehicle_returns.clone(),
                tracking_error: e.tracking_error.unwrap_or(f64::NAN),
                reach_times: e.reach_times.clone(),
                min_separation: e.min_separation.unwrap_or(f64::NAN),
                flown: None,
            })
        })
    }

    pub fn put(&self, key: u64, formation: &str, setting: &str, seed: u64, st: &EpisodeStats) {
        self.with_file(key, |(c, dirty)| {
            c.formation = formation.to_string();
            c.revision = ORACLE_REVISION;
            c.entries.insert(
                entry(setting, seed),
                Cached {
                    mean_return: st.mean_return,
                    vehicle_returns: st.vehicle_returns.clone(),
                    tracking_error: st.tracking_error.is_finite().then_some(st.tracking_error),
                    reach_times: st.reach_times.clone(),
                    min_separation: st.min_separation.is_finite().then_some(st.min_separation),
                },
            );
            *dirty = true;
        })
    }

    /// Writes every file that gained entries; returns how many.
    pub fn save(&self) -> anyhow::Result<usize> {
        let files = self.files.lock().unwrap_or_else(|e| e.into_inner());
        let mut n = 0;
        for (key, (c, dirty)) in files.iter() {
            if *dirty {
                std::fs::create_dir_all(&self.dir)?;
                files::write_atomic(&self.path(*key), serde_json::to_string(c)?.as_bytes())?;
                n += 1;
            }
        }
        Ok(n)
    }
}
