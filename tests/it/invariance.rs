//! Tracking may not depend on where a formation is or which way it points.
//! The shipped agents fly one formation at home, moved 80 m away, and moved
//! and turned (by quarter turns, which map the five actions onto
//! themselves, and by angles that do not); their mean tracking error is
//! compared with the home one, and the classical controller's gives the
//! scale of what a turn changes by itself.

use std::sync::Arc;

use swarmgate::app::eval::{run_episode, ClassicalFactory, PolicyFactory};
use swarmgate::app::train::AgentFactory;
use swarmgate::config::eval::Config;
use swarmgate::core::env::{prepare, TRACK_MARGIN_STEPS};
use swarmgate::core::formation::Formation;
use swarmgate::core::rng;
use swarmgate::core::sensors::SensorKind;

/// A line abreast of five advancing at 1.5 m/s while weaving, placed at
/// (dx, dy) and turned by `deg`. It needs at most 0.3 m/s^2 however it is
/// turned, well inside what the actions give in any direction.
fn line_abreast(dx: f64, dy: f64, deg: f64) -> Arc<Formation> {
    let (s, c) = deg.to_radians().sin_cos();
    let text = format!(
        "vehicles = 5\n\
         [constants]\nc = {c:?}\ns = {s:?}\ndx = {dx:?}\ndy = {dy:?}\n\
         [parametric]\n\
         x = \"dx + c*(1.5*t + 1.2*sin(0.35*t)) - s*(4*(i - 2) + 2*sin(0.3*t))\"\n\
         y = \"dy + s*(1.5*t + 1.2*sin(0.35*t)) + c*(4*(i - 2) + 2*sin(0.3*t))\"\n"
    );
    Arc::new(Formation::from_toml_str("line.toml", "line", &text).expect("formation loads"))
}

/// Mean tracking error (after the settle time) over `seeds` episodes.
fn tracking_error(f: &Arc<Formation>, factory: &dyn PolicyFactory, seeds: u64) -> f64 {
    let cfg = Config::default();
    let spec = factory
        .obs_spec()
        .unwrap_or_else(|| cfg.sensors.paper_spec(SensorKind::Localization));
    let extra = TRACK_MARGIN_STEPS.max(spec.preview.iter().copied().max().unwrap_or(0) + 1);
    let pf = prepare(f, &cfg.sim, extra);
    let total: f64 = (0..seeds)
        .map(|s| {
            let seed = rng::derive(7, "invariance", s);
            run_episode(&pf, &cfg.sim, &spec, seed, factory, &cfg.eval, false).tracking_error
        })
        .sum();
    total / seeds as f64
}

fn errors(factory: &dyn PolicyFactory) -> Vec<(String, f64)> {
    [
        ("home", 0.0, 0.0, 0.0),
        ("moved 80 m", 80.0, -60.0, 0.0),
        ("moved, quarter turn", -70.0, 40.0, 90.0),
        ("moved, half turn", 30.0, 75.0, 180.0),
        ("moved, turned 35 deg", 56.0, 56.0, 35.0),
        ("moved, turned 200 deg", -80.0, -20.0, 200.0),
    ]
    .into_iter()
    .map(|(name, dx, dy, deg)| {
        (
            name.to_string(),
            tracking_error(&line_abreast(dx, dy, deg), factory, 3),
        )
    })
    .collect()
}

#[test]
fn the_shipped_agents_track_a_formation_moved_80_m_and_turned_as_well_as_at_home() {
    let classical = errors(&ClassicalFactory(Config::default().classical));
    for sensor in [SensorKind::Localization, SensorKind::Landmarks] {
        let model = swarmgate::learn::shipped_model(sensor).expect("shipped model loads");
        let agent = AgentFactory::from_model(sensor.to_string(), &model);
        let errs = errors(&agent);
        eprintln!("{sensor}: {errs:.3?}\nclassical: {classical:.3?}");
        let home = errs[0].1;
        assert!(home < 0.3, "{sensor}: home tracking error {home:.3} m");
        for ((name, e), (_, c)) in errs.iter().zip(&classical).skip(1) {
            // Moving is exact for a state that never sees the position; a
            // turn changes the episode (spawns are not turned), so allow
            // what it changes for classical plus a few centimetres.
            let allowed = 0.05 + (c - classical[0].1).abs() + 0.25 * home;
            assert!(
                (e - home).abs() <= allowed,
                "{sensor}, {name}: tracking error {e:.3} m against {home:.3} m at home (allowed {allowed:.3}); all: {errs:?}"
            );
        }
    }
}
