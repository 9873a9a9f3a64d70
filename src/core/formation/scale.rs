//! Formations for any number of vehicles: the `vehicles = "A..=B"` range a
//! parametric formation may declare, its instances for one count, and the
//! slot separation every count it allows is checked for.

use super::{Formation, Kind, RawFormation, MAX_SLOTS};
use crate::core::diag::{Source, SourceError};
use crate::core::sim::closest_pair;

/// The smallest distance two slots of a library formation may come to at
/// any time, m: four times the worst mean tracking error of the shipped
/// agents on feasible held-out formations (0.13 m) would be 0.5 m, and a
/// swarm operator leaves room for GPS error on real vehicles, so 2 m.
pub const MIN_SLOT_SEPARATION: f64 = 2.0;

/// What `vehicles` holds in a formation file: a count or `"A..=B"`.
#[derive(Debug, serde::Deserialize)]
#[serde(untagged)]
pub(super) enum RawCount {
    Fixed(i64),
    Range(String),
}

/// The inclusive range of vehicle counts, or why the text is not one.
pub(super) fn parse_count(raw: &RawCount) -> Result<(usize, usize), String> {
    let bad = |what: String| {
        Err(format!(
            "{what}; give a count from 1 to {MAX_SLOTS} or a range like \"3..=250\""
        ))
    };
    let (lo, hi) = match raw {
        RawCount::Fixed(n) => (*n, *n),
        RawCount::Range(s) => {
            let Some((a, b)) = s.split_once("..=") else {
                return bad(format!("`{s}` is not a range"));
            };
            match (a.trim().parse::<i64>(), b.trim().parse::<i64>()) {
                (Ok(a), Ok(b)) => (a, b),
                _ => return bad(format!("`{s}` is not a range of whole numbers")),
            }
        }
    };
    if lo < 1 || hi > MAX_SLOTS as i64 {
        return bad(format!(
            "must be between 1 and {MAX_SLOTS} (one MAVLink system id each), got {}",
            if lo == hi {
                lo.to_string()
            } else {
                format!("{lo}..={hi}")
            }
        ));
    }
    if lo > hi {
        return bad(format!("the range {lo}..={hi} is empty"));
    }
    Ok((lo as usize, hi as usize))
}

/// The file's `vehicles`, checked: errors go to `errs` (and (1, 1) back).
pub(super) fn counts(
    raw: &RawFormation,
    src: &Source<'_>,
    errs: &mut Vec<SourceError>,
) -> (usize, usize) {
    let span = Some(raw.vehicles.span());
    let counts = parse_count(raw.vehicles.get_ref()).unwrap_or_else(|m| {
        errs.push(src.error(span.clone(), "vehicles", m));
        (1, 1)
    });
    if counts.0 != counts.1 && raw.parametric.is_none() {
        errs.push(src.error(
            span,
            "vehicles",
            "a range of counts needs [parametric] slots; [[slot]] and [[keyframe]] formations keep a fixed count",
        ));
    }
    counts
}

/// The closest two slots come over a time window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    pub distance: f64,
    pub t: f64,
    pub slots: (usize, usize),
}

impl Formation {
    /// Whether the formation can be flown by `n` vehicles.
    pub fn allows(&self, n: usize) -> bool {
        (self.counts.0..=self.counts.1).contains(&n)
    }

    /// The range of vehicle counts as written in files: `5` or `3..=250`.
    pub fn counts_text(&self) -> String {
        match self.counts {
            (a, b) if a == b => a.to_string(),
            (a, b) => format!("{a}..={b}"),
        }
    }

    /// The same formation for `n` vehicles (the expressions see `n`), or
    /// why it cannot be flown by that many.
    pub fn with_vehicles(&self, n: usize) -> Result<Formation, String> {
        if n == self.vehicles {
            return Ok(self.clone());
        }
        if !self.allows(n) {
            return Err(format!(
                "{} is for {} vehicles, not {n}",
                self.name,
                self.counts_text()
            ));
        }
        debug_assert!(matches!(self.kind, Kind::Parametric { .. }));
        let f = self.for_count(n);
        f.check_finite(super::DEFAULT_CHECK_DURATION, super::CHECK_STEP)
            .map_err(|(i, t, key)| {
                format!(
                    "{} for {n} vehicles: `{key}` is not finite for slot {i} at t = {t} s",
                    self.name
                )
            })?;
        Ok(f)
    }

    /// The closest approach of any two slots from t = 0 to `duration`,
    /// sampled every `dt` (None with fewer than two slots). A slot position
    /// that is not finite gives a NaN distance at that time.
    pub fn closest_approach(&self, duration: f64, dt: f64) -> Option<Closest> {
        let n = self.vehicles;
        let mut best: Option<Closest> = None;
        let steps = (duration / dt).ceil() as usize;
        let mut pts = Vec::with_capacity(n);
        for k in 0..=steps {
            let t = k as f64 * dt;
            pts.clear();
            pts.extend((0..n).map(|i| self.position(i, t)));
            let (d, i, j) = closest_pair(&pts)?;
            if d.is_nan() {
                // A slot that is nowhere is reported, not skipped.
                return Some(Closest {
                    distance: d,
                    t,
                    slots: (i, j),
                });
            }
            if best.is_none_or(|b| d < b.distance) {
                best = Some(Closest {
                    distance: d,
                    t,
                    slots: (i, j),
                });
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formation::{FormationSet, SetName};

    #[test]
    fn counts_parse_and_refuse() {
        assert_eq!(parse_count(&RawCount::Fixed(5)), Ok((5, 5)));
        assert_eq!(
            parse_count(&RawCount::Range("3..=250".into())),
            Ok((3, 250))
        );
        for bad in ["3..250", "a..=b", "0..=4", "5..=3", "1..=255"] {
            let e = parse_count(&RawCount::Range(bad.into())).unwrap_err();
            assert!(e.contains("3..=250"), "{bad}: {e}");
        }
        assert!(parse_count(&RawCount::Fixed(0)).is_err());
    }

    #[test]
    fn a_range_is_only_for_parametric_formations() {
        let e = Formation::from_toml_str(
            "f.toml",
            "f",
            "vehicles = \"2..=4\"\n[[keyframe]]\nt = 0\nslots = [[0, 0], [3, 0]]\n",
        )
        .unwrap_err();
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (1, "vehicles"));
        assert!(e.0[0].message.contains("fixed count"), "{}", e.0[0]);
    }

    #[test]
    fn an_instance_sees_its_n_and_refuses_counts_outside_the_range() {
        let f = Formation::from_toml_str(
            "f.toml",
            "f",
            "vehicles = \"3..=40\"\n[parametric]\nx = \"n\"\ny = \"i\"\n",
        )
        .unwrap();
        assert_eq!((f.vehicles, f.counts_text()), (3, "3..=40".to_string()));
        let g = f.with_vehicles(40).unwrap();
        assert_eq!(g.vehicles, 40);
        assert_eq!(g.position(39, 0.0), crate::core::sim::Vec2::new(40.0, 39.0));
        let e = f.with_vehicles(41).unwrap_err();
        assert!(e.contains("3..=40") && e.contains("41"), "{e}");
        // A count where the expressions blow up is refused, not flown.
        let h = Formation::from_toml_str(
            "h.toml",
            "h",
            "vehicles = \"3..=9\"\n[parametric]\nx = \"1/(n - 5)\"\ny = \"i\"\n",
        )
        .unwrap();
        assert!(h.with_vehicles(5).unwrap_err().contains("not finite"));
    }

    #[test]
    fn the_sweep_finds_the_same_closest_pair_as_all_pairs() {
        let f = Formation::from_toml_str(
            "f.toml",
            "f",
            "vehicles = 9\n[parametric]\nx = \"4*cos(0.3*t*(i+1))\"\ny = \"3*sin(0.2*t + i)\"\n",
        )
        .unwrap();
        let c = f.closest_approach(20.0, 0.5).unwrap();
        let mut want = f64::INFINITY;
        for k in 0..=40 {
            let t = k as f64 * 0.5;
            for i in 0..9 {
                for j in i + 1..9 {
                    want = want.min((f.position(i, t) - f.position(j, t)).norm());
                }
            }
        }
        assert!(
            (c.distance - want).abs() < 1e-12,
            "{} vs {want}",
            c.distance
        );
    }

    /// Every shape of the swarm set keeps its slots apart at every count it
    /// allows, over a minute sampled every 0.25 s.
    #[test]
    fn swarm_shapes_keep_their_slots_apart_at_every_count() {
        let set = FormationSet::embedded(SetName::Swarm).unwrap();
        assert!(set.len() >= 8);
        // About 60 million slot evaluations: one thread per core, each
        // taking every k-th shape.
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let problems: Vec<String> = std::thread::scope(|sc| {
            let workers: Vec<_> = (0..threads)
                .map(|w| {
                    let set = &set;
                    sc.spawn(move || {
                        let mut out = vec![];
                        for f in set.formations.iter().skip(w).step_by(threads) {
                            out.extend(shape_separation_problems(f));
                        }
                        out
                    })
                })
                .collect();
            workers
                .into_iter()
                .flat_map(|h| h.join().unwrap())
                .collect()
        });
        assert!(problems.is_empty(), "{}", problems.join("\n"));
    }

    fn shape_separation_problems(f: &Formation) -> Vec<String> {
        let mut out = vec![];
        if f.counts.1 < 250 {
            out.push(format!("{} stops at {}", f.name, f.counts.1));
        }
        for n in f.counts.0.max(2)..=f.counts.1 {
            // Not with_vehicles: its finiteness check samples 20 times
            // more densely and would dominate; a NaN shows up here as a
            // non-finite distance.
            let g = f.for_count(n);
            let c = g.closest_approach(60.0, 0.25).unwrap();
            if !(c.distance >= MIN_SLOT_SEPARATION && c.distance.is_finite()) {
                out.push(format!(
                    "{} with {n} vehicles: slots {:?} {:.2} m apart at t = {} s",
                    f.name, c.slots, c.distance, c.t
                ));
            }
        }
        out
    }
}
