//! Time-varying formations: the TOML file format, its loader and the slot
//! trajectories it defines (the README's "Formation files" shows examples).
//!
//! A formation gives every slot `i` of `n` a position `(x, y)` in metres as a
//! function of time `t` in seconds, in one of three ways:
//!
//! * `[parametric]`: one pair of expressions in `t`, `i`, `n` for all slots;
//! * `[[slot]]`: one pair of expressions in `t` (and `i`, `n`) per slot;
//! * `[[keyframe]]`: time-stamped slot positions, interpolated linearly or
//!   smoothly (zero velocity at each keyframe), optionally repeating.
//!
//! Expressions are in f64 throughout (no integer-division surprises); the
//! grammar is in `expr`'s comment. Allowed names: `t`, `i`, `n`, the file's
//! `[constants]`, `pi`/`PI`/`π`, `tau`/`TAU`/`τ`, `e`/`E`. Functions: `sin
//! cos tan asin acos atan sinh cosh tanh exp ln log log2 log10 sqrt cbrt abs
//! signum floor ceil round trunc fract`; infix `a min b`, `a max b`, `y
//! atan2 x`; operators `+ - * / ^`.
//!
//! A formation may be infeasible for the dynamics (sharp corners, speeds
//! beyond what a_max allows); that is allowed on purpose (the paper's Fig. 5).
//! It must only be finite everywhere it is sampled.

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::Deserialize;
use toml::Spanned;

use crate::core::diag::{Source, SourceError, SourceErrors};
use expr::Expr;

mod expr;
use crate::core::sim::Vec2;

mod scale;
mod track;

pub use scale::MIN_SLOT_SEPARATION;
pub use track::SlotTrack;

/// At most this many slots: MAVLink system ids 1..=254.
pub const MAX_SLOTS: usize = 254;

/// How long after t = 0 a loader samples a formation to check it is finite, s.
/// Covers a paper episode (400 steps of 0.1 s) with margin for previews.
pub const DEFAULT_CHECK_DURATION: f64 = 60.0;

/// Sampling step of that check, s.
const CHECK_STEP: f64 = 0.05;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFormation {
    name: Option<Spanned<String>>,
    #[serde(default)]
    description: String,
    vehicles: Spanned<scale::RawCount>,
    /// The author's statement of whether bounded-acceleration vehicles can
    /// follow it; shown in tables, not used by any controller.
    feasible: Option<bool>,
    check_duration: Option<Spanned<f64>>,
    #[serde(default)]
    constants: BTreeMap<String, Spanned<f64>>,
    parametric: Option<RawExprPair>,
    slot: Option<Vec<RawExprPair>>,
    keyframe: Option<Vec<RawKeyframe>>,
    interpolation: Option<Spanned<String>>,
    repeat: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExprPair {
    x: Spanned<String>,
    y: Spanned<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawKeyframe {
    t: Spanned<f64>,
    slots: Spanned<Vec<[f64; 2]>>,
}

/// Where a variable of a compiled expression gets its value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// Straight segments at constant speed between keyframes.
    Linear,
    /// Cosine easing: each segment starts and ends at rest.
    Smooth,
}

#[derive(Debug, Clone)]
enum Kind {
    Parametric {
        x: Expr,
        y: Expr,
    },
    PerSlot(Vec<(Expr, Expr)>),
    Keyframes {
        times: Vec<f64>,
        slots: Vec<Vec<Vec2>>,
        interp: Interpolation,
        repeat: bool,
    },
}

/// A loaded, validated formation.
#[derive(Debug, Clone)]
pub struct Formation {
    pub name: String,
    pub description: String,
    /// Where it was loaded from (for messages).
    pub origin: String,
    /// The count this instance is flown with (for a range, its low end
    /// until [`Formation::with_vehicles`] picks another).
    pub vehicles: usize,
    /// The counts it may be flown with, inclusive; one count unless the
    /// file gives a range.
    pub counts: (usize, usize),
    pub feasible: Option<bool>,
    kind: Kind,
}

/// The `[constants]` table; `t`, `i`, `n` and non-finite values refused.
fn compile_constants(
    raw: &RawFormation,
    src: &Source<'_>,
    errs: &mut Vec<SourceError>,
) -> BTreeMap<String, f64> {
    let mut constants = BTreeMap::new();
    for (k, v) in &raw.constants {
        let why = if ["t", "i", "n"].contains(&k.as_str()) {
            "`t`, `i` and `n` are reserved"
        } else if !v.get_ref().is_finite() {
            "must be a finite number"
        } else {
            constants.insert(k.clone(), *v.get_ref());
            continue;
        };
        errs.push(src.error(Some(v.span()), format!("constants.{k}"), why));
    }
    constants
}

/// One expression compiled, or its error pushed at its span.
fn compile_expr(
    e: &Spanned<String>,
    key: String,
    constants: &BTreeMap<String, f64>,
    src: &Source<'_>,
    errs: &mut Vec<SourceError>,
) -> Option<Expr> {
    match Expr::compile(e.get_ref(), constants) {
        Ok(x) => Some(x),
        Err(m) => {
            errs.push(src.error(Some(e.span()), key, m));
            None
        }
    }
}

/// The error for an expression that goes non-finite at slot `i`, time `t`.
fn not_finite_error(
    raw: &RawFormation,
    src: &Source<'_>,
    i: usize,
    t: f64,
    key: String,
) -> SourceErrors {
    let pick = |x: &Spanned<String>, y: &Spanned<String>| {
        if key.ends_with('x') {
            x.span()
        } else {
            y.span()
        }
    };
    let sp = match (&raw.parametric, &raw.slot) {
        (Some(p), _) => Some(pick(&p.x, &p.y)),
        (_, Some(s)) => s.get(i).map(|s| pick(&s.x, &s.y)),
        _ => None,
    };
    SourceErrors::from(src.error(
        sp,
        key.clone(),
        format!("is not finite at t = {t:.2} s for slot i = {i}"),
    ))
}

/// Per-slot expressions: one `[[slot]]` table per vehicle.
fn compile_slots(
    slots: &[RawExprPair],
    n: usize,
    constants: &BTreeMap<String, f64>,
    src: &Source<'_>,
    errs: &mut Vec<SourceError>,
) -> Option<Kind> {
    if slots.len() != n {
        let sp = slots.first().map(|s| s.x.span());
        errs.push(src.error(
            sp,
            "slot",
            format!(
                "{} [[slot]] tables for vehicles = {n}; give one per vehicle",
                slots.len()
            ),
        ));
    }
    let mut out = Vec::new();
    for (k, s) in slots.iter().enumerate() {
        let x = compile_expr(&s.x, format!("slot[{k}].x"), constants, src, errs);
        let y = compile_expr(&s.y, format!("slot[{k}].y"), constants, src, errs);
        if let (Some(x), Some(y)) = (x, y) {
            out.push((x, y));
        }
    }
    (out.len() == slots.len() && slots.len() == n).then_some(Kind::PerSlot(out))
}

/// A keyframed formation's times and positions, every problem pushed to
/// `errs`; the kind only when this part had none.
fn compile_keyframes(
    raw: &RawFormation,
    kfs: &[RawKeyframe],
    n: usize,
    src: &Source<'_>,
    errs: &mut Vec<SourceError>,
) -> Option<Kind> {
    let span = |s: &std::ops::Range<usize>| Some(s.clone());
    let interp = match raw
        .interpolation
        .as_ref()
        .map(|s| (s.get_ref().as_str(), s.span()))
    {
        None | Some(("linear", _)) => Interpolation::Linear,
        Some(("smooth", _)) => Interpolation::Smooth,
        Some((other, sp)) => {
            errs.push(src.error(
                Some(sp),
                "interpolation",
                format!("unknown interpolation `{other}` (use \"linear\" or \"smooth\")"),
            ));
            Interpolation::Linear
        }
    };
    let before = errs.len();
    if kfs.is_empty() {
        errs.push(src.error(None, "keyframe", "at least one [[keyframe]] is needed"));
    }
    let mut times = Vec::new();
    let mut slots = Vec::new();
    for (k, kf) in kfs.iter().enumerate() {
        let t = *kf.t.get_ref();
        if !t.is_finite() {
            errs.push(src.error(
                span(&kf.t.span()),
                format!("keyframe[{k}].t"),
                "must be a finite time",
            ));
        } else if let Some(prev) = times.last() {
            if t <= *prev {
                errs.push(src.error(
                    span(&kf.t.span()),
                    format!("keyframe[{k}].t"),
                    format!("keyframes out of order: t = {t} does not come after t = {prev}"),
                ));
            }
        }
        times.push(t);
        let s = kf.slots.get_ref();
        if s.len() != n {
            errs.push(src.error(
                span(&kf.slots.span()),
                format!("keyframe[{k}].slots"),
                format!("{} positions for vehicles = {n}", s.len()),
            ));
        }
        if s.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
            errs.push(src.error(
                span(&kf.slots.span()),
                format!("keyframe[{k}].slots"),
                "positions must be finite",
            ));
        }
        slots.push(s.iter().map(|p| Vec2::new(p[0], p[1])).collect());
    }
    if raw.repeat == Some(true) && kfs.len() < 2 {
        errs.push(src.error(
            None,
            "repeat",
            "a repeating keyframe formation needs two keyframes or more",
        ));
    }
    (errs.len() == before).then(|| Kind::Keyframes {
        times,
        slots,
        interp,
        repeat: raw.repeat.unwrap_or(false),
    })
}

impl Formation {
    /// Parses and validates one formation file's text. `origin` names the file
    /// in every error; `default_name` is used when the file has no `name`.
    pub fn from_toml_str(
        origin: &str,
        default_name: &str,
        text: &str,
    ) -> Result<Formation, SourceErrors> {
        let src = Source::new(origin, text);
        let raw: RawFormation =
            toml::from_str(text).map_err(|e| SourceErrors::from(src.from_toml(&e)))?;
        let mut errs = Vec::new();
        let span = |s: &std::ops::Range<usize>| Some(s.clone());

        let counts = scale::counts(&raw, &src, &mut errs);
        let n = counts.0;

        let constants = compile_constants(&raw, &src, &mut errs);

        let check_duration = match &raw.check_duration {
            Some(d) if !(d.get_ref().is_finite() && *d.get_ref() > 0.0) => {
                errs.push(src.error(
                    span(&d.span()),
                    "check_duration",
                    "must be a positive number of seconds",
                ));
                DEFAULT_CHECK_DURATION
            }
            Some(d) => *d.get_ref(),
            None => DEFAULT_CHECK_DURATION,
        };

        let defined = [
            raw.parametric.is_some(),
            raw.slot.is_some(),
            raw.keyframe.is_some(),
        ];
        let kinds = defined.iter().filter(|b| **b).count();
        if kinds != 1 {
            errs.push(src.error(
                None,
                "",
                format!(
                    "define the slots in exactly one way: [parametric], [[slot]] or [[keyframe]] ({} given)",
                    kinds
                ),
            ));
        }
        if raw.keyframe.is_none() {
            if let Some(i) = &raw.interpolation {
                errs.push(src.error(
                    span(&i.span()),
                    "interpolation",
                    "only applies to [[keyframe]] formations",
                ));
            }
        }

        let compile = |e: &Spanned<String>, key: String, errs: &mut Vec<SourceError>| {
            compile_expr(e, key, &constants, &src, errs)
        };

        let mut kind = None;
        if let Some(p) = &raw.parametric {
            let x = compile(&p.x, "parametric.x".into(), &mut errs);
            let y = compile(&p.y, "parametric.y".into(), &mut errs);
            if let (Some(x), Some(y)) = (x, y) {
                kind = Some(Kind::Parametric { x, y });
            }
        }
        if let Some(slots) = &raw.slot {
            if let Some(k) = compile_slots(slots, n, &constants, &src, &mut errs) {
                kind = Some(k);
            }
        }
        if let Some(kfs) = &raw.keyframe {
            if let Some(k) = compile_keyframes(&raw, kfs, n, &src, &mut errs) {
                kind = Some(k);
            }
        }

        let name = raw
            .name
            .as_ref()
            .map(|s| s.get_ref().clone())
            .unwrap_or_else(|| default_name.to_string());
        if let Some(nm) = &raw.name {
            if nm.get_ref().trim().is_empty() || nm.get_ref().contains(char::is_whitespace) {
                errs.push(src.error(
                    span(&nm.span()),
                    "name",
                    "must be a non-empty name without spaces",
                ));
            }
        }

        if !errs.is_empty() {
            return Err(SourceErrors(errs));
        }
        let f = Formation {
            name,
            description: raw.description.clone(),
            origin: origin.to_string(),
            vehicles: n,
            counts,
            feasible: raw.feasible,
            kind: kind.expect("exactly one kind validated above"),
        }
        .for_count(n);
        f.check_finite(check_duration, CHECK_STEP)
            .map_err(|(i, t, key)| not_finite_error(&raw, &src, i, t, key))?;
        if counts.1 != n {
            let top = f.for_count(counts.1);
            // Coarser at the top of a range: 250 slots at 0.05 s would make
            // every start of the CLI half a second slower; each count a
            // swarm flies is checked at the full rate when it is built.
            top.check_finite(check_duration, 1.0)
                .map_err(|(i, t, key)| not_finite_error(&raw, &src, i, t, key))?;
        }
        Ok(f)
    }

    fn check_finite(&self, duration: f64, step: f64) -> Result<(), (usize, f64, String)> {
        let steps = (duration / step).ceil() as usize;
        for i in 0..self.vehicles {
            for k in 0..=steps {
                let t = k as f64 * step;
                let p = self.position(i, t);
                if !p.x.is_finite() {
                    return Err((i, t, self.expr_key(i, 'x')));
                }
                if !p.y.is_finite() {
                    return Err((i, t, self.expr_key(i, 'y')));
                }
            }
        }
        Ok(())
    }

    fn expr_key(&self, i: usize, axis: char) -> String {
        match &self.kind {
            Kind::Parametric { .. } => format!("parametric.{axis}"),
            Kind::PerSlot(_) => format!("slot[{i}].{axis}"),
            Kind::Keyframes { .. } => "keyframe".into(),
        }
    }

    /// A short word for the definition kind, for listings.
    pub fn kind_name(&self) -> &'static str {
        match self.kind {
            Kind::Parametric { .. } => "parametric",
            Kind::PerSlot(_) => "per-slot",
            Kind::Keyframes { .. } => "keyframes",
        }
    }

    /// This formation flown by `n` vehicles, its expressions built for
    /// that count (see `Expr::for_count`); no check that `n` is allowed.
    fn for_count(&self, n: usize) -> Formation {
        let kind = match &self.kind {
            Kind::Parametric { x, y } => Kind::Parametric {
                x: x.for_count(n),
                y: y.for_count(n),
            },
            Kind::PerSlot(v) => Kind::PerSlot(
                v.iter()
                    .map(|(x, y)| (x.for_count(n), y.for_count(n)))
                    .collect(),
            ),
            k @ Kind::Keyframes { .. } => k.clone(),
        };
        Formation {
            vehicles: n,
            kind,
            ..self.clone()
        }
    }

    /// Position of slot `i` at formation time `t`, m.
    pub fn position(&self, i: usize, t: f64) -> Vec2 {
        let n = self.vehicles;
        match &self.kind {
            Kind::Parametric { x, y } => Vec2::new(x.eval(t, i, n), y.eval(t, i, n)),
            Kind::PerSlot(v) => {
                let (x, y) = &v[i.min(v.len() - 1)];
                Vec2::new(x.eval(t, i, n), y.eval(t, i, n))
            }
            Kind::Keyframes {
                times,
                slots,
                interp,
                repeat,
            } => keyframe_position(times, slots, *interp, *repeat, i, t),
        }
    }

    /// Mean of all slot positions at `t`: the formation centre.
    pub fn centre(&self, t: f64) -> Vec2 {
        let mut c = Vec2::zeros();
        for i in 0..self.vehicles {
            c += self.position(i, t);
        }
        c / self.vehicles as f64
    }
}

fn keyframe_position(
    times: &[f64],
    slots: &[Vec<Vec2>],
    interp: Interpolation,
    repeat: bool,
    i: usize,
    t: f64,
) -> Vec2 {
    let first = times[0];
    let last = *times.last().unwrap_or(&first);
    let mut t = t;
    if repeat && last > first && t > last {
        t = first + (t - first).rem_euclid(last - first);
    }
    if t <= first {
        return slots[0][i];
    }
    if t >= last {
        return slots[slots.len() - 1][i];
    }
    // First keyframe strictly after t; the segment is [k-1, k].
    let k = times.partition_point(|&tk| tk <= t);
    let (t0, t1) = (times[k - 1], times[k]);
    let mut s = (t - t0) / (t1 - t0);
    if interp == Interpolation::Smooth {
        s = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
    }
    slots[k - 1][i] * (1.0 - s) + slots[k][i] * s
}

/// Which formation set a file belongs to: the paper's F_training and
/// F_test, and the shapes for any number of vehicles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SetName {
    Train,
    Test,
    Swarm,
}

impl SetName {
    pub fn dir(self) -> &'static str {
        match self {
            SetName::Train => "train",
            SetName::Test => "test",
            SetName::Swarm => "swarm",
        }
    }
}

impl std::str::FromStr for SetName {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "train" | "training" => Ok(SetName::Train),
            "test" => Ok(SetName::Test),
            "swarm" => Ok(SetName::Swarm),
            o => Err(format!(
                "unknown formation set `{o}` (use train, test or swarm)"
            )),
        }
    }
}

/// Built instances by (formation index, count).
type Instances = BTreeMap<(usize, usize), Arc<Formation>>;

/// A named collection of formations, in file-name order (deterministic).
#[derive(Debug, Clone, Default)]
pub struct FormationSet {
    pub formations: Vec<Arc<Formation>>,
    /// Instances of formations for other counts, built once each: checking
    /// a 250-slot instance takes longer than a control step.
    instances: Arc<std::sync::Mutex<Instances>>,
}

// The shipped library, compiled in by build.rs so the binary works from any
// directory: (set, file name, text).
include!(concat!(env!("OUT_DIR"), "/embedded_formations.rs"));

impl FormationSet {
    /// The shipped formations of one set, as compiled into the binary.
    pub fn embedded(set: SetName) -> Result<FormationSet, SourceErrors> {
        let mut errs = Vec::new();
        let mut formations = Vec::new();
        for (dir, file, text) in EMBEDDED_FORMATIONS {
            if *dir != set.dir() {
                continue;
            }
            let origin = format!("formations/{dir}/{file}");
            let stem = file.trim_end_matches(".toml");
            match Formation::from_toml_str(&origin, stem, text) {
                Ok(f) => formations.push(Arc::new(f)),
                Err(e) => errs.extend(e.0),
            }
        }
        if !errs.is_empty() {
            return Err(SourceErrors(errs));
        }
        FormationSet::from_vec(formations)
    }

    /// Formations loaded one by one: every error of every file at once.
    pub fn from_results(
        loaded: impl IntoIterator<Item = Result<Formation, SourceErrors>>,
    ) -> Result<FormationSet, SourceErrors> {
        let mut errs = Vec::new();
        let mut formations = Vec::new();
        for f in loaded {
            match f {
                Ok(f) => formations.push(Arc::new(f)),
                Err(e) => errs.extend(e.0),
            }
        }
        if !errs.is_empty() {
            return Err(SourceErrors(errs));
        }
        FormationSet::from_vec(formations)
    }

    fn from_vec(formations: Vec<Arc<Formation>>) -> Result<FormationSet, SourceErrors> {
        let mut seen: BTreeMap<&str, &str> = BTreeMap::new();
        let mut errs = Vec::new();
        for f in &formations {
            if let Some(prev) = seen.insert(&f.name, &f.origin) {
                errs.push(SourceError {
                    file: f.origin.clone(),
                    line: 0,
                    key: "name".into(),
                    message: format!("formation name `{}` is also used by {prev}", f.name),
                });
            }
        }
        if !errs.is_empty() {
            return Err(SourceErrors(errs));
        }
        Ok(FormationSet::new(formations))
    }

    /// A set of these formations, in this order.
    pub fn new(formations: Vec<Arc<Formation>>) -> FormationSet {
        FormationSet {
            formations,
            instances: Default::default(),
        }
    }

    /// Formation `index` for `n` vehicles (the formation itself when that
    /// is its count), or why it cannot be flown by that many.
    pub fn instance(&self, index: usize, n: usize) -> Result<Arc<Formation>, String> {
        let f = self
            .formations
            .get(index)
            .ok_or_else(|| format!("no formation {index}"))?;
        if n == f.vehicles {
            return Ok(f.clone());
        }
        let mut cache = self.instances.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(g) = cache.get(&(index, n)) {
            return Ok(g.clone());
        }
        let g = Arc::new(f.with_vehicles(n)?);
        cache.insert((index, n), g.clone());
        Ok(g)
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.formations.iter().position(|f| f.name == name)
    }

    pub fn get(&self, name: &str) -> Option<&Arc<Formation>> {
        self.formations.iter().find(|f| f.name == name)
    }

    pub fn names(&self) -> Vec<&str> {
        self.formations.iter().map(|f| f.name.as_str()).collect()
    }

    pub fn len(&self) -> usize {
        self.formations.len()
    }

    pub fn is_empty(&self) -> bool {
        self.formations.is_empty()
    }

    /// Keeps only the named formation; errors list the available names.
    pub fn select(&self, name: &str) -> Result<FormationSet, String> {
        match self.get(name) {
            Some(f) => Ok(FormationSet::new(vec![f.clone()])),
            None => Err(format!(
                "no formation named `{name}`; available: {}",
                self.names().join(", ")
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Formation, SourceErrors> {
        Formation::from_toml_str("f.toml", "f", text)
    }

    #[test]
    fn parametric_uses_float_arithmetic_and_constants() {
        let f = parse(
            "vehicles = 5\n[constants]\nr = 3\n[parametric]\nx = \"r * cos(2*pi*i/n + t)\"\ny = \"r * sin(2*pi*i/n + t)\"\n",
        )
        .unwrap();
        let p = f.position(1, 0.0);
        let a = std::f64::consts::TAU / 5.0;
        assert!((p - Vec2::new(3.0 * a.cos(), 3.0 * a.sin())).norm() < 1e-12);
        assert!((f.centre(0.7)).norm() < 1e-12);
    }

    #[test]
    fn keyframes_linear_smooth_and_repeat() {
        let text = "vehicles = 1\nrepeat = true\n[[keyframe]]\nt = 0\nslots = [[0, 0]]\n[[keyframe]]\nt = 2\nslots = [[4, 0]]\n[[keyframe]]\nt = 4\nslots = [[0, 0]]\n";
        let f = parse(text).unwrap();
        assert!((f.position(0, 1.0) - Vec2::new(2.0, 0.0)).norm() < 1e-12);
        assert!((f.position(0, 5.0) - Vec2::new(2.0, 0.0)).norm() < 1e-12); // repeated
        assert_eq!(f.position(0, -1.0), Vec2::zeros());
        let s = parse(&text.replace("repeat = true", "interpolation = \"smooth\"")).unwrap();
        assert!(
            (s.position(0, 0.5).x - 2.0 * (1.0 - (std::f64::consts::PI / 4.0).cos())).abs() < 1e-12
        );
        assert_eq!(s.position(0, 9.0), Vec2::zeros()); // held after the end
    }

    #[test]
    fn errors_name_line_and_key() {
        let e = parse("vehicles = 3\n[parametric]\nx = \"t +\"\ny = \"foo * t\"\n").unwrap_err();
        assert_eq!(e.0.len(), 2, "{e}");
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (3, "parametric.x"));
        assert_eq!((e.0[1].line, e.0[1].key.as_str()), (4, "parametric.y"));
        assert!(e.0[1].message.contains("unknown name `foo`"));

        let e = parse("vehicles = 0\n[parametric]\nx = \"t\"\ny = \"t\"\n").unwrap_err();
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (1, "vehicles"));

        let e = parse("vehicles = 1\n[[keyframe]]\nt = 2\nslots = [[0,0]]\n[[keyframe]]\nt = 1\nslots = [[0,0]]\n").unwrap_err();
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (6, "keyframe[1].t"));
        assert!(e.0[0].message.contains("out of order"));

        let e =
            parse("vehicles = 2\ncolour = 1\n[parametric]\nx = \"t\"\ny = \"t\"\n").unwrap_err();
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (2, "colour"));

        let e = parse("vehicles = 2\n[parametric]\nx = \"1/(t-1)\"\ny = \"t\"\n").unwrap_err();
        assert_eq!(e.0[0].key, "parametric.x");
        assert!(e.0[0].message.contains("not finite"), "{}", e.0[0]);

        let e = parse("vehicles = 2\n[[keyframe]]\nt = 0\nslots = [[0,0]]\n").unwrap_err();
        assert_eq!((e.0[0].line, e.0[0].key.as_str()), (4, "keyframe[0].slots"));

        let e = parse("vehicles = 2\n").unwrap_err();
        assert!(e.0[0].message.contains("exactly one way"));
    }

    #[test]
    fn track_differences_match_analytic_circle() {
        let f = parse("vehicles = 1\n[parametric]\nx = \"5*cos(0.5*t)\"\ny = \"5*sin(0.5*t)\"\n")
            .unwrap();
        let tr = SlotTrack::new(&f, 0.0, 0.1, 100);
        let k = 40;
        let t: f64 = 4.0;
        let v = Vec2::new(-2.5 * (0.5 * t).sin(), 2.5 * (0.5 * t).cos());
        let a = Vec2::new(-1.25 * (0.5 * t).cos(), -1.25 * (0.5 * t).sin());
        assert!((tr.vel(0, k) - v).norm() < 1e-2);
        assert!((tr.acc(0, k) - a).norm() < 1e-2);
        assert_eq!(tr.pos(0, 10_000), tr.pos(0, 99));
    }

    #[test]
    fn shipped_sets_load_and_differ() {
        let train = FormationSet::embedded(SetName::Train).unwrap();
        let test = FormationSet::embedded(SetName::Test).unwrap();
        assert!(train.len() >= 8, "{} training formations", train.len());
        assert!(test.len() >= 4);
        assert!(test.get("figure-eight-5").is_some());
        for f in &test.formations {
            assert!(train.get(&f.name).is_none(), "{} is in both sets", f.name);
            // Different trajectories, not just different names.
            for g in &train.formations {
                if g.vehicles == f.vehicles {
                    let same = (0..f.vehicles).all(|i| {
                        (0..50).all(|k| {
                            (f.position(i, k as f64) - g.position(i, k as f64)).norm() < 1e-6
                        })
                    });
                    assert!(!same, "{} and {} are the same formation", f.name, g.name);
                }
            }
        }
    }
}
