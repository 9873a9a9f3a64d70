//! A procedural formation generator: random formations of every kind the
//! file format can express, written as formation files (so they are checked,
//! plotted, evaluated and flown like the library's), for training on many
//! shapes and for held-out benchmarks nobody tuned against.
//!
//! Families:
//! * `fourier`: slots phase-spaced along a smooth closed curve whose x and y
//!   are random Fourier series;
//! * `polygon`: slots chasing round a polygon or star with random corner
//!   angles (keyframes at every corner, linear in between);
//! * `translate`: a rigid shape whose centre moves along a random straight
//!   path with a weave and a drift;
//! * `rotate`: a shape that turns, scales and breathes about a fixed centre;
//! * `reconfigure`: keyframed moves between random shapes, holding each;
//! * `mixture`: a rotating, breathing shape whose centre flies a Fourier curve.
//!
//! Every formation has 3 to 12 vehicles, starts within ±100 m of the origin,
//! points any way, and draws its speed so both feasible and infeasible ones
//! occur. Feasibility is computed, not guessed (see [`required_accel`]).
//! The same seed gives the same files.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::core::diag::SourceErrors;
use crate::core::formation::{Formation, FormationSet};
use crate::core::rng;
use crate::core::sim::Vec2;

/// The families, in the order `all` cycles through them.
pub const FAMILIES: &[&str] = &[
    "fourier",
    "polygon",
    "translate",
    "rotate",
    "reconfigure",
    "mixture",
];

/// How long feasibility is checked for, s: one paper episode (400 steps of
/// 0.1 s) and 4 s beyond it, as far as the agents' preview first reached
/// (kept when it grew, so a seed keeps generating the same set).
pub const CHECK_SECONDS: f64 = 44.0;
/// Sampling step of the feasibility check, s.
pub const CHECK_STEP: f64 = 0.05;
/// The most a generated formation may be asked to generate in one call.
pub const MAX_COUNT: usize = 10_000;

/// One generated formation: its file name stem and the file's text.
#[derive(Debug, Clone, PartialEq)]
pub struct Generated {
    pub name: String,
    pub family: &'static str,
    pub text: String,
    /// The largest |ax| + |ay| any slot needs over [`CHECK_SECONDS`], m/s².
    pub need: f64,
    pub feasible: bool,
}

/// The acceleration a formation asks of its slots: the largest |ax| + |ay|
/// of any slot over `[0, duration]`, from second differences with step `h`.
///
/// Why |ax| + |ay|: the five actions accelerate along one axis at a time
/// (±a_max in x or in y, or nothing), so averaged over a few steps a vehicle
/// can produce exactly the accelerations in the diamond |ax| + |ay| <= a_max
/// (the convex hull of the five). A slot path is feasible when its need
/// stays inside that diamond at every instant; a corner (a jump in velocity)
/// needs an unbounded acceleration and is never feasible.
pub fn required_accel(f: &Formation, duration: f64, h: f64) -> f64 {
    let steps = (duration / h).ceil() as usize;
    let mut need: f64 = 0.0;
    for i in 0..f.vehicles {
        let p = |k: usize| f.position(i, k as f64 * h);
        let (mut a, mut b) = (p(0), p(1));
        for k in 2..=steps {
            let c = p(k);
            let acc = (c - 2.0 * b + a) / (h * h);
            need = need.max(acc.x.abs() + acc.y.abs());
            a = b;
            b = c;
        }
    }
    need
}

/// Why generation was refused (exit 2 at the command line).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GenerateError {
    #[error("unknown family `{0}` (families: {families}, or all)", families = FAMILIES.join(", "))]
    Family(String),
    #[error("--count {0}: must be 1 to {MAX_COUNT}")]
    Count(usize),
    #[error("generated formation {name} does not load (a generator bug): {errors}")]
    Invalid { name: String, errors: SourceErrors },
}

/// `count` formations of `family` (or `all`, cycling) from `seed`, checked
/// by the loader and with `feasible` computed against `a_max`.
pub fn generate(
    family: &str,
    seed: u64,
    count: usize,
    a_max: f64,
) -> Result<Vec<Generated>, GenerateError> {
    if family != "all" && !FAMILIES.contains(&family) {
        return Err(GenerateError::Family(family.to_string()));
    }
    if count == 0 || count > MAX_COUNT {
        return Err(GenerateError::Count(count));
    }
    let mut out = Vec::with_capacity(count);
    for k in 0..count {
        let fam = if family == "all" {
            FAMILIES[k % FAMILIES.len()]
        } else {
            FAMILIES
                .iter()
                .copied()
                .find(|f| *f == family)
                .unwrap_or("fourier")
        };
        let name = format!("gen-{fam}-s{seed}-{k:04}");
        let mut r = rng::stream(seed, "formation-generator", k as u64);
        let body = match fam {
            "fourier" => fourier(&mut r),
            "polygon" => polygon(&mut r),
            "translate" => translate(&mut r),
            "rotate" => rotate(&mut r),
            "reconfigure" => reconfigure(&mut r),
            _ => mixture(&mut r),
        };
        // Parse it back: what is written is what the loader accepts.
        let probe = Formation::from_toml_str(&name, &name, &body.text).map_err(|errors| {
            GenerateError::Invalid {
                name: name.clone(),
                errors,
            }
        })?;
        let need = required_accel(&probe, CHECK_SECONDS, CHECK_STEP);
        let feasible = need <= a_max;
        let text = format!(
            "# Generated: `swarmgate formations generate --family {family} --seed {seed}` (#{k}, family {fam}).\n\
             # Feasibility: the largest |ax|+|ay| any slot needs over {CHECK_SECONDS} s is {need:.2} m/s^2;\n\
             # the five actions give at most a_max = {a_max} m/s^2 of it, so feasible = {feasible}.\n\
             description = \"{}\"\nvehicles = {}\nfeasible = {feasible}\n{}",
            body.description, body.vehicles, body.text_after_header
        );
        out.push(Generated {
            name,
            family: fam,
            text,
            need,
            feasible,
        });
    }
    Ok(out)
}

/// A generated set named on the command line as `gen:FAMILY:SEED:COUNT`
/// (for example `gen:all:9000:120`): the same formations `formations
/// generate` would write, made in memory, feasibility judged against the
/// default a_max of 2 m/s². `None` when `spec` is not of that form.
pub fn generated_set(spec: &str) -> Option<Result<FormationSet, String>> {
    let rest = spec.strip_prefix("gen:")?;
    let parts: Vec<&str> = rest.split(':').collect();
    let usage = || {
        format!("--set `{spec}`: a generated set is gen:FAMILY:SEED:COUNT, e.g. gen:all:9000:120")
    };
    let [family, seed, count] = parts[..] else {
        return Some(Err(usage()));
    };
    let (Ok(seed), Ok(count)) = (seed.parse::<u64>(), count.parse::<usize>()) else {
        return Some(Err(usage()));
    };
    let made = match generate(family, seed, count, 2.0) {
        Ok(m) => m,
        Err(e) => return Some(Err(format!("--set `{spec}`: {e}"))),
    };
    let origin = |g: &Generated| format!("{spec}/{}", g.name);
    Some(
        FormationSet::from_results(
            made.iter()
                .map(|g| Formation::from_toml_str(&origin(g), &g.name, &g.text)),
        )
        .map_err(|e| e.to_string()),
    )
}

/// A family's output before the common header is added.
struct Body {
    description: String,
    vehicles: usize,
    /// Everything after `vehicles = N` (constants, slots or keyframes).
    text_after_header: String,
    /// The whole text as the loader sees it (header without `feasible`).
    text: String,
}

fn body(description: String, vehicles: usize, rest: String) -> Body {
    let text = format!("description = \"{description}\"\nvehicles = {vehicles}\n{rest}");
    Body {
        description,
        vehicles,
        text_after_header: rest,
        text,
    }
}

/// Shared draws: vehicle count, centre within ±100 m, heading, speed.
struct Common {
    n: usize,
    centre: Vec2,
    heading: f64,
    /// Typical slot speed, m/s: 0.5 to 5.5, so feasible and infeasible
    /// formations both occur.
    speed: f64,
}

fn common(r: &mut ChaCha8Rng) -> Common {
    Common {
        n: r.random_range(3..=12),
        centre: Vec2::new(r.random_range(-100.0..100.0), r.random_range(-100.0..100.0)),
        heading: r.random_range(0.0..std::f64::consts::TAU),
        speed: r.random_range(0.5..5.5),
    }
}

fn num(x: f64) -> String {
    format!("{x:.4}")
}

/// Offsets of a random arrangement of `n` slots about its centre: ring,
/// line, V, grid or scattered points, at least 2 m apart.
fn arrangement(r: &mut ChaCha8Rng, n: usize) -> (String, Vec<Vec2>) {
    let spacing = r.random_range(2.5..5.0);
    let kind = r.random_range(0..5);
    let pts: Vec<Vec2> = match kind {
        0 => {
            let rad = spacing * n as f64 / std::f64::consts::TAU + 1.0;
            (0..n)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / n as f64;
                    Vec2::new(rad * a.cos(), rad * a.sin())
                })
                .collect()
        }
        1 => (0..n)
            .map(|i| Vec2::new(0.0, (i as f64 - (n as f64 - 1.0) / 2.0) * spacing))
            .collect(),
        2 => (0..n)
            .map(|i| {
                let k = (i as f64 + 1.0) / 2.0;
                let side = if i % 2 == 0 { 1.0 } else { -1.0 };
                let k = if i == 0 { 0.0 } else { k.floor().max(1.0) };
                Vec2::new(-k * spacing * 0.8, side * k * spacing * 0.6)
            })
            .collect(),
        3 => {
            let cols = (n as f64).sqrt().ceil() as usize;
            (0..n)
                .map(|i| Vec2::new((i / cols) as f64 * spacing, (i % cols) as f64 * spacing))
                .collect()
        }
        _ => {
            let half = spacing * (n as f64).sqrt();
            let mut v: Vec<Vec2> = Vec::new();
            let mut tries = 0;
            while v.len() < n {
                let p = Vec2::new(r.random_range(-half..half), r.random_range(-half..half));
                tries += 1;
                if tries > 10_000 || v.iter().all(|q| (q - p).norm() >= 2.0) {
                    v.push(p);
                }
            }
            v
        }
    };
    let c = pts.iter().fold(Vec2::zeros(), |a, p| a + p) / n as f64;
    let names = ["ring", "line", "V", "grid", "scatter"];
    (names[kind].to_string(), pts.iter().map(|p| p - c).collect())
}

/// `cx + cos(h)*X - sin(h)*Y` and the y counterpart, as expression text.
fn placed(x: &str, y: &str) -> (String, String) {
    (
        format!("cx + ch*({x}) - sh*({y})"),
        format!("cy + sh*({x}) + ch*({y})"),
    )
}

fn placement_constants(c: &Common) -> String {
    format!(
        "cx = {}\ncy = {}\nch = {}\nsh = {}\n",
        num(c.centre.x),
        num(c.centre.y),
        num(c.heading.cos()),
        num(c.heading.sin())
    )
}

fn fourier(r: &mut ChaCha8Rng) -> Body {
    let c = common(r);
    let radius = r.random_range(5.0..15.0);
    let harmonics = r.random_range(1..=4usize);
    let mut xs = "R*cos(th)".to_string();
    let mut ys = "R*sin(th)".to_string();
    let mut consts = String::new();
    for k in 2..=harmonics + 1 {
        let amp = radius * 0.35 / k as f64;
        for (axis, s) in [("x", &mut xs), ("y", &mut ys)] {
            let (a, b) = (r.random_range(-amp..amp), r.random_range(-amp..amp));
            consts += &format!("{axis}a{k} = {}\n{axis}b{k} = {}\n", num(a), num(b));
            s.push_str(&format!(
                " + {axis}a{k}*cos({k}*th) + {axis}b{k}*sin({k}*th)"
            ));
        }
    }
    let w = c.speed / radius * if r.random_bool(0.5) { 1.0 } else { -1.0 };
    let th = "(w*t + 2*pi*i/n)";
    let (x, y) = placed(&xs.replace("th", th), &ys.replace("th", th));
    body(
        format!(
            "{} vehicles phase-spaced on a closed Fourier curve ({} extra harmonics, radius {:.1} m) at about {:.1} m/s.",
            c.n, harmonics, radius, c.speed
        ),
        c.n,
        format!(
            "\n[constants]\nR = {}\nw = {}\n{consts}{}\n[parametric]\nx = \"{x}\"\ny = \"{y}\"\n",
            num(radius),
            num(w),
            placement_constants(&c)
        ),
    )
}

/// Positions along a closed polyline at arc length `s` (wrapping).
fn along(pts: &[Vec2], cum: &[f64], s: f64) -> Vec2 {
    let total = *cum.last().unwrap_or(&1.0);
    let s = s.rem_euclid(total);
    let j = cum.partition_point(|&c| c <= s).clamp(1, pts.len()) - 1;
    let a = pts[j];
    let b = pts[(j + 1) % pts.len()];
    let seg = cum[j + 1] - cum[j];
    a + (b - a) * ((s - cum[j]) / seg.max(1e-9))
}

fn polygon(r: &mut ChaCha8Rng) -> Body {
    let c = common(r);
    let corners = r.random_range(3..=8usize);
    let star = r.random_bool(0.4);
    let verts = if star { 2 * corners } else { corners };
    let (r_out, r_in) = (r.random_range(6.0..14.0), r.random_range(0.35..0.8));
    // Random angular positions: corner angles differ.
    let mut angles: Vec<f64> = (0..verts)
        .map(|k| (k as f64 + r.random_range(-0.3..0.3)) * std::f64::consts::TAU / verts as f64)
        .collect();
    angles.sort_by(f64::total_cmp);
    let rot = nalgebra::Rotation2::new(c.heading);
    let pts: Vec<Vec2> = angles
        .iter()
        .enumerate()
        .map(|(k, a)| {
            let rad = if star && k % 2 == 1 {
                r_out * r_in
            } else {
                r_out
            };
            c.centre + rot * Vec2::new(rad * a.cos(), rad * a.sin())
        })
        .collect();
    let mut cum = vec![0.0];
    for k in 0..verts {
        let d = (pts[(k + 1) % verts] - pts[k]).norm();
        cum.push(cum[k] + d);
    }
    let perimeter = cum[verts];
    let period = perimeter / c.speed;
    // Keyframes wherever any slot passes a corner: between them every slot
    // moves on one straight side, so linear interpolation is exact.
    let mut times = vec![0.0, period];
    for i in 0..c.n {
        let s0 = perimeter * i as f64 / c.n as f64;
        for v in &cum[..verts] {
            let t = ((v - s0).rem_euclid(perimeter)) / c.speed;
            times.push(t);
        }
    }
    times.sort_by(f64::total_cmp);
    times.dedup_by(|a, b| (*a - *b).abs() < 1e-3);
    let mut kf = String::new();
    for t in &times {
        let slots: Vec<String> = (0..c.n)
            .map(|i| {
                let p = along(&pts, &cum, perimeter * i as f64 / c.n as f64 + c.speed * t);
                format!("[{}, {}]", num(p.x), num(p.y))
            })
            .collect();
        kf += &format!(
            "\n[[keyframe]]\nt = {}\nslots = [{}]\n",
            num(*t),
            slots.join(", ")
        );
    }
    body(
        format!(
            "{} vehicles chasing round a {} with {} corners at random angles, {:.1} m/s.",
            c.n,
            if star { "star" } else { "polygon" },
            verts,
            c.speed
        ),
        c.n,
        format!("interpolation = \"linear\"\nrepeat = true\n{kf}"),
    )
}

/// Per-slot expression tables for offsets `o` about a moving centre.
fn slot_tables(
    o: &[Vec2],
    x_of: impl Fn(&str, &str) -> String,
    y_of: impl Fn(&str, &str) -> String,
) -> String {
    let mut s = String::new();
    for p in o {
        let (ox, oy) = (num(p.x), num(p.y));
        s += &format!(
            "\n[[slot]]\nx = \"{}\"\ny = \"{}\"\n",
            x_of(&ox, &oy),
            y_of(&ox, &oy)
        );
    }
    s
}

fn translate(r: &mut ChaCha8Rng) -> Body {
    let c = common(r);
    let (shape, o) = arrangement(r, c.n);
    // The centre: straight at the drawn speed, with a weave across the track
    // and a slow drift.
    let weave = r.random_range(0.0..6.0);
    let ww = r.random_range(0.1..0.6);
    let drift = r.random_range(-0.3..0.3);
    let consts = format!(
        "v = {}\nA = {}\nww = {}\ndr = {}\nph = {}\n{}",
        num(c.speed),
        num(weave),
        num(ww),
        num(drift),
        num(r.random_range(0.0..std::f64::consts::TAU)),
        placement_constants(&c)
    );
    let track_x = "v*t";
    let track_y = "A*sin(ww*t + ph) + dr*t";
    let tables = slot_tables(
        &o,
        |ox, oy| placed(&format!("{track_x} + {ox}"), &format!("{track_y} + {oy}")).0,
        |ox, oy| placed(&format!("{track_x} + {ox}"), &format!("{track_y} + {oy}")).1,
    );
    body(
        format!(
            "{} vehicles in a {shape} translating at {:.1} m/s with a {:.1} m weave and a drift.",
            c.n, c.speed, weave
        ),
        c.n,
        format!("\n[constants]\n{consts}{tables}"),
    )
}

fn rotate(r: &mut ChaCha8Rng) -> Body {
    let c = common(r);
    let (shape, o) = arrangement(r, c.n);
    let extent = o.iter().map(|p| p.norm()).fold(1.0, f64::max);
    // Rim speed about c.speed: the turn rate follows from the shape's size.
    let w = (c.speed / extent).min(1.5) * if r.random_bool(0.5) { 1.0 } else { -1.0 };
    let beta = r.random_range(0.0..0.5);
    let nu = r.random_range(0.05..0.8);
    let consts = format!(
        "w = {}\nb = {}\nnu = {}\n{}",
        num(w),
        num(beta),
        num(nu),
        placement_constants(&c)
    );
    let rot = |ox: &str, oy: &str| {
        (
            format!("(1 + b*sin(nu*t))*({ox}*cos(w*t) - {oy}*sin(w*t))"),
            format!("(1 + b*sin(nu*t))*({ox}*sin(w*t) + {oy}*cos(w*t))"),
        )
    };
    let tables = slot_tables(
        &o,
        |ox, oy| {
            let (x, y) = rot(ox, oy);
            placed(&x, &y).0
        },
        |ox, oy| {
            let (x, y) = rot(ox, oy);
            placed(&x, &y).1
        },
    );
    body(
        format!(
            "{} vehicles in a {shape} turning at {:.2} rad/s and breathing by {:.0}%.",
            c.n,
            w,
            beta * 100.0
        ),
        c.n,
        format!("\n[constants]\n{consts}{tables}"),
    )
}

fn reconfigure(r: &mut ChaCha8Rng) -> Body {
    let c = common(r);
    let shapes = r.random_range(2..=4usize);
    let rot = nalgebra::Rotation2::new(c.heading);
    let mut layouts: Vec<(String, Vec<Vec2>)> = (0..shapes).map(|_| arrangement(r, c.n)).collect();
    layouts.push(layouts[0].clone());
    let mut t = 0.0;
    let mut kf = String::new();
    let mut names = vec![];
    for (k, (name, o)) in layouts.iter().enumerate() {
        let hold = r.random_range(2.0..6.0);
        let slots = |o: &[Vec2]| {
            o.iter()
                .map(|p| {
                    let q = c.centre + rot * p;
                    format!("[{}, {}]", num(q.x), num(q.y))
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        kf += &format!("\n[[keyframe]]\nt = {}\nslots = [{}]\n", num(t), slots(o));
        if k + 1 < layouts.len() {
            kf += &format!(
                "\n[[keyframe]]\nt = {}\nslots = [{}]\n",
                num(t + hold),
                slots(o)
            );
            // Smooth moves start and stop at rest; the peak speed of the
            // smoothstep is 1.5 x the mean.
            let far = o
                .iter()
                .zip(&layouts[k + 1].1)
                .map(|(a, b)| (a - b).norm())
                .fold(0.5, f64::max);
            t += hold + far / c.speed;
            names.push(name.clone());
        }
    }
    body(
        format!(
            "{} vehicles reconfiguring {} -> back, at up to {:.1} m/s.",
            c.n,
            names.join(" -> "),
            c.speed
        ),
        c.n,
        format!("interpolation = \"smooth\"\nrepeat = true\n{kf}"),
    )
}

fn mixture(r: &mut ChaCha8Rng) -> Body {
    let c = common(r);
    let (shape, o) = arrangement(r, c.n);
    let radius = r.random_range(8.0..25.0);
    let w = c.speed / radius * if r.random_bool(0.5) { 1.0 } else { -1.0 };
    let (ex, ey) = (r.random_range(0.5..1.0), r.random_range(0.5..1.0));
    let spin = r.random_range(-0.3..0.3);
    let beta = r.random_range(0.0..0.4);
    let nu = r.random_range(0.05..0.5);
    let consts = format!(
        "R = {}\nw = {}\nex = {}\ney = {}\ns = {}\nb = {}\nnu = {}\n{}",
        num(radius),
        num(w),
        num(ex),
        num(ey),
        num(spin),
        num(beta),
        num(nu),
        placement_constants(&c)
    );
    let part = |ox: &str, oy: &str| {
        (
            format!("R*ex*cos(w*t) + (1 + b*sin(nu*t))*({ox}*cos(s*t) - {oy}*sin(s*t))"),
            format!("R*ey*sin(w*t) + (1 + b*sin(nu*t))*({ox}*sin(s*t) + {oy}*cos(s*t))"),
        )
    };
    let tables = slot_tables(
        &o,
        |ox, oy| {
            let (x, y) = part(ox, oy);
            placed(&x, &y).0
        },
        |ox, oy| {
            let (x, y) = part(ox, oy);
            placed(&x, &y).1
        },
    );
    body(
        format!(
            "{} vehicles in a turning, breathing {shape} whose centre flies an ellipse of {:.0} m at {:.1} m/s.",
            c.n, radius, c.speed
        ),
        c.n,
        format!("\n[constants]\n{consts}{tables}"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_family_loads_and_the_same_seed_gives_the_same_files() {
        let a = generate("all", 7, 24, 2.0).unwrap();
        let b = generate("all", 7, 24, 2.0).unwrap();
        assert_eq!(a, b);
        let c = generate("all", 8, 24, 2.0).unwrap();
        assert_ne!(a[0].text, c[0].text);
        for g in &a {
            let f = Formation::from_toml_str(&g.name, &g.name, &g.text).unwrap();
            assert!((3..=12).contains(&f.vehicles), "{}", g.name);
            assert_eq!(f.feasible, Some(g.feasible));
            let p = f.position(0, 0.0);
            assert!(p.x.abs() < 130.0 && p.y.abs() < 130.0, "{}: {p:?}", g.name);
        }
        for fam in FAMILIES {
            assert!(a.iter().any(|g| g.family == *fam));
        }
    }

    #[test]
    fn both_feasible_and_infeasible_formations_occur() {
        let g = generate("all", 1, 60, 2.0).unwrap();
        let feasible = g.iter().filter(|g| g.feasible).count();
        assert!((10..=50).contains(&feasible), "{feasible} of 60 feasible");
        // Corners are never feasible.
        assert!(generate("polygon", 3, 10, 2.0)
            .unwrap()
            .iter()
            .all(|g| !g.feasible));
    }

    #[test]
    fn required_accel_matches_closed_forms() {
        // A circle of radius 5 m at w = 0.4 rad/s: |a| = r w^2 = 0.8, and
        // |ax| + |ay| peaks at sqrt(2) |a| (at 45 degrees).
        let f = Formation::from_toml_str(
            "c.toml",
            "c",
            "vehicles = 1\n[parametric]\nx = \"5*cos(0.4*t)\"\ny = \"5*sin(0.4*t)\"\n",
        )
        .unwrap();
        let need = required_accel(&f, 20.0, 0.05);
        assert!((need - 0.8 * 2f64.sqrt()).abs() < 1e-3, "{need}");
        // A straight line at constant speed needs nothing.
        let f = Formation::from_toml_str(
            "l.toml",
            "l",
            "vehicles = 2\n[parametric]\nx = \"3*t + i\"\ny = \"-2*t\"\n",
        )
        .unwrap();
        assert!(required_accel(&f, 20.0, 0.05) < 1e-6);
    }

    #[test]
    fn bad_family_and_count_are_refused() {
        assert!(matches!(
            generate("blobs", 1, 3, 2.0),
            Err(GenerateError::Family(_))
        ));
        assert!(matches!(
            generate("all", 1, 0, 2.0),
            Err(GenerateError::Count(0))
        ));
        assert!(matches!(
            generate("all", 1, MAX_COUNT + 1, 2.0),
            Err(GenerateError::Count(_))
        ));
    }
}
