//! What the slot follows (`Target`) and the geometry of mission paths.

use super::profile::PathProfile;
use super::*;

/// What the vehicle's slot follows.
#[derive(Debug, Clone)]
pub enum Target {
    /// Stay at a point (on the ground, GUIDED/LOITER hold, LAND).
    Hold(Vec2),
    /// A library formation slot: `origin + f.position(slot, t - epoch)`.
    Formation {
        f: Arc<Formation>,
        slot: usize,
        origin: Vec2,
        epoch_us: u64,
    },
    /// Along a polyline from `epoch` (missions, RTL), as `profile` flies
    /// it: from rest, at up to `speed`, corners rounded, to rest.
    Path {
        points: Vec<Vec2>,
        profile: Arc<PathProfile>,
        /// Mission item index of each point (for MISSION_ITEM_REACHED).
        items: Vec<u16>,
        speed: f64,
        epoch_us: u64,
        /// A formation-centre mission: the slot is the path point plus this
        /// slot's offset from the shape's centre at the same formation time.
        shape: Option<(Arc<Formation>, usize)>,
    },
}

/// What makes vehicles one group in phase: the same formation, flown with
/// the same count, around the same origin. A vehicle entering the formation
/// mode joins the running group it belongs to at that group's epoch; two
/// groups flying one shape at two origins keep their own starts.
pub fn group_key(f: &Formation, origin: Vec2) -> String {
    format!("{}/{}@{},{}", f.name, f.vehicles, origin.x, origin.y)
}

/// The slot samples an agent's step asks for (now, a step either side and
/// every preview time) overlap from one step to the next: with a preview
/// out to 80 steps, at step k it reads times k-1 ..= k+80, at step k+1
/// times k ..= k+81. A formation slot is a
/// pure function of time, so each sample is evaluated once and looked up
/// after: one new expression evaluation per step instead of one per sample.
/// Values are bit for bit what `Target::at` gives; only formation targets
/// are kept (the others are cheap), and a new target starts afresh.
///
/// One table holds every vehicle's samples, cell by cell: cell c of
/// vehicle i sits beside cell c of vehicle i + 1. A step reads the same
/// few cells of every vehicle in turn, so its reads run through memory in
/// order. Kept per vehicle (128 cells of 32 bytes each), the tables of
/// 250 vehicles made a step's reads land on 1,500 scattered cache lines,
/// which the network's weights had pushed out of the cache since the
/// last step: a tenth of a 250-vehicle lockstep run and a sixth of a
/// 1,000-vehicle one waited on them.
#[derive(Debug, Default)]
pub struct SlotMemos {
    /// The target each vehicle's samples belong to (its formation kept
    /// alive, so a new formation cannot reuse its address).
    keys: Vec<Option<MemoKey>>,
    /// Direct-mapped by control step: (time, slot position) of vehicle i
    /// at step k in cell `(k % cells) * n + i`.
    table: Vec<Option<(u64, Vec2)>>,
    /// Cells per vehicle.
    cells: usize,
}

type MemoKey = (Arc<Formation>, usize, [u64; 2], u64);

/// Slots of the direct-mapped table: more than the 82 steps a step of the
/// shipped models reads (a longer preview still gets the right values,
/// only some evaluated twice).
const MEMO_STEPS: usize = 128;

impl SlotMemos {
    /// Memos for `n` vehicles, each holding at least `steps` consecutive
    /// samples.
    pub fn new(n: usize, steps: usize) -> SlotMemos {
        let cells = MEMO_STEPS.max(steps);
        SlotMemos {
            keys: vec![None; n],
            table: vec![None; cells * n],
            cells,
        }
    }

    /// Vehicle `i`'s memo.
    pub fn of(&mut self, i: usize) -> SlotMemo<'_> {
        let n = self.keys.len();
        SlotMemo {
            key: &mut self.keys[i],
            table: &mut self.table,
            i,
            n,
            cells: self.cells,
        }
    }
}

/// One vehicle's slot samples in the swarm's `SlotMemos`.
#[derive(Debug)]
pub struct SlotMemo<'a> {
    key: &'a mut Option<MemoKey>,
    table: &'a mut [Option<(u64, Vec2)>],
    i: usize,
    n: usize,
    cells: usize,
}

impl SlotMemo<'_> {
    /// `tgt.at(t_us)`, from the table when it holds that time; `dt_us` is
    /// the control period the times are multiples of.
    pub fn at(&mut self, tgt: &Target, t_us: u64, dt_us: u64) -> Vec2 {
        let Target::Formation {
            f,
            slot,
            origin,
            epoch_us,
        } = tgt
        else {
            return tgt.at(t_us);
        };
        let same = matches!(&*self.key, Some((g, s, o, e))
            if Arc::ptr_eq(f, g) && s == slot && *o == [origin.x.to_bits(), origin.y.to_bits()] && e == epoch_us);
        if !same {
            *self.key = Some((
                f.clone(),
                *slot,
                [origin.x.to_bits(), origin.y.to_bits()],
                *epoch_us,
            ));
            for c in 0..self.cells {
                self.table[c * self.n + self.i] = None;
            }
        }
        let cell = (t_us / dt_us.max(1)) as usize % self.cells * self.n + self.i;
        match self.table[cell] {
            Some((t, p)) if t == t_us => p,
            _ => {
                let p = tgt.at(t_us);
                self.table[cell] = Some((t_us, p));
                p
            }
        }
    }
}

impl Target {
    /// A path from `epoch_us` at cruise `speed` (m/s), asking at most
    /// `motion.0` m/s^2 and passing within `motion.1` m of each corner
    /// (see [`PathProfile`]).
    pub fn path(
        points: Vec<Vec2>,
        items: Vec<u16>,
        speed: f64,
        motion: (f64, f64),
        epoch_us: u64,
        shape: Option<(Arc<Formation>, usize)>,
    ) -> Target {
        let profile = Arc::new(PathProfile::new(&points, speed, motion.0, motion.1));
        Target::Path {
            points,
            profile,
            items,
            speed,
            epoch_us,
            shape,
        }
    }

    /// A go-to's straight path entered at speed `v0` along it (see
    /// [`PathProfile::moving`]), from `epoch_us`.
    pub fn path_moving(
        points: Vec<Vec2>,
        v0: f64,
        speed: f64,
        motion: (f64, f64),
        epoch_us: u64,
    ) -> Target {
        let profile = Arc::new(PathProfile::moving(&points, v0, speed, motion.0, motion.1));
        Target::Path {
            points,
            profile,
            items: vec![],
            speed,
            epoch_us,
            shape: None,
        }
    }

    /// The same target on a clock `d_us` ahead (the gateway moves a
    /// target from the vehicle's boot clock to Unix time).
    pub fn shift(&mut self, d_us: i64) {
        match self {
            Target::Hold(_) => {}
            Target::Formation { epoch_us, .. } | Target::Path { epoch_us, .. } => {
                *epoch_us = epoch_us.saturating_add_signed(d_us);
            }
        }
    }

    /// Slot position at simulation time `t_us`.
    pub fn at(&self, t_us: u64) -> Vec2 {
        match self {
            Target::Hold(p) => *p,
            Target::Formation {
                f,
                slot,
                origin,
                epoch_us,
            } => {
                let t = t_us.saturating_sub(*epoch_us) as f64 * 1e-6;
                origin + f.position(*slot, t)
            }
            Target::Path {
                profile,
                epoch_us,
                shape,
                ..
            } => {
                let t = t_us.saturating_sub(*epoch_us) as f64 * 1e-6;
                let on_path = profile.at(t);
                match shape {
                    Some((f, slot)) => on_path + f.position(*slot, t) - f.centre(t),
                    None => on_path,
                }
            }
        }
    }

    /// Where this target's formation frame is at `t_us`: the translation
    /// that puts the slot back where the agent was trained (formations
    /// around the origin). Physics and reward are translation invariant,
    /// so the agent sees positions relative to this point.
    pub fn frame_origin(&self, t_us: u64) -> Vec2 {
        match self {
            Target::Hold(p) => *p,
            Target::Formation { origin, .. } => *origin,
            Target::Path { shape, .. } => {
                let p = self.at(t_us);
                match shape {
                    // The centre's point on the path (the slot minus its offset).
                    Some((f, slot)) => {
                        let t = match self {
                            Target::Path { epoch_us, .. } => {
                                t_us.saturating_sub(*epoch_us) as f64 * 1e-6
                            }
                            _ => 0.0,
                        };
                        p - (f.position(*slot, t) - f.centre(t))
                    }
                    None => p,
                }
            }
        }
    }

    /// Path progress: index of the last point passed and whether the end is reached.
    pub(super) fn progress(&self, t_us: u64) -> Option<(usize, bool)> {
        match self {
            Target::Path {
                profile, epoch_us, ..
            } => {
                let t = t_us.saturating_sub(*epoch_us) as f64 * 1e-6;
                let cum = profile.item_s();
                // The end exactly when the slot is at rest there.
                if t >= profile.duration() {
                    return Some((cum.len().saturating_sub(1), true));
                }
                let s = profile.s_at(t);
                let k = cum.partition_point(|&c| c <= s);
                Some((k.saturating_sub(1), false))
            }
            _ => None,
        }
    }
}

/// The path motion a parameter table asks for: (MPC_ACC_HOR, NAV_ACC_RAD).
pub fn path_motion(params: &Params) -> (f64, f64) {
    (params.value(P::MPC_ACC_HOR), params.value(P::NAV_ACC_RAD))
}

/// A stored mission as the path a slot follows.
pub struct PathPlan {
    pub points: Vec<Vec2>,
    /// Mission item index of each point.
    pub items: Vec<u16>,
    /// The first DO_CHANGE_SPEED before the first waypoint, else the default.
    pub speed: f64,
    /// Altitude of the take-off or first waypoint, m above home.
    pub alt: Option<f64>,
    /// Items before the first waypoint (take-off, speed): reached at the start.
    pub reached_now: Vec<u16>,
}

/// The path of a mission from item `from`; None when it has no waypoint.
/// Shared by the vehicles (AUTO) and the gateway's agent component.
pub fn plan_path(
    mission: &[MISSION_ITEM_INT_DATA],
    from: u16,
    skip_home: bool,
    default_speed: f64,
    to_local: impl Fn(&MISSION_ITEM_INT_DATA) -> Vec2,
    to_alt: impl Fn(&MISSION_ITEM_INT_DATA) -> f64,
) -> Option<PathPlan> {
    let mut points = vec![];
    let mut items = vec![];
    let mut reached_now = vec![];
    let mut speed = default_speed;
    let mut alt = None;
    for (k, it) in mission.iter().enumerate() {
        if (k as u16) < from || (skip_home && k == 0) {
            continue;
        }
        match it.command {
            MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
                if it.param2 > 0.0 && points.is_empty() {
                    speed = it.param2 as f64;
                }
                if points.is_empty() {
                    reached_now.push(k as u16);
                }
            }
            MavCmd::MAV_CMD_NAV_WAYPOINT
            | MavCmd::MAV_CMD_NAV_LOITER_UNLIM
            | MavCmd::MAV_CMD_NAV_LOITER_TIME
            // Loiters and splines are flown as waypoints: the slot passes
            // through their position (no circling, no curve fitting).
            | MavCmd::MAV_CMD_NAV_LOITER_TURNS
            | MavCmd::MAV_CMD_NAV_LOITER_TO_ALT
            | MavCmd::MAV_CMD_NAV_SPLINE_WAYPOINT
            | MavCmd::MAV_CMD_NAV_LAND => {
                points.push(to_local(it));
                items.push(k as u16);
                if alt.is_none() && it.command != MavCmd::MAV_CMD_NAV_LAND {
                    alt = Some(to_alt(it));
                }
            }
            MavCmd::MAV_CMD_NAV_TAKEOFF => {
                alt = Some(to_alt(it));
                if points.is_empty() {
                    reached_now.push(k as u16);
                }
            }
            _ => {}
        }
    }
    if points.is_empty() {
        return None;
    }
    Some(PathPlan {
        points,
        items,
        speed,
        alt,
        reached_now,
    })
}

#[cfg(test)]
mod memo_tests {
    use super::*;
    use crate::core::formation::{FormationSet, SetName};

    #[test]
    fn the_memo_gives_what_the_target_gives_bit_for_bit_across_target_changes() {
        let set = FormationSet::embedded(SetName::Test).unwrap();
        let (a, b) = (set.formations[0].clone(), set.formations[1].clone());
        let dt = 100_000;
        let targets = [
            Target::Formation {
                f: a.clone(),
                slot: 1,
                origin: Vec2::new(3.0, -2.0),
                epoch_us: 0,
            },
            Target::Formation {
                f: a.clone(),
                slot: 2,
                origin: Vec2::new(3.0, -2.0),
                epoch_us: 0,
            },
            Target::Formation {
                f: b,
                slot: 0,
                origin: Vec2::zeros(),
                epoch_us: 700_000,
            },
            Target::Hold(Vec2::new(1.0, 1.0)),
        ];
        // Two vehicles, the other flying its own target in between.
        let mut memos = SlotMemos::new(2, 0);
        let other = &targets[2];
        for (n, tgt) in targets.iter().enumerate() {
            for k in 0..150u64 {
                let t = (n as u64 * 150 + k) * dt;
                for j in [0u64, 1, 2, 5, 10, 40] {
                    let want = tgt.at(t + j * dt);
                    let got = memos.of(0).at(tgt, t + j * dt, dt);
                    let theirs = memos.of(1).at(other, t + j * dt, dt);
                    assert_eq!(theirs, other.at(t + j * dt));
                    assert_eq!(
                        (got.x.to_bits(), got.y.to_bits()),
                        (want.x.to_bits(), want.y.to_bits())
                    );
                }
                let back = memos.of(0).at(tgt, t.saturating_sub(dt), dt);
                assert_eq!(back, tgt.at(t.saturating_sub(dt)));
            }
        }
    }
}
