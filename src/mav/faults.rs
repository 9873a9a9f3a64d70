//! Seeded fault injection for one direction of a UDP endpoint (sans-IO):
//! loss, fixed delay plus jitter, duplication and reordering, so tests can
//! show that the protocols' retries carry missions, parameters and commands
//! through a bad link, reproducibly. Enabled per endpoint with a query
//! string: `udpin:127.0.0.1:14550?loss=0.3&delay_ms=20&jitter_ms=10&dup=0.05&reorder=0.1&seed=7`.

use std::collections::BTreeMap;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Longest a reordered packet waits for the one it swaps with, µs.
const HOLD_US: u64 = 20_000;

/// Probabilities in parts per million (so the spec is `Eq` and `Hash`, as
/// endpoint addresses are).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FaultSpec {
    pub loss_ppm: u32,
    pub dup_ppm: u32,
    pub reorder_ppm: u32,
    pub delay_us: u64,
    pub jitter_us: u64,
    pub seed: u64,
}

impl FaultSpec {
    /// Parses `loss=0.3&delay_ms=20&...`; the error names the key.
    pub fn parse(q: &str) -> Result<FaultSpec, String> {
        let mut f = FaultSpec::default();
        for kv in q.split('&').filter(|s| !s.is_empty()) {
            let (k, v) = kv
                .split_once('=')
                .ok_or(format!("`{kv}` is not KEY=VALUE"))?;
            let prob = || -> Result<u32, String> {
                let p: f64 = v
                    .parse()
                    .map_err(|_| format!("{k}: `{v}` is not a number"))?;
                if !(0.0..=1.0).contains(&p) {
                    return Err(format!("{k}: {v} is not a probability in 0..1"));
                }
                Ok((p * 1e6).round() as u32)
            };
            let ms = || -> Result<u64, String> {
                let t: f64 = v
                    .parse()
                    .map_err(|_| format!("{k}: `{v}` is not a number"))?;
                if !(0.0..=60_000.0).contains(&t) {
                    return Err(format!("{k}: {v} ms is outside 0..60000"));
                }
                Ok((t * 1000.0).round() as u64)
            };
            match k {
                "loss" => f.loss_ppm = prob()?,
                "dup" => f.dup_ppm = prob()?,
                "reorder" => f.reorder_ppm = prob()?,
                "delay_ms" => f.delay_us = ms()?,
                "jitter_ms" => f.jitter_us = ms()?,
                "seed" => {
                    f.seed = v
                        .parse()
                        .map_err(|_| format!("seed: `{v}` is not an integer"))?
                }
                _ => {
                    return Err(format!(
                        "unknown fault `{k}` (loss, dup, reorder, delay_ms, jitter_ms, seed)"
                    ))
                }
            }
        }
        Ok(f)
    }

    pub fn query(&self) -> String {
        format!(
            "loss={}&dup={}&reorder={}&delay_ms={}&jitter_ms={}&seed={}",
            self.loss_ppm as f64 / 1e6,
            self.dup_ppm as f64 / 1e6,
            self.reorder_ppm as f64 / 1e6,
            self.delay_us as f64 / 1000.0,
            self.jitter_us as f64 / 1000.0,
            self.seed
        )
    }
}

#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct FaultStats {
    pub packets: u64,
    pub dropped: u64,
    pub duplicated: u64,
    pub reordered: u64,
}

/// One direction of a faulty link: packets go in with `push(now)`, come out
/// with `pop_due(now)` once their delay has passed.
pub struct Faults<T> {
    spec: FaultSpec,
    rng: ChaCha8Rng,
    /// Release time -> packets (a counter keeps equal times in order).
    queue: BTreeMap<(u64, u64), T>,
    n: u64,
    /// A packet held back to go out after the next one (or at this time,
    /// µs, if no next one comes).
    held: Option<(u64, T)>,
    pub stats: FaultStats,
}

impl<T: Clone> Faults<T> {
    /// `stream` separates the two directions of one endpoint.
    pub fn new(spec: FaultSpec, stream: u64) -> Faults<T> {
        Faults {
            spec,
            rng: crate::core::rng::stream(spec.seed, "faults", stream),
            queue: BTreeMap::new(),
            n: 0,
            held: None,
            stats: FaultStats::default(),
        }
    }

    fn chance(&mut self, ppm: u32) -> bool {
        ppm > 0 && self.rng.random_range(0..1_000_000) < ppm
    }

    fn enqueue(&mut self, now: u64, p: T) {
        let jitter = if self.spec.jitter_us > 0 {
            self.rng.random_range(0..=self.spec.jitter_us)
        } else {
            0
        };
        self.n += 1;
        self.queue
            .insert((now + self.spec.delay_us + jitter, self.n), p);
    }

    pub fn push(&mut self, now: u64, p: T) {
        self.stats.packets += 1;
        if self.chance(self.spec.loss_ppm) {
            self.stats.dropped += 1;
            return;
        }
        let dup = self.chance(self.spec.dup_ppm);
        if self.held.is_none() && self.chance(self.spec.reorder_ppm) {
            // Swapped with the next packet.
            self.stats.reordered += 1;
            self.held = Some((now + self.spec.delay_us + HOLD_US, p));
            return;
        }
        if dup {
            self.stats.duplicated += 1;
            self.enqueue(now, p.clone());
        }
        self.enqueue(now, p);
        if let Some((_, h)) = self.held.take() {
            self.enqueue(now, h);
        }
    }

    /// The next packet whose time has come.
    pub fn pop_due(&mut self, now: u64) -> Option<T> {
        if self.held.as_ref().is_some_and(|h| h.0 <= now) {
            return self.held.take().map(|h| h.1);
        }
        let (&k, _) = self.queue.iter().next()?;
        if k.0 > now {
            return None;
        }
        self.queue.remove(&k)
    }

    /// When the next packet is due (None: nothing queued).
    pub fn next_due(&self) -> Option<u64> {
        let q = self.queue.keys().next().map(|k| k.0);
        let h = self.held.as_ref().map(|h| h.0);
        q.into_iter().chain(h).min()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(spec: &str, n: u32) -> (Vec<(u64, u32)>, FaultStats) {
        let mut f = Faults::new(FaultSpec::parse(spec).unwrap(), 0);
        let mut out = vec![];
        for i in 0..n {
            let now = i as u64 * 1000;
            f.push(now, i);
            while let Some(p) = f.pop_due(now) {
                out.push((now, p));
            }
        }
        while let Some(t) = f.next_due() {
            while let Some(p) = f.pop_due(t) {
                out.push((t, p));
            }
        }
        (out, f.stats)
    }

    #[test]
    fn loss_rate_and_seed_determinism() {
        let (a, s) = run("loss=0.3&seed=5", 20_000);
        let rate = s.dropped as f64 / s.packets as f64;
        assert!((rate - 0.3).abs() < 0.015, "{rate}");
        assert_eq!(a.len() as u64, s.packets - s.dropped);
        assert_eq!(run("loss=0.3&seed=5", 20_000).0, a);
        assert_ne!(run("loss=0.3&seed=6", 20_000).0, a);
    }

    #[test]
    fn delay_duplication_and_reordering() {
        let (a, _) = run("delay_ms=20", 100);
        assert!(a.iter().all(|&(t, p)| t == p as u64 * 1000 + 20_000));
        let (a, s) = run("dup=0.1&seed=1", 10_000);
        assert_eq!(a.len() as u64, s.packets + s.duplicated);
        assert!(s.duplicated > 800 && s.duplicated < 1200, "{s:?}");
        let (a, s) = run("reorder=0.2&seed=2", 10_000);
        assert_eq!(a.len(), 10_000);
        let swaps = a.windows(2).filter(|w| w[1].1 < w[0].1).count() as u64;
        assert!(swaps > 0 && swaps <= s.reordered, "{swaps} {s:?}");
    }

    #[test]
    fn bad_specs_name_the_key() {
        assert!(FaultSpec::parse("loss=1.5").unwrap_err().contains("loss"));
        assert!(FaultSpec::parse("los=0.1")
            .unwrap_err()
            .contains("unknown fault `los`"));
        assert!(FaultSpec::parse("delay_ms=x")
            .unwrap_err()
            .contains("delay_ms"));
        let f = FaultSpec::parse("loss=0.25&delay_ms=5&seed=3").unwrap();
        assert_eq!(FaultSpec::parse(&f.query()).unwrap(), f);
    }
}
