//! Property tests: user files never panic the loaders.

use proptest::prelude::*;
use swarmgate::config::Config;
use swarmgate::formation::Formation;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn formation_loader_never_panics_on_any_text(text in "\\PC{0,200}") {
        let _ = Formation::from_toml_str("p.toml", "p", &text);
    }

    #[test]
    fn formation_loader_never_panics_on_any_expression(x in "[-+*/^()tinpi0-9., a-z]{0,40}", n in -3i64..300) {
        let text = format!("vehicles = {n}\n[parametric]\nx = {x:?}\ny = \"t\"\n");
        if let Ok(f) = Formation::from_toml_str("p.toml", "p", &text) {
            // Whatever loaded is finite where it was checked.
            for i in 0..f.vehicles {
                let p = f.position(i, 1.0);
                prop_assert!(p.x.is_finite() && p.y.is_finite());
            }
        }
    }

    #[test]
    fn keyframe_loader_never_panics(ts in proptest::collection::vec(-5.0f64..50.0, 0..6), n in 0usize..4) {
        let mut text = String::from("vehicles = 2\n");
        for t in &ts {
            let slots: Vec<String> = (0..n).map(|i| format!("[{i}, 1]")).collect();
            text += &format!("[[keyframe]]\nt = {t}\nslots = [{}]\n", slots.join(", "));
        }
        let r = Formation::from_toml_str("k.toml", "k", &text);
        let sorted = ts.windows(2).all(|w| w[0] < w[1]);
        prop_assert_eq!(r.is_ok(), !ts.is_empty() && sorted && n == 2);
    }

    #[test]
    fn config_loader_never_panics(text in "\\PC{0,200}") {
        let _ = Config::from_toml_str("c.toml", &text);
    }
}
