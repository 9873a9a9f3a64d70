//! Sensory inputs and the agent's state vector (the paper, sections 2.1 and
//! 3.1).
//!
//! A sensor turns the vehicle's true state into a reading; the state vector
//! joins that reading with the vehicle's role in the formation (its slot),
//! expressed with the same sensor. A vehicle sees only its own sensor and its
//! own slot (now and, optionally, a preview of its own future slot, which is
//! known in advance): never another vehicle's state.
//!
//! The layout and normalisation are data ([`ObsSpec`]) so a model file can
//! record them and a loader can refuse a model built for another layout.

use serde::{Deserialize, Serialize};

use crate::core::formation::SlotTrack;
use crate::core::sim::{Action, Vec2, VehicleState};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SensorKind {
    /// Precise position and velocity estimate.
    Localization,
    /// Distances to four landmarks at known positions, plus the velocity estimate.
    Landmarks,
}

impl SensorKind {
    pub fn as_str(self) -> &'static str {
        match self {
            SensorKind::Localization => "localization",
            SensorKind::Landmarks => "landmarks",
        }
    }
}

impl std::fmt::Display for SensorKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How slot information enters the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Frame {
    /// The paper: the vehicle's reading and the slot's reading side by side.
    Absolute,
    /// Slot reading minus own reading (a reward-preserving change of
    /// coordinates that lets one network generalise across formation placement).
    Relative,
}

/// Everything needed to build, and to check, an agent's state vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObsSpec {
    pub sensor: SensorKind,
    pub frame: Frame,
    /// Landmark positions (x north, y east), m. Used by `landmarks` only.
    pub landmarks: [[f64; 2]; 4],
    /// Future slot samples added to the state, in control steps ahead.
    pub preview: Vec<usize>,
    /// Positions and distances are divided by this, m.
    pub pos_scale: f64,
    /// Velocities are divided by this, m/s.
    pub vel_scale: f64,
    /// Add the slot's velocity minus the own velocity (the formation is
    /// known in advance, so the slot's velocity is role information).
    #[serde(default)]
    pub slot_velocity: bool,
    /// Add a fine copy of the current slot-minus-own reading, divided by this
    /// many metres and clipped to [-1, 1], so small errors are resolved.
    #[serde(default)]
    pub fine_scale: Option<f64>,
    /// Pass every normalised element through x / (1 + |x|): bounded inputs,
    /// so a vehicle far from anything seen in training still sees "far, in
    /// this direction" instead of values the network never saw (with plain
    /// linear inputs the agent ran away on the infeasible star). The map is
    /// monotonic, so no information is lost.
    #[serde(default)]
    pub squash: bool,
    /// Start the state with the own absolute reading (the paper's state).
    /// Without it a relative state sees nothing of where the formation is,
    /// so tracking cannot depend on it (with localization, exactly).
    #[serde(default = "yes")]
    pub own_reading: bool,
    /// `landmarks` only: turn the four distances into a position fix (least
    /// squares multilateration) and build the state from the fix as
    /// `localization` does. A distance difference means a different
    /// displacement in every part of the plane, so a relative state of raw
    /// distances still depends on where the formation is; a fix does not.
    #[serde(default)]
    pub position_fix: bool,
    /// Present the state in its canonical frame: of the eight symmetries of
    /// the square (quarter turns and mirror images, which map the five
    /// axis-aligned actions onto themselves), the one that puts the sum of
    /// the slot-minus-own readings between north and north-east (see
    /// [`Square`]). The dynamics and the reward are exactly invariant under
    /// them, so the optimal Q is too; a network that only ever sees
    /// canonical states learns an eighth of the state space, and its policy
    /// is the same whichever way a formation points or is mirrored. Needs a
    /// relative state of positions without the own reading.
    #[serde(default)]
    pub symmetric: bool,
}

/// One of the eight symmetries of the square: flip x, flip y, then swap
/// the axes. It acts on every (x, y) pair of a state vector and on the
/// actions, both of which it maps onto themselves.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Square {
    pub flip_x: bool,
    pub flip_y: bool,
    pub swap: bool,
}

impl Square {
    /// The symmetry that takes `r` into the sector x >= y >= 0.
    pub fn canonical_for(x: f32, y: f32) -> Square {
        Square {
            flip_x: x < 0.0,
            flip_y: y < 0.0,
            swap: y.abs() > x.abs(),
        }
    }

    /// Applies the symmetry to every (x, y) pair of `v` in place.
    pub fn apply(&self, v: &mut [f32]) {
        for p in v.chunks_exact_mut(2) {
            let (mut x, mut y) = (p[0], p[1]);
            if self.flip_x {
                x = -x;
            }
            if self.flip_y {
                y = -y;
            }
            if self.swap {
                std::mem::swap(&mut x, &mut y);
            }
            p[0] = x;
            p[1] = y;
        }
    }

    /// The world action of an action chosen in the canonical frame.
    pub fn to_world(&self, a: Action) -> Action {
        let a = if self.swap { swap_axes(a) } else { a };
        flip(a, self.flip_x, self.flip_y)
    }

    /// The canonical-frame action of a world action.
    pub fn to_canonical(&self, a: Action) -> Action {
        let a = flip(a, self.flip_x, self.flip_y);
        if self.swap {
            swap_axes(a)
        } else {
            a
        }
    }
}

fn swap_axes(a: Action) -> Action {
    match a {
        Action::PosX => Action::PosY,
        Action::NegX => Action::NegY,
        Action::PosY => Action::PosX,
        Action::NegY => Action::NegX,
        Action::Idle => Action::Idle,
    }
}

fn flip(a: Action, x: bool, y: bool) -> Action {
    match a {
        Action::PosX if x => Action::NegX,
        Action::NegX if x => Action::PosX,
        Action::PosY if y => Action::NegY,
        Action::NegY if y => Action::PosY,
        other => other,
    }
}

fn yes() -> bool {
    true
}

/// Default landmarks: corners of a 60 m square around the origin, well outside
/// every shipped formation so distances stay informative (no landmark inside
/// the working area where its distance would fold the plane).
pub const DEFAULT_LANDMARKS: [[f64; 2]; 4] =
    [[30.0, 30.0], [30.0, -30.0], [-30.0, -30.0], [-30.0, 30.0]];

impl ObsSpec {
    /// The paper's state: own reading, own velocity, slot reading now.
    pub fn paper(sensor: SensorKind) -> ObsSpec {
        ObsSpec {
            sensor,
            frame: Frame::Absolute,
            landmarks: DEFAULT_LANDMARKS,
            preview: Vec::new(),
            pos_scale: 10.0,
            vel_scale: 5.0,
            slot_velocity: false,
            fine_scale: None,
            squash: false,
            own_reading: true,
            position_fix: false,
            symmetric: false,
        }
    }

    /// Why this state cannot be presented in a canonical frame, if it cannot:
    /// every element must be an (x, y) pair that turns with the plane.
    pub fn symmetry_problem(&self) -> Option<&'static str> {
        if !self.symmetric {
            None
        } else if self.frame != Frame::Relative {
            Some("needs the relative frame")
        } else if self.own_reading {
            Some("needs a state without the own reading")
        } else if !self.reads_position() {
            Some("needs positions (localization, or landmarks with the position fix)")
        } else {
            None
        }
    }

    /// Turns a state vector (from [`observe`](Self::observe)) into its
    /// canonical frame in place and returns the symmetry used; the identity
    /// when the spec is not `symmetric`. The reference is the sum of the
    /// slot-minus-own readings, now and at every preview sample: where the
    /// vehicle's slot is and is going.
    pub fn canonicalise(&self, out: &mut [f32]) -> Square {
        if !self.symmetric || self.symmetry_problem().is_some() {
            return Square::default();
        }
        let (mut x, mut y) = (0.0f32, 0.0f32);
        // own velocity first, then one pair per slot reading
        for p in out[2..2 + 2 * (1 + self.preview.len())].chunks_exact(2) {
            x += p[0];
            y += p[1];
        }
        let g = Square::canonical_for(x, y);
        g.apply(out);
        g
    }

    /// Whether the reading is a position (localization, or a landmark fix).
    fn reads_position(&self) -> bool {
        self.sensor == SensorKind::Localization || self.position_fix
    }

    fn reading_len(&self) -> usize {
        if self.reads_position() {
            2
        } else {
            4
        }
    }

    /// Length of the state vector.
    pub fn dim(&self) -> usize {
        let r = self.reading_len();
        // own reading + own velocity + slot reading now + one per preview sample
        // (+ relative velocity) (+ fine relative reading)
        (if self.own_reading { r } else { 0 })
            + 2
            + r * (1 + self.preview.len())
            + if self.slot_velocity { 2 } else { 0 }
            + if self.fine_scale.is_some() { r } else { 0 }
    }

    /// Name of every element of the state vector, in order.
    pub fn layout(&self) -> Vec<String> {
        let reading: Vec<String> = match (self.sensor, self.position_fix) {
            (SensorKind::Localization, _) => vec!["x".into(), "y".into()],
            (SensorKind::Landmarks, true) => vec!["fix.x".into(), "fix.y".into()],
            (SensorKind::Landmarks, false) => (1..=4).map(|j| format!("d{j}")).collect(),
        };
        let mut out: Vec<String> = if self.own_reading {
            reading.iter().map(|r| format!("own.{r}")).collect()
        } else {
            vec![]
        };
        out.push("own.vx".into());
        out.push("own.vy".into());
        let slot_prefix = match self.frame {
            Frame::Absolute => "slot",
            Frame::Relative => "slot-own",
        };
        out.extend(reading.iter().map(|r| format!("{slot_prefix}.{r}@+0")));
        for p in &self.preview {
            out.extend(reading.iter().map(|r| format!("{slot_prefix}.{r}@+{p}")));
        }
        if self.slot_velocity {
            out.push("slot-own.vx".into());
            out.push("slot-own.vy".into());
        }
        if self.fine_scale.is_some() {
            out.extend(reading.iter().map(|r| format!("fine.slot-own.{r}")));
        }
        out
    }

    /// A one-line description of the normalisation, for model metadata.
    pub fn normalisation(&self) -> String {
        let mut s = format!(
            "positions and distances / {} m; velocities / {} m/s",
            self.pos_scale, self.vel_scale
        );
        if let Some(f) = self.fine_scale {
            s += &format!("; fine readings / {f} m clipped to [-1, 1]");
        }
        if self.squash {
            s += "; then every element x -> x / (1 + |x|)";
        }
        if self.position_fix && self.sensor == SensorKind::Landmarks {
            s = format!("landmark distances -> least-squares position fix; {s}");
        }
        if self.symmetric {
            s += "; then turned or mirrored (x, y pairs alike) so the sum of the slot-minus-own readings has x >= y >= 0, and the chosen action turned back";
        }
        s
    }

    /// Writes the raw (unnormalised) sensor reading of a position.
    fn read(&self, p: Vec2, out: &mut [f64]) {
        match self.sensor {
            SensorKind::Localization => {
                out[0] = p.x;
                out[1] = p.y;
            }
            SensorKind::Landmarks => {
                let mut d = [0.0; 4];
                for (j, l) in self.landmarks.iter().enumerate() {
                    d[j] = (p - Vec2::new(l[0], l[1])).norm();
                }
                if self.position_fix {
                    let f = multilaterate(&self.landmarks, &d);
                    out[0] = f.x;
                    out[1] = f.y;
                } else {
                    out.copy_from_slice(&d);
                }
            }
        }
    }

    /// Builds the state of a vehicle at step `k` from its own state and the
    /// (future-known) track of its own slot. `out.len()` must be `dim()`.
    pub fn observe(
        &self,
        s: &VehicleState,
        track: &SlotTrack,
        slot: usize,
        k: usize,
        out: &mut [f32],
    ) {
        self.observe_at(s, |j| track.pos(slot, k + j), track.vel(slot, k), out)
    }

    /// As [`observe`](Self::observe), with the slot given as a function of the
    /// steps ahead and its current velocity: the MAVLink service computes
    /// slots on the fly.
    pub fn observe_at(
        &self,
        s: &VehicleState,
        slot_at: impl Fn(usize) -> Vec2,
        slot_vel: Vec2,
        out: &mut [f32],
    ) {
        debug_assert_eq!(out.len(), self.dim());
        let r = self.reading_len();
        let mut own = [0.0f64; 4];
        let mut buf = [0.0f64; 4];
        self.read(s.pos, &mut own[..r]);
        let ps = self.pos_scale;
        let mut o = 0;
        if self.own_reading {
            for j in 0..r {
                out[j] = (own[j] / ps) as f32;
            }
            o = r;
        }
        out[o] = (s.vel.x / self.vel_scale) as f32;
        out[o + 1] = (s.vel.y / self.vel_scale) as f32;
        o += 2;
        for ahead in std::iter::once(0).chain(self.preview.iter().copied()) {
            self.read(slot_at(ahead), &mut buf[..r]);
            for j in 0..r {
                let v = match self.frame {
                    Frame::Absolute => buf[j],
                    Frame::Relative => buf[j] - own[j],
                };
                out[o + j] = (v / ps) as f32;
            }
            o += r;
        }
        if self.slot_velocity {
            out[o] = ((slot_vel.x - s.vel.x) / self.vel_scale) as f32;
            out[o + 1] = ((slot_vel.y - s.vel.y) / self.vel_scale) as f32;
            o += 2;
        }
        if let Some(f) = self.fine_scale {
            self.read(slot_at(0), &mut buf[..r]);
            for j in 0..r {
                out[o + j] = ((buf[j] - own[j]) / f).clamp(-1.0, 1.0) as f32;
            }
        }
        if self.squash {
            for v in out.iter_mut() {
                *v /= 1.0 + v.abs();
            }
        }
    }
}

/// The least-squares position whose distances to `landmarks` are `d`.
///
/// Subtracting the first circle equation |p - l0|² = d0² from the others
/// leaves three linear equations 2 (lj - l0)·p = d0² - dj² + |lj|² - |l0|²;
/// their normal equations give p. Exact for exact distances; landmarks
/// on one line cannot fix a position, and then the landmarks' centroid is
/// returned (the configuration refuses such landmarks for a fix).
pub fn multilaterate(landmarks: &[[f64; 2]; 4], d: &[f64; 4]) -> Vec2 {
    let l = landmarks.map(|l| Vec2::new(l[0], l[1]));
    let mut ata = nalgebra::Matrix2::<f64>::zeros();
    let mut atb = Vec2::zeros();
    for j in 1..4 {
        let a = 2.0 * (l[j] - l[0]);
        let b = d[0] * d[0] - d[j] * d[j] + l[j].norm_squared() - l[0].norm_squared();
        ata += a * a.transpose();
        atb += a * b;
    }
    match ata.try_inverse() {
        Some(inv) if ata.determinant().abs() > 1e-9 => inv * atb,
        _ => l.iter().sum::<Vec2>() / 4.0,
    }
}

/// Whether four landmarks span the plane (a position fix needs that).
pub fn landmarks_fix_position(landmarks: &[[f64; 2]; 4]) -> bool {
    let l = landmarks.map(|l| Vec2::new(l[0], l[1]));
    let mut ata = nalgebra::Matrix2::<f64>::zeros();
    for p in &l[1..] {
        let a = p - l[0];
        ata += a * a.transpose();
    }
    let scale = ata.trace().max(1e-12);
    ata.determinant() / (scale * scale) > 1e-6
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::formation::Formation;

    fn track() -> SlotTrack {
        let f = Formation::from_toml_str(
            "f",
            "f",
            "vehicles = 1\n[parametric]\nx = \"t\"\ny = \"2\"\n",
        )
        .unwrap();
        SlotTrack::new(&f, 0.0, 0.1, 50)
    }

    #[test]
    fn a_relative_state_without_the_own_reading_does_not_see_where_the_formation_is() {
        let at = |dx: f64, dy: f64| {
            let f = Formation::from_toml_str(
                "f",
                "f",
                &format!(
                    "vehicles = 1\n[parametric]\nx = \"{dx} + 3*sin(0.4*t)\"\ny = \"{dy} + t\"\n"
                ),
            )
            .unwrap();
            SlotTrack::new(&f, 0.0, 0.1, 80)
        };
        let mut spec = ObsSpec::paper(SensorKind::Localization);
        spec.frame = Frame::Relative;
        spec.preview = vec![2, 10, 40];
        spec.slot_velocity = true;
        spec.fine_scale = Some(1.0);
        spec.squash = true;
        let obs = |spec: &ObsSpec, dx: f64, dy: f64| {
            let s = VehicleState {
                pos: Vec2::new(dx + 1.5, dy - 2.0),
                vel: Vec2::new(0.3, -0.7),
            };
            let mut out = vec![0f32; spec.dim()];
            spec.observe(&s, &at(dx, dy), 0, 5, &mut out);
            out
        };
        // With the own reading (the shipped presets) the state moves with
        // the formation; without it, it is the same up to rounding.
        assert_ne!(obs(&spec, 0.0, 0.0), obs(&spec, 80.0, 40.0));
        spec.own_reading = false;
        assert_eq!(
            spec.dim(),
            ObsSpec {
                own_reading: true,
                ..spec.clone()
            }
            .dim()
                - 2
        );
        assert_eq!(spec.layout()[0], "own.vx");
        let (a, b) = (obs(&spec, 0.0, 0.0), obs(&spec, 80.0, 40.0));
        let same = a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6);
        assert!(same, "{a:?}\n{b:?}");
    }

    #[test]
    fn a_landmark_fix_recovers_the_position_and_gives_the_localization_state() {
        for p in [(0.0, 0.0), (12.5, -80.0), (-99.0, 99.0), (30.0, 30.0)] {
            let p = Vec2::new(p.0, p.1);
            let d = DEFAULT_LANDMARKS.map(|l| (p - Vec2::new(l[0], l[1])).norm());
            let f = multilaterate(&DEFAULT_LANDMARKS, &d);
            assert!((f - p).norm() < 1e-9, "{p:?} -> {f:?}");
        }
        assert!(landmarks_fix_position(&DEFAULT_LANDMARKS));
        let line = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [5.0, 5.0]];
        assert!(!landmarks_fix_position(&line));
        let mut loc = ObsSpec::paper(SensorKind::Localization);
        loc.frame = Frame::Relative;
        loc.preview = vec![3, 20];
        loc.slot_velocity = true;
        loc.fine_scale = Some(1.0);
        loc.squash = true;
        loc.own_reading = false;
        let fix = ObsSpec {
            sensor: SensorKind::Landmarks,
            position_fix: true,
            ..loc.clone()
        };
        assert_eq!(fix.dim(), loc.dim());
        assert_eq!(fix.layout()[2], "slot-own.fix.x@+0");
        let s = VehicleState {
            pos: Vec2::new(40.0, -7.0),
            vel: Vec2::new(1.0, 2.0),
        };
        let (mut a, mut b) = (vec![0f32; loc.dim()], vec![0f32; fix.dim()]);
        loc.observe(&s, &track(), 0, 7, &mut a);
        fix.observe(&s, &track(), 0, 7, &mut b);
        assert!(
            a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5),
            "{a:?}\n{b:?}"
        );
    }

    #[test]
    fn localization_paper_layout() {
        let spec = ObsSpec::paper(SensorKind::Localization);
        assert_eq!(spec.dim(), 6);
        assert_eq!(
            spec.layout(),
            [
                "own.x",
                "own.y",
                "own.vx",
                "own.vy",
                "slot.x@+0",
                "slot.y@+0"
            ]
        );
        let s = VehicleState {
            pos: Vec2::new(5.0, -10.0),
            vel: Vec2::new(2.5, 0.0),
        };
        let mut out = [0f32; 6];
        spec.observe(&s, &track(), 0, 10, &mut out);
        // slot at k = 10 is (1.0, 2.0)
        assert_eq!(out, [0.5, -1.0, 0.5, 0.0, 0.1, 0.2]);
    }

    #[test]
    fn squash_bounds_every_element_and_keeps_order() {
        let mut spec = ObsSpec::paper(SensorKind::Localization);
        spec.frame = Frame::Relative;
        spec.slot_velocity = true;
        spec.fine_scale = Some(1.0);
        spec.squash = true;
        let tr = track();
        let far = VehicleState {
            pos: Vec2::new(-500.0, 300.0),
            vel: Vec2::new(40.0, -40.0),
        };
        let near = VehicleState {
            pos: Vec2::new(0.9, 1.9),
            vel: Vec2::zeros(),
        };
        let (mut a, mut b) = (vec![0f32; spec.dim()], vec![0f32; spec.dim()]);
        spec.observe(&far, &tr, 0, 10, &mut a);
        spec.observe(&near, &tr, 0, 10, &mut b);
        assert!(a.iter().all(|v| v.abs() < 1.0), "{a:?}");
        // own.x: -50 (normalised) squashes below 0.09 (near), order kept
        assert!(a[0] < b[0]);
        // slot - own x is +0.1 m / 10 = 0.01 near the slot: squash is ~linear there
        assert!((b[4] - 0.01 / 1.01).abs() < 1e-6, "{}", b[4]);
    }

    #[test]
    fn landmarks_relative_with_preview() {
        let mut spec = ObsSpec::paper(SensorKind::Landmarks);
        spec.frame = Frame::Relative;
        spec.preview = vec![5];
        assert_eq!(spec.dim(), 4 + 2 + 4 + 4);
        assert_eq!(spec.layout().len(), spec.dim());
        let s = VehicleState {
            pos: Vec2::new(0.0, 0.0),
            vel: Vec2::zeros(),
        };
        let mut out = vec![0f32; spec.dim()];
        spec.observe(&s, &track(), 0, 0, &mut out);
        let d = |p: Vec2, l: [f64; 2]| (p - Vec2::new(l[0], l[1])).norm();
        let own0 = d(Vec2::zeros(), DEFAULT_LANDMARKS[0]);
        assert!((out[0] as f64 - own0 / 10.0).abs() < 1e-6);
        // preview slot at +5 steps is (0.5, 2.0)
        let want = (d(Vec2::new(0.5, 2.0), DEFAULT_LANDMARKS[2])
            - d(Vec2::zeros(), DEFAULT_LANDMARKS[2]))
            / 10.0;
        assert!((out[10 + 2] as f64 - want).abs() < 1e-6);
    }

    fn all_squares() -> Vec<Square> {
        let mut out = vec![];
        for bits in 0..8u8 {
            out.push(Square {
                flip_x: bits & 1 != 0,
                flip_y: bits & 2 != 0,
                swap: bits & 4 != 0,
            });
        }
        out
    }

    #[test]
    fn each_square_symmetry_maps_actions_as_it_maps_their_accelerations() {
        for g in all_squares() {
            for c in Action::ALL {
                let w = g.to_world(c);
                assert_eq!(g.to_canonical(w), c, "{g:?} {c:?}");
                // the world action's acceleration, seen in the canonical
                // frame, is the canonical action's
                let a = w.acceleration(1.0);
                let mut v = [a.x as f32, a.y as f32];
                g.apply(&mut v);
                let want = c.acceleration(1.0);
                assert!(v == [want.x as f32, want.y as f32], "{g:?} {c:?} {v:?}");
            }
        }
    }

    #[test]
    fn turned_or_mirrored_scenes_have_one_canonical_state() {
        let mut spec = ObsSpec::paper(SensorKind::Localization);
        spec.frame = Frame::Relative;
        spec.own_reading = false;
        spec.preview = vec![5, 20];
        spec.slot_velocity = true;
        spec.fine_scale = Some(0.3);
        spec.squash = true;
        spec.symmetric = true;
        assert_eq!(spec.symmetry_problem(), None);
        // a slot weaving ahead at 3 m/s, and the vehicle behind it and
        // drifting sideways; then the same scene under each symmetry of
        // the square, written as maps of the plane (x, y) -> (X, Y)
        let (ex, ey) = ("3*t + 1", "2 + sin(t)");
        type Map = fn(f64, f64) -> (f64, f64);
        let maps: [(&str, &str, Map); 8] = [
            ("{x}", "{y}", |x, y| (x, y)),
            ("-({y})", "{x}", |x, y| (-y, x)),
            ("-({x})", "-({y})", |x, y| (-x, -y)),
            ("{y}", "-({x})", |x, y| (y, -x)),
            ("{x}", "-({y})", |x, y| (x, -y)),
            ("-({x})", "{y}", |x, y| (-x, y)),
            ("{y}", "{x}", |x, y| (y, x)),
            ("-({y})", "-({x})", |x, y| (-y, -x)),
        ];
        let mut first: Option<Vec<f32>> = None;
        for (mx, my, m) in maps {
            let fx = mx.replace("{x}", ex).replace("{y}", ey);
            let fy = my.replace("{x}", ex).replace("{y}", ey);
            let f = Formation::from_toml_str(
                "f",
                "f",
                &format!("vehicles = 1\n[parametric]\nx = \"{fx}\"\ny = \"{fy}\"\n"),
            )
            .unwrap();
            let tr = SlotTrack::new(&f, 0.0, 0.1, 60);
            let (px, py) = m(-0.4, 1.5);
            let (vx, vy) = m(2.0, -0.7);
            let s = VehicleState {
                pos: Vec2::new(px, py),
                vel: Vec2::new(vx, vy),
            };
            let mut out = vec![0f32; spec.dim()];
            spec.observe(&s, &tr, 0, 10, &mut out);
            let g = spec.canonicalise(&mut out);
            let r: (f32, f32) = out[2..2 + 2 * 3]
                .chunks_exact(2)
                .fold((0.0, 0.0), |a, p| (a.0 + p[0], a.1 + p[1]));
            assert!(r.0 >= r.1 && r.1 >= 0.0, "{g:?}: reference {r:?}");
            match &first {
                None => first = Some(out),
                Some(want) => {
                    let worst = want
                        .iter()
                        .zip(&out)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0f32, f32::max);
                    assert!(worst < 1e-5, "{mx},{my}: differs by {worst}");
                }
            }
        }
    }

    #[test]
    fn a_symmetric_state_needs_relative_positions_without_the_own_reading() {
        let mut spec = ObsSpec::paper(SensorKind::Landmarks);
        spec.symmetric = true;
        assert!(spec.symmetry_problem().is_some());
        spec.frame = Frame::Relative;
        spec.own_reading = false;
        assert!(spec.symmetry_problem().unwrap().contains("position"));
        spec.position_fix = true;
        assert_eq!(spec.symmetry_problem(), None);
    }
}
