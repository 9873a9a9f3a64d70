//! Local search on a whole-episode plan: the beam's plan is improved by
//! changing one action, or one action and a later one that takes the
//! velocity change back, wherever that raises the episode's return.
//!
//! Why: the beam keeps one path per (1 m square, velocity) and ranks by a
//! short optimistic bound, so it can drop a flight that differs from its
//! plan only by a few well-placed actions (an agent flying rollouts of
//! itself found such flights on a few infeasible validation formations).
//! Those are exactly the moves searched here.
//!
//! The dynamics are linear with no drag, so a change of acceleration `d` at
//! plan step `i` moves every later position by `d dt^2 (j - i + 1/2)`, and
//! taking it back at step `m` leaves a constant shift `d dt^2 (m - i)`
//! after `m`: a move's gain is a sum over the later positions alone,
//! without flying the plan again. Only moves whose gain is positive are
//! made, and the result is flown once more with the real step function and
//! kept only if its return is at least the original plan's, so the polished
//! plan is never worse than the plan it started from.

use crate::core::formation::SlotTrack;
use crate::core::sim::{self, Action, SimParams, Vec2, VehicleState};

/// Sweeps over the plan at most this many times (each sweep tries every
/// move once); the search stops earlier once a sweep finds nothing.
const MAX_SWEEPS: usize = 6;

/// An action's acceleration on the lattice of a_max.
fn lattice(a: Action) -> (i8, i8) {
    match a {
        Action::PosX => (1, 0),
        Action::NegX => (-1, 0),
        Action::PosY => (0, 1),
        Action::NegY => (0, -1),
        Action::Idle => (0, 0),
    }
}

fn from_lattice(x: i8, y: i8) -> Option<Action> {
    Action::ALL.into_iter().find(|&a| lattice(a) == (x, y))
}

/// The plan's positions after each of its steps, and its clipped return.
fn fly(
    plan: &[Action],
    s: &VehicleState,
    track: &SlotTrack,
    slot: usize,
    k0: usize,
    p: &SimParams,
) -> (Vec<Vec2>, f64) {
    let mut st = *s;
    let mut ret = 0.0;
    let pos = plan
        .iter()
        .enumerate()
        .map(|(j, &a)| {
            sim::step(&mut st, a, p);
            ret += sim::reward(st.pos, track.pos(slot, k0 + j + 1));
            st.pos
        })
        .collect();
    (pos, ret)
}

/// The longest reach a configuration may ask for (a whole default episode).
pub const MAX_REACH: usize = 400;

/// Improves `plan` (flown from `s` at step `k0`) in place by single and
/// paired action changes, a pair's second change at most `reach` steps
/// after its first; returns the plan's clipped return, never below the
/// original's.
pub fn polish(
    plan: &mut [Action],
    s: &VehicleState,
    track: &SlotTrack,
    slot: usize,
    k0: usize,
    p: &SimParams,
    reach: usize,
) -> f64 {
    let n = plan.len();
    let (mut pos, start) = fly(plan, s, track, slot, k0, p);
    if n == 0 || reach == 0 {
        return start;
    }
    let original = plan.to_vec();
    let target: Vec<Vec2> = (0..n).map(|j| track.pos(slot, k0 + j + 1)).collect();
    let mut r: Vec<f64> = (0..n).map(|j| sim::reward(pos[j], target[j])).collect();
    let unit = p.a_max * p.dt * p.dt;
    let gain_at = |pos: &[Vec2], r: &[f64], j: usize, shift: Vec2| {
        sim::reward(pos[j] + shift, target[j]) - r[j]
    };
    for _ in 0..MAX_SWEEPS {
        let mut improved = false;
        for i in 0..n {
            let (ax, ay) = lattice(plan[i]);
            for b in Action::ALL {
                if b == plan[i] {
                    continue;
                }
                let (bx, by) = lattice(b);
                let (dx, dy) = (bx - ax, by - ay);
                let d = Vec2::new(dx as f64, dy as f64) * unit;
                // The best of: change step i alone, or also take the change
                // back at some m in i+1 ..= i+reach.
                let mut best: Option<(f64, Option<(usize, Action)>)> = None;
                let mut head = 0.0;
                for (m, &am) in plan.iter().enumerate().take(i + reach + 1).skip(i) {
                    if m > i {
                        let (mx, my) = lattice(am);
                        if let Some(c) = from_lattice(mx - dx, my - dy) {
                            let shift = d * (m - i) as f64;
                            let tail: f64 = (m..n).map(|j| gain_at(&pos, &r, j, shift)).sum();
                            if best.is_none_or(|(g, _)| head + tail > g) {
                                best = Some((head + tail, Some((m, c))));
                            }
                        }
                    }
                    head += gain_at(&pos, &r, m, d * ((m - i) as f64 + 0.5));
                }
                if n <= i + reach + 1 {
                    // The change alone, kept to the episode's end.
                    let single: f64 = head;
                    if best.is_none_or(|(g, _)| single > g) {
                        best = Some((single, None));
                    }
                } else {
                    let single: f64 = head
                        + (i + reach + 1..n)
                            .map(|j| gain_at(&pos, &r, j, d * ((j - i) as f64 + 0.5)))
                            .sum::<f64>();
                    if best.is_none_or(|(g, _)| single > g) {
                        best = Some((single, None));
                    }
                }
                let Some((g, back)) = best else { continue };
                if g <= 1e-9 {
                    continue;
                }
                plan[i] = b;
                if let Some((m, c)) = back {
                    plan[m] = c;
                }
                for j in i..n {
                    let mut shift = d * ((j - i) as f64 + 0.5);
                    if let Some((m, _)) = back {
                        if j >= m {
                            shift = d * (m - i) as f64;
                        }
                    }
                    pos[j] += shift;
                    r[j] = sim::reward(pos[j], target[j]);
                }
                improved = true;
                break;
            }
        }
        if !improved {
            break;
        }
    }
    // The positions were moved by the linear formula; fly the plan for the
    // exact return, and keep the original on a rounding tie or loss.
    let (_, ret) = fly(plan, s, track, slot, k0, p);
    if ret >= start {
        ret
    } else {
        plan.copy_from_slice(&original);
        start
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formation::Formation;

    fn ring() -> (SlotTrack, SimParams) {
        let text = "vehicles = 1\n[parametric]\n\
                    x = \"8*cos(0.7*t)\"\ny = \"8*sin(0.7*t)\"\n";
        let f = Formation::from_toml_str("r.toml", "r", text).unwrap();
        let p = SimParams {
            episode_steps: 150,
            ..SimParams::default()
        };
        (SlotTrack::new(&f, 0.0, p.dt, p.episode_steps + 10), p)
    }

    #[test]
    fn the_lattice_round_trips_every_action() {
        for a in Action::ALL {
            let (x, y) = lattice(a);
            assert_eq!(from_lattice(x, y), Some(a));
        }
        assert_eq!(from_lattice(1, 1), None);
    }

    #[test]
    fn polishing_never_loses_and_improves_a_poor_plan() {
        let (tr, p) = ring();
        // On the ring at its speed, heading along it: the idle plan flies
        // off along the tangent (the ring needs 3.9 m/s^2 of turn).
        let s = VehicleState {
            pos: Vec2::new(8.0, 0.0),
            vel: Vec2::new(0.0, 5.6),
        };
        let mut plan = vec![Action::Idle; p.episode_steps];
        let (_, before) = fly(&plan, &s, &tr, 0, 0, &p);
        let got = polish(&mut plan, &s, &tr, 0, 0, &p, 20);
        let (_, flown) = fly(&plan, &s, &tr, 0, 0, &p);
        assert_eq!(got, flown, "the return reported is the plan's own");
        assert!(got > before + 2.0, "polished {got}, idle plan {before}");
        // A polished plan is a local optimum: a second pass finds nothing.
        let again = polish(&mut plan, &s, &tr, 0, 0, &p, 20);
        assert!(again >= got);
    }
}
