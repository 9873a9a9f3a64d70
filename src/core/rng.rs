//! Seed derivation: one master seed, one independent stream per purpose and
//! index (episode, vehicle, ...), so adding a consumer never shifts another's
//! random numbers and runs reproduce bit for bit on any platform.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// SplitMix64 finaliser: a well-mixed 64-bit hash of its input.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed for stream (`purpose`, `index`) under `master`.
pub fn derive(master: u64, purpose: &str, index: u64) -> u64 {
    let mut h = mix(master);
    for b in purpose.bytes() {
        h = mix(h ^ b as u64);
    }
    mix(h ^ mix(index))
}

/// A portable, seedable generator (ChaCha8: same stream on every platform
/// and rand version, unlike `StdRng`).
pub fn stream(master: u64, purpose: &str, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive(master, purpose, index))
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn streams_are_distinct_and_stable() {
        assert_ne!(derive(1, "spawn", 0), derive(1, "spawn", 1));
        assert_ne!(derive(1, "spawn", 0), derive(1, "policy", 0));
        assert_ne!(derive(1, "spawn", 0), derive(2, "spawn", 0));
        assert_eq!(derive(7, "x", 3), derive(7, "x", 3));
    }
}
