//! Property tests: user files never panic the loaders.

use proptest::prelude::*;
use swarmgate::config::eval::Config;
use swarmgate::core::formation::Formation;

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

/// Message ids a GCS sends to vehicles: the handlers' inputs.
const GCS_IDS: &[u32] = &[
    0, 11, 20, 21, 23, 37, 38, 39, 40, 41, 43, 44, 45, 47, 51, 73, 75, 76, 84, 110, 111, 2, 4,
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Arbitrary bytes, and well-formed frames with arbitrary payloads for
    /// the messages vehicles handle, never panic the swarm; the parameter
    /// count never changes and a stored mission is only ever replaced by a
    /// complete, valid one.
    #[test]
    fn network_input_never_panics_the_swarm(
        junk in proptest::collection::vec(any::<u8>(), 0..600),
        msgs in proptest::collection::vec((0usize..23, 1u8..4, proptest::collection::vec(any::<u8>(), 0..60)), 0..120),
        steps in 0usize..30,
    ) {
        use mavlink::dialects::common::MavMessage;
        use mavlink::{MavHeader, Message};
        use swarmgate::mav::codec::{self, parse_datagram, ParseStats};
        let mut g = crate::swarm::Gcs::new(3, "ardupilot");
        let nparams = g.swarm.vehicles[0].params.len();
        g.send_raw(&junk);
        for (k, (idx, target, bytes)) in msgs.iter().enumerate() {
            let id = GCS_IDS[*idx];
            let Some(m) = MavMessage::default_message_from_id(id) else { continue };
            // The default payload with random bytes written over it, target set.
            let mut p = vec![0u8; 255];
            let n = m.ser(mavlink::MavlinkVersion::V2, &mut p);
            let len = n.max(bytes.len()).min(255);
            for (i, b) in bytes.iter().enumerate() {
                p[i] = *b;
            }
            let mut f = codec::encode_raw(MavHeader { system_id: 255, component_id: 190, sequence: k as u8 }, id, &p[..len]).unwrap();
            if let Ok(mut dm) = {
                let mut st = ParseStats::default();
                parse_datagram(&f, &mut st).first().map(|r| r.decode()).unwrap_or(Err(mavlink::error::ParserError::UnknownMessage { id }))
            } {
                if let Some(t) = dm.target_system_id_mut() {
                    *t = *target;
                    f = codec::encode(MavHeader { system_id: 255, component_id: 190, sequence: k as u8 }, &dm);
                }
            }
            let before: Vec<usize> = g.swarm.vehicles.iter().map(|v| v.missions.items.len()).collect();
            g.send_raw(&f);
            for (v, b) in g.swarm.vehicles.iter().zip(&before) {
                // Either unchanged, cleared, or a complete stored plan.
                let now = v.missions.items.len();
                prop_assert!(now == *b || now == 0 || v.missions.items.iter().all(|it| swarmgate::mav::mission::validate(it).is_ok()));
            }
            if k % 10 == 0 {
                g.wait(200_000);
            }
        }
        g.fly(steps);
        for v in &g.swarm.vehicles {
            prop_assert_eq!(v.params.len(), nparams);
            prop_assert!(v.state.pos.x.is_finite() && v.state.pos.y.is_finite() && v.alt.is_finite());
        }
    }
}

/// One thing a ground station does.
#[derive(Debug, Clone)]
enum Op {
    /// Upload `n` waypoints; item `bad` (if any) invalid; the GCS stops
    /// answering after `abandon` items (if any); every `drop`-th frame lost.
    Upload {
        n: usize,
        bad: Option<usize>,
        abandon: Option<usize>,
        drop: usize,
    },
    SetParam {
        name: usize,
        value: f32,
    },
    Clear,
    Download,
    Wait(u64),
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        (
            1usize..6,
            proptest::option::of(0usize..6),
            proptest::option::of(0usize..6),
            prop_oneof![Just(0usize), Just(3), Just(4), Just(7)]
        )
            .prop_map(|(n, bad, abandon, drop)| Op::Upload {
                n,
                bad,
                abandon,
                drop
            }),
        (
            0usize..PARAM_NAMES.len(),
            prop_oneof![
                any::<f32>(),
                -10.0f32..10.0,
                Just(f32::NAN),
                Just(f32::INFINITY)
            ]
        )
            .prop_map(|(name, value)| Op::SetParam { name, value }),
        Just(Op::Clear),
        Just(Op::Download),
        (0u64..3_000_000).prop_map(Op::Wait),
    ]
}

/// Every parameter a vehicle has, then names it must refuse (unknown, a
/// near miss, empty).
static PARAM_NAMES: std::sync::LazyLock<Vec<&'static str>> = std::sync::LazyLock::new(|| {
    let mut v: Vec<&'static str> =
        swarmgate::mav::params::defaults(1, &Default::default(), 10.0, 5.0)
            .iter()
            .map(|p| p.name)
            .collect();
    v.extend(["NO_SUCH_PARAM", "FORM_IDX", ""]);
    v
});

/// A GCS upload with the GCS side of the retries (count again when no
/// request comes, the last item again when no ack comes), giving up after
/// 20 s of link time: whether it ends is the vehicle's side of the
/// invariant, checked by the caller.
fn try_upload(
    g: &mut crate::swarm::Gcs,
    items: &[mavlink::dialects::common::MISSION_ITEM_INT_DATA],
) {
    use mavlink::dialects::common::*;
    let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    g.take();
    g.send(count.clone());
    let mut last: Option<MavMessage> = None;
    let mut quiet = 0;
    for _ in 0..200 {
        let mut heard = false;
        for (_, m) in g.take() {
            match m {
                MavMessage::MISSION_REQUEST_INT(r) if (r.seq as usize) < items.len() => {
                    let mut it = items[r.seq as usize].clone();
                    it.target_system = 1;
                    let m = MavMessage::MISSION_ITEM_INT(it);
                    g.send(m.clone());
                    last = Some(m);
                    heard = true;
                }
                MavMessage::MISSION_ACK(_) => return,
                _ => {}
            }
        }
        quiet = if heard { 0 } else { quiet + 1 };
        if quiet >= 15 {
            quiet = 0;
            g.send(last.clone().unwrap_or_else(|| count.clone()));
        }
        g.wait(100_000);
    }
}

/// Bound on any mission transfer after the GCS falls silent: the item
/// timeout times the retries, plus one timeout.
const TRANSFER_BOUND_US: u64 =
    (swarmgate::mav::mission::MAX_RETRIES as u64 + 1) * swarmgate::mav::mission::ITEM_TIMEOUT_US;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Random GCS operation sequences (uploads good, bad, abandoned and
    /// lossy; parameter sets with any value; clears; downloads; waits):
    /// every transfer ends within the bound, the stored mission is always
    /// the old one or the complete new one, and the parameter table keeps
    /// its size with every value in range.
    #[test]
    fn gcs_operation_sequences_keep_the_protocol_invariants(ops in proptest::collection::vec(op(), 1..12)) {
        use mavlink::dialects::common::*;
        let mut g = crate::swarm::Gcs::new(1, "ardupilot");
        let nparams = g.swarm.vehicles[0].params.len();
        let mut stored: Vec<(i32, i32)> = vec![];
        let key = |v: &swarmgate::mav::vehicle::Vehicle| v.missions.items.iter().map(|i| (i.x, i.y)).collect::<Vec<_>>();
        for (k, o) in ops.iter().enumerate() {
            match o {
                Op::Upload { n, bad, abandon, drop } => {
                    let mut items: Vec<_> = (0..*n).map(|i| crate::swarm::wp(i as u16, 10.0 * i as f64 + k as f64, 1.0)).collect();
                    if let Some(b) = bad.filter(|b| b < n) {
                        items[b].command = MavCmd::MAV_CMD_DO_SET_SERVO;
                    }
                    let new: Vec<(i32, i32)> = items.iter().map(|i| (i.x, i.y)).collect();
                    g.drop_every = *drop;
                    match abandon.filter(|a| a < n) {
                        None => { try_upload(&mut g, &items); }
                        Some(a) => {
                            // Answer the first `a` requests, then fall silent.
                            g.take();
                            g.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA { count: *n as u16, target_system: 1, target_component: 1, ..Default::default() }));
                            for it in items.iter().take(a) {
                                let mut it = it.clone();
                                it.target_system = 1;
                                g.send(MavMessage::MISSION_ITEM_INT(it));
                            }
                        }
                    }
                    g.drop_every = 0;
                    // Whatever happened, the transfer is over within the bound.
                    g.wait(TRANSFER_BOUND_US + 100_000);
                    let v = &g.swarm.vehicles[0];
                    prop_assert!(!v.missions.uploading(), "transfer still open after {} us", TRANSFER_BOUND_US);
                    let now = key(v);
                    prop_assert!(now == stored || now == new, "stored {:?}, was {:?}, offered {:?}", now, stored, new);
                    if bad.is_some_and(|b| b < *n) || abandon.is_some_and(|a| a < *n) {
                        prop_assert_eq!(&now, &stored, "a bad or abandoned upload replaced the mission");
                    }
                    stored = now;
                }
                Op::SetParam { name, value } => {
                    g.set_param(1, PARAM_NAMES[*name], *value);
                }
                Op::Clear => {
                    g.send(MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA { target_system: 1, target_component: 1, ..Default::default() }));
                    stored.clear();
                }
                Op::Download => {
                    g.take();
                    g.send(MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA { target_system: 1, target_component: 1, ..Default::default() }));
                    let count = g.take().into_iter().find_map(|(_, m)| match m { MavMessage::MISSION_COUNT(c) => Some(c.count), _ => None });
                    prop_assert_eq!(count, Some(stored.len() as u16));
                }
                Op::Wait(us) => g.wait(*us),
            }
            let v = &g.swarm.vehicles[0];
            prop_assert_eq!(v.params.len(), nparams);
            for i in 0..v.params.len() {
                let p = v.params.get(i).unwrap();
                prop_assert!(p.value.is_finite() && p.value >= p.min && p.value <= p.max, "{} = {}", p.name, p.value);
            }
            prop_assert_eq!(key(v), stored.clone());
        }
    }
}

/// An expression tree, its text with only the brackets precedence needs,
/// and its value computed here in plain f64: what the text says.
#[derive(Debug, Clone)]
enum E {
    Num(f64),
    T,
    I,
    N,
    Pi,
    Fun(&'static str, Box<E>),
    Neg(Box<E>),
    Pow(Box<E>, Box<E>),
    Bin(char, Box<E>, Box<E>),
    MaxMin(&'static str, Box<E>, Box<E>),
}

fn expr_tree() -> impl Strategy<Value = E> {
    // Literals often: a parser that folds numbers early misreads some of
    // their neighbours.
    let leaf = prop_oneof![
        4 => (0u32..40, 0u32..4).prop_map(|(a, b)| E::Num(a as f64 + b as f64 * 0.25)),
        2 => Just(E::T),
        1 => Just(E::I),
        1 => Just(E::N),
        1 => Just(E::Pi),
    ];
    leaf.prop_recursive(4, 24, 2, |inner| {
        prop_oneof![
            (
                prop::sample::select(vec!["sin", "cos", "floor", "abs"]),
                inner.clone()
            )
                .prop_map(|(f, e)| E::Fun(f, Box::new(e))),
            inner.clone().prop_map(|e| E::Neg(Box::new(e))),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| E::Pow(Box::new(a), Box::new(b))),
            (
                prop::sample::select(vec!['+', '-', '*', '/']),
                inner.clone(),
                inner.clone()
            )
                .prop_map(|(o, a, b)| E::Bin(o, Box::new(a), Box::new(b))),
            (
                prop::sample::select(vec!["max", "min"]),
                inner.clone(),
                inner
            )
                .prop_map(|(o, a, b)| E::MaxMin(o, Box::new(a), Box::new(b))),
        ]
    })
}

fn prec(e: &E) -> u8 {
    match e {
        E::Bin('+' | '-', ..) => 1,
        E::Bin(..) => 2,
        E::Neg(_) => 3,
        E::Pow(..) => 4,
        _ => 5,
    }
}

/// `e`'s text, in brackets where it binds looser than `p`.
fn at_least(e: &E, p: u8) -> String {
    if prec(e) < p {
        format!("({})", text(e))
    } else {
        text(e)
    }
}

fn text(e: &E) -> String {
    match e {
        E::Num(v) => format!("{v}"),
        E::T => "t".into(),
        E::I => "i".into(),
        E::N => "n".into(),
        E::Pi => "pi".into(),
        E::Fun(f, a) => format!("{f}({})", text(a)),
        // Infix max and min bind loosest of all; a sign binds tighter.
        E::MaxMin(o, a, b) => format!("({} {o} {})", text(a), text(b)),
        // `-a^b` is -(a^b), as in Python.
        E::Neg(a) => format!("-{}", at_least(a, 4)),
        E::Pow(a, b) => format!("{}^{}", at_least(a, 5), at_least(b, 5)),
        E::Bin(o, a, b) => {
            let p = prec(e);
            // `-` binds before `+` and `/` before `*`: a sum left of a `-`
            // (a product left of a `/`) keeps its brackets, so that the
            // text is read in the tree's order, to the bit.
            let l = match (o, &**a) {
                ('-', E::Bin('+', ..)) | ('/', E::Bin('*', ..)) => format!("({})", text(a)),
                _ => at_least(a, p),
            };
            // Left to right: a right operand of the same precedence keeps
            // its brackets.
            let r = at_least(b, p + 1);
            format!("{l} {o} {r}")
        }
    }
}

fn value(e: &E, t: f64, i: f64, n: f64) -> f64 {
    match e {
        E::Num(v) => *v,
        E::T => t,
        E::I => i,
        E::N => n,
        E::Pi => std::f64::consts::PI,
        E::Neg(a) => -value(a, t, i, n),
        E::Pow(a, b) => value(a, t, i, n).powf(value(b, t, i, n)),
        E::Fun(f, a) => {
            let x = value(a, t, i, n);
            match *f {
                "sin" => x.sin(),
                "cos" => x.cos(),
                "floor" => x.floor(),
                _ => x.abs(),
            }
        }
        E::MaxMin(o, a, b) => {
            let (x, y) = (value(a, t, i, n), value(b, t, i, n));
            if *o == "max" {
                x.max(y)
            } else {
                x.min(y)
            }
        }
        E::Bin(o, a, b) => {
            let (x, y) = (value(a, t, i, n), value(b, t, i, n));
            match o {
                '+' => x + y,
                '-' => x - y,
                '*' => x * y,
                _ => x / y,
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn a_formation_expression_gives_what_its_text_says(e in expr_tree()) {
        let x = text(&e);
        let doc = format!("vehicles = 3\n[parametric]\nx = {x:?}\ny = \"t\"\n");
        if let Ok(f) = Formation::from_toml_str("p.toml", "p", &doc) {
            for (i, t) in [(0, 0.0), (1, 0.7), (2, 13.1), (1, 61.3)] {
                let got = f.position(i, t).x;
                let want = value(&e, t, i as f64, 3.0);
                prop_assert!(
                    got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                    "`{}` at i = {}, t = {}: {} where the text says {}", x, i, t, got, want
                );
            }
        }
    }
}
