//! An endpoint's MAVLink signing: the sans-IO machine of `mav::signing`
//! with the wall clock (read here, in the service) and the lease that
//! keeps signing timestamps increasing across restarts.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use super::Outbound;
use crate::mav::codec::{ParseStats, RawFrame};
use crate::mav::signing::{Reject, Signing, EPOCH_2015_S};

/// The signing clock: 10 µs units since 2015-01-01 (the MAVLink signing
/// timestamp). The wall clock is read here, in the service, never in the
/// sans-IO signing machine.
fn signing_clock() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| (d.as_micros() as u64 / 10).saturating_sub(EPOCH_2015_S * 100_000))
        .unwrap_or(0)
}

/// Signing timestamps used so far, kept across restarts: the MAVLink
/// signing spec wants a peer's timestamps to keep increasing, and the wall
/// clock alone does not promise that (it may step back, and a busy link
/// signs faster than 10 µs per frame, running ahead of it). With a state
/// directory, a timestamp is only used once a floor above it is on disk
/// (written ahead by [`LEASE`], so about one write per 10 s of signing);
/// a restart, even after a crash, starts from that floor.
pub struct SigningLease {
    path: Option<PathBuf>,
    until: u64,
}

/// How far ahead the stored floor is written (10 s in 10 µs units).
const LEASE: u64 = 1_000_000;

#[derive(serde::Serialize, serde::Deserialize)]
struct LeaseFile {
    /// No timestamp at or above this was used before the restart.
    signing_timestamp_floor: u64,
}

impl SigningLease {
    /// In memory only (no state directory): timestamps follow the wall clock.
    pub fn memory() -> Arc<Mutex<SigningLease>> {
        Arc::new(Mutex::new(SigningLease {
            path: None,
            until: 0,
        }))
    }

    /// `DIR/signing.json`, read now; a damaged file stops the start (a
    /// guessed floor could reuse timestamps).
    pub fn open(dir: &std::path::Path) -> anyhow::Result<Arc<Mutex<SigningLease>>> {
        let path = dir.join("signing.json");
        let until = match std::fs::read_to_string(&path) {
            Ok(t) => {
                serde_json::from_str::<LeaseFile>(&t)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
                    .signing_timestamp_floor
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => 0,
            Err(e) => anyhow::bail!("{}: {e}", path.display()),
        };
        Ok(Arc::new(Mutex::new(SigningLease {
            path: Some(path),
            until,
        })))
    }

    /// The floor a restarted endpoint's timestamps start from.
    pub fn floor(&self) -> u64 {
        self.until
    }

    /// Called before a frame signed with `ts` leaves: moves the stored
    /// floor past it first.
    fn cover(&mut self, ts: u64) {
        let Some(path) = &self.path else { return };
        if ts < self.until {
            return;
        }
        let until = ts + LEASE;
        let json = serde_json::to_string(&LeaseFile {
            signing_timestamp_floor: until,
        })
        .unwrap_or_default();
        match crate::service::files::write_atomic(path, json.as_bytes()) {
            Ok(()) => self.until = until,
            // Still sign (the link matters more), but say so: after a
            // restart these timestamps could repeat.
            Err(e) => {
                tracing::error!(file = %path.display(), "cannot store the signing timestamp: {e}")
            }
        }
    }
}

/// One endpoint's signing: the sans-IO machine, the wall clock and the
/// shared lease. Behind a mutex because a `tcpin` endpoint's connections
/// each read in their own task and share the endpoint's streams.
pub struct EpSigning {
    sg: Signing,
    lease: Arc<Mutex<SigningLease>>,
}

impl EpSigning {
    pub(super) fn new(
        key: crate::mav::signing::Key,
        policy: crate::mav::signing::Policy,
        link_id: u8,
        lease: Arc<Mutex<SigningLease>>,
    ) -> EpSigning {
        let mut sg = Signing::new(key, policy, link_id);
        sg.tick(lease.lock().map(|l| l.floor()).unwrap_or(0));
        EpSigning { sg, lease }
    }

    fn sign(&mut self, bytes: &Arc<[u8]>) -> Arc<[u8]> {
        let out: Arc<[u8]> = self.sg.sign(bytes, signing_clock()).into();
        if let Ok(mut l) = self.lease.lock() {
            l.cover(self.sg.timestamp());
        }
        out
    }

    /// Drops what the policy refuses, counting why. Refused frames go no
    /// further: not to the vehicles, not forwarded, and the peer is not
    /// learnt from them.
    fn filter(&mut self, frames: &mut Vec<RawFrame>, stats: &mut ParseStats) {
        let now = signing_clock();
        let sg = &mut self.sg;
        frames.retain(|f| match sg.check(f, now) {
            Ok(()) => true,
            Err(Reject::Unsigned) => {
                stats.unsigned_rejected += 1;
                false
            }
            Err(Reject::BadSignature) => {
                stats.bad_signature += 1;
                false
            }
            Err(Reject::Replayed | Reject::Stale) => {
                stats.replayed += 1;
                false
            }
        });
    }
}

pub(super) type SharedSigning = Option<Arc<Mutex<EpSigning>>>;

pub(super) fn sign_all(signing: &SharedSigning, m: &mut Outbound) {
    if signing.is_some() {
        m.frames
            .iter_mut()
            .for_each(|b| *b = sign_out(signing, b.clone()));
    }
}

fn sign_out(signing: &SharedSigning, bytes: Arc<[u8]>) -> Arc<[u8]> {
    match signing {
        Some(s) => match s.lock() {
            Ok(mut s) => s.sign(&bytes),
            Err(_) => bytes,
        },
        None => bytes,
    }
}

pub(super) fn filter_in(
    signing: &SharedSigning,
    frames: &mut Vec<RawFrame>,
    stats: &mut ParseStats,
) {
    if let Some(s) = signing {
        match s.lock() {
            Ok(mut s) => s.filter(frames, stats),
            // A poisoned lock cannot vouch for anything: refuse all.
            Err(_) => {
                stats.bad_signature += frames.len() as u64;
                frames.clear();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mav::signing::{Key, Policy};

    fn hb() -> Arc<[u8]> {
        crate::mav::codec::encode(
            ::mavlink::MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            },
            &::mavlink::dialects::common::MavMessage::HEARTBEAT(Default::default()),
        )
        .into()
    }

    fn ts(f: &[u8]) -> u64 {
        let n = f.len();
        let mut b = [0u8; 8];
        b[..6].copy_from_slice(&f[n - 12..n - 6]);
        u64::from_le_bytes(b)
    }

    #[test]
    fn signing_timestamps_increase_across_restarts_even_after_a_crash() {
        let dir = std::env::temp_dir().join(format!("swarmgate-lease-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (key, policy) = (Key([3; 32]), Policy::Sign);
        // A burst far faster than 10 µs per frame runs ahead of the wall
        // clock; then the process dies without any shutdown step.
        let mut last = 0;
        {
            let lease = SigningLease::open(&dir).unwrap();
            let mut s = EpSigning::new(key, policy, 0, lease.clone());
            for _ in 0..200_000 {
                last = ts(&s.sign(&hb()));
            }
            assert!(
                lease.lock().unwrap().floor() > last,
                "the floor on disk covers every timestamp used"
            );
        }
        let lease = SigningLease::open(&dir).unwrap();
        assert!(lease.lock().unwrap().floor() > last);
        let mut s = EpSigning::new(key, policy, 0, lease);
        let first = ts(&s.sign(&hb()));
        assert!(first > last, "restart went back: {first} <= {last}");
        // A damaged file stops the start rather than guessing.
        std::fs::write(dir.join("signing.json"), "{").unwrap();
        let e = SigningLease::open(&dir).err().expect("refused").to_string();
        assert!(e.contains("signing.json"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
