//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>),
//! sans-IO: the caller injects the signing clock (10 µs units since
//! 2015-01-01, as the spec defines it), so tests and replays are exact.
//!
//! Keys: 32 bytes, from a passphrase as MAVProxy's `signing setup` and
//! pymavlink derive it (SHA-256 of the passphrase), or from a file holding
//! 64 hex digits. Per endpoint policy: `sign` (sign what we send, accept
//! unsigned), `require` (sign, and drop every incoming frame that is not
//! validly signed with our key and newer than the last from its stream),
//! or off.

use std::collections::HashMap;

use sha2::{Digest, Sha256};

use super::codec::{extra_crc, RawFrame};

pub const IFLAG_SIGNED: u8 = 0x01;
/// 2015-01-01T00:00:00Z in Unix seconds.
pub const EPOCH_2015_S: u64 = 1_420_070_400;

#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Key(pub [u8; 32]);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never print the secret.
        f.write_str("Key(..)")
    }
}

impl Key {
    pub fn from_passphrase(p: &str) -> Key {
        Key(Sha256::digest(p.as_bytes()).into())
    }

    /// 64 hex digits (whitespace around them ignored).
    pub fn from_hex(s: &str) -> Result<Key, String> {
        let s = s.trim();
        if s.len() != 64 {
            return Err(format!("a key is 64 hex digits, this has {}", s.len()));
        }
        let mut k = [0u8; 32];
        for (i, b) in k.iter_mut().enumerate() {
            *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16)
                .map_err(|_| "not hex digits".to_string())?;
        }
        Ok(Key(k))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Policy {
    /// Sign outgoing frames; accept unsigned incoming ones (still check
    /// the signed ones).
    Sign,
    /// Sign outgoing; accept only validly signed incoming frames.
    Require,
}

/// Why an incoming frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    Unsigned,
    BadSignature,
    /// Not newer than the last frame of its (link, system, component) stream.
    Replayed,
    /// A new stream whose timestamp is more than a minute older than our clock.
    Stale,
}

#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct SigningStats {
    pub signed_out: u64,
    pub accepted: u64,
    pub unsigned_accepted: u64,
    pub rejected_unsigned: u64,
    pub rejected_bad_signature: u64,
    pub rejected_replayed: u64,
    pub rejected_stale: u64,
}

fn signature(key: &Key, signed_frame_without_sig: &[u8]) -> [u8; 6] {
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(signed_frame_without_sig);
    let d = h.finalize();
    let mut s = [0u8; 6];
    s.copy_from_slice(&d[..6]);
    s
}

/// One endpoint's signing state.
pub struct Signing {
    key: Key,
    pub policy: Policy,
    link_id: u8,
    /// Our clock: never goes back, never repeats.
    timestamp: u64,
    streams: HashMap<(u8, u8, u8), u64>,
    pub stats: SigningStats,
}

impl Signing {
    pub fn new(key: Key, policy: Policy, link_id: u8) -> Signing {
        Signing {
            key,
            policy,
            link_id,
            timestamp: 0,
            streams: HashMap::new(),
            stats: SigningStats::default(),
        }
    }

    /// The last timestamp used or seen (10 µs units since 2015).
    pub fn timestamp(&self) -> u64 {
        self.timestamp
    }

    /// Moves the clock to `now` (10 µs units since 2015) if that is later.
    /// Also how a restart starts from the floor it stored (timestamps must
    /// keep increasing across restarts, whatever the wall clock says).
    pub fn tick(&mut self, now: u64) {
        self.timestamp = self.timestamp.max(now);
    }

    /// Signs an unsigned MAVLink 2 frame (flag set, CRC recomputed, link
    /// id, timestamp and signature appended). Signed frames (forwarded from
    /// elsewhere: their signature covers them) and MAVLink 1 frames (which
    /// cannot be signed) are returned unchanged.
    pub fn sign(&mut self, frame: &[u8], now: u64) -> Vec<u8> {
        if frame.len() < 12 || frame[0] != 0xFD || frame[2] & IFLAG_SIGNED != 0 {
            return frame.to_vec();
        }
        let len = frame[1] as usize;
        if frame.len() != 12 + len {
            return frame.to_vec();
        }
        let msgid = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
        let Some(extra) = extra_crc(msgid) else {
            return frame.to_vec();
        };
        self.tick(now);
        self.timestamp += 1; // each frame its own timestamp
        let mut f = Vec::with_capacity(frame.len() + 13);
        f.extend_from_slice(&frame[..10 + len]);
        f[2] |= IFLAG_SIGNED;
        let crc = ::mavlink::calculate_crc(&f[1..], extra);
        f.extend_from_slice(&crc.to_le_bytes());
        f.push(self.link_id);
        f.extend_from_slice(&self.timestamp.to_le_bytes()[..6]);
        let s = signature(&self.key, &f);
        f.extend_from_slice(&s);
        self.stats.signed_out += 1;
        f
    }

    /// Checks an incoming frame under the policy.
    pub fn check(&mut self, f: &RawFrame, now: u64) -> Result<(), Reject> {
        self.tick(now);
        if !f.signed {
            return match self.policy {
                Policy::Sign => {
                    self.stats.unsigned_accepted += 1;
                    Ok(())
                }
                Policy::Require => {
                    self.stats.rejected_unsigned += 1;
                    Err(Reject::Unsigned)
                }
            };
        }
        let b = &f.bytes;
        let n = b.len();
        let (body, sig) = b.split_at(n - 6);
        let link = body[n - 13];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&body[n - 12..n - 6]);
        let ts = u64::from_le_bytes(ts);
        // Constant time: how long a refusal takes must not tell an attacker
        // how many leading bytes of a forged signature were right.
        if !bool::from(subtle::ConstantTimeEq::ct_eq(
            &signature(&self.key, body)[..],
            sig,
        )) {
            self.stats.rejected_bad_signature += 1;
            return Err(Reject::BadSignature);
        }
        let stream = (link, f.sysid, f.compid);
        match self.streams.get(&stream) {
            Some(&last) if ts <= last => {
                self.stats.rejected_replayed += 1;
                return Err(Reject::Replayed);
            }
            // Against the wall clock, not our own timestamp: that may run
            // ahead (a restored floor, a peer's fast clock) and would make
            // fresh streams look stale.
            None if ts + 60 * 100_000 < now => {
                self.stats.rejected_stale += 1;
                return Err(Reject::Stale);
            }
            _ => {}
        }
        self.streams.insert(stream, ts);
        self.timestamp = self.timestamp.max(ts);
        self.stats.accepted += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mav::codec::{self, parse_datagram, ParseStats};
    use ::mavlink::dialects::common::*;

    fn hb(seq: u8) -> Vec<u8> {
        codec::encode(
            ::mavlink::MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: seq,
            },
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        )
    }

    fn parse(b: &[u8]) -> RawFrame {
        let mut v = parse_datagram(b, &mut ParseStats::default());
        assert_eq!(v.len(), 1);
        v.remove(0)
    }

    #[test]
    fn passphrase_key_is_sha256_as_mavproxy_derives_it() {
        // sha256("swarmgate")
        let k = Key::from_passphrase("swarmgate");
        let hex: String = k.0.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(Key::from_hex(&hex).unwrap(), k);
        assert_eq!(&hex[..8], "f348524d", "{hex}");
        assert!(Key::from_hex("abc").is_err());
    }

    #[test]
    fn signed_frames_verify_and_replays_wrong_keys_and_unsigned_are_refused() {
        let k = Key::from_passphrase("secret");
        let mut tx = Signing::new(k, Policy::Require, 3);
        let mut rx = Signing::new(k, Policy::Require, 0);
        let now = 100_000_000_000;
        let a = tx.sign(&hb(0), now);
        let fa = parse(&a);
        assert!(fa.signed && fa.decode().is_ok(), "still a valid frame");
        assert_eq!(rx.check(&fa, now), Ok(()));
        assert_eq!(rx.check(&fa, now), Err(Reject::Replayed));
        let b = tx.sign(&hb(1), now);
        assert_eq!(rx.check(&parse(&b), now), Ok(()));
        let mut other = Signing::new(Key::from_passphrase("wrong"), Policy::Require, 3);
        let c = other.sign(&hb(2), now);
        assert_eq!(rx.check(&parse(&c), now), Err(Reject::BadSignature));
        assert_eq!(rx.check(&parse(&hb(3)), now), Err(Reject::Unsigned));
        // A tampered payload byte fails the signature (CRC fixed up too).
        let mut t = tx.sign(&hb(4), now);
        t[10] ^= 1;
        let extra = codec::extra_crc(0).unwrap();
        let len = t[1] as usize;
        let crc = ::mavlink::calculate_crc(&t[1..10 + len], extra);
        t[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
        assert_eq!(rx.check(&parse(&t), now), Err(Reject::BadSignature));
        // Sign policy: unsigned accepted, bad signatures still refused.
        let mut lax = Signing::new(k, Policy::Sign, 0);
        assert_eq!(lax.check(&parse(&hb(5)), now), Ok(()));
        assert_eq!(lax.check(&parse(&c), now), Err(Reject::BadSignature));
        // A new stream a day old is stale.
        let mut old = Signing::new(k, Policy::Require, 9);
        let d = old.sign(&hb(6), now - 8_640_000_000);
        assert_eq!(rx.check(&parse(&d), now), Err(Reject::Stale));
        assert_eq!(rx.stats.accepted, 2);
    }

    #[test]
    fn timestamps_never_repeat_or_go_back() {
        let mut s = Signing::new(Key([7; 32]), Policy::Sign, 0);
        let ts = |f: &[u8]| {
            let n = f.len();
            let mut b = [0u8; 8];
            b[..6].copy_from_slice(&f[n - 12..n - 6]);
            u64::from_le_bytes(b)
        };
        let a = ts(&s.sign(&hb(0), 500));
        let b = ts(&s.sign(&hb(1), 500));
        let c = ts(&s.sign(&hb(2), 100)); // the clock stepped back
        assert!(a < b && b < c, "{a} {b} {c}");
    }
}
