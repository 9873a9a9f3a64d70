//! Model files: `.safetensors` with the network's tensors and metadata that
//! say what the network expects, readable by any
//! safetensors reader, PyTorch included.
//!
//! Tensors: `layers.{l}.weight` [out, in] and `layers.{l}.bias` [out], F32,
//! row-major (PyTorch's `nn.Linear` layout). An ensemble of K networks
//! keeps its first member there, so a reader of one network still reads a
//! whole trained network, and member k (1..K) as `members.{k}.layers.{l}.*`
//! with the same sizes. Metadata (all strings): `format`, `preset`,
//! `sensor`, `head`, `hidden`, `actions`, `obs_layout`, `obs_spec` (JSON),
//! `normalisation`, `dt`, `a_max`, `dqn_config` (JSON), `training_command`,
//! `seed`, `episodes`, `members` (K; absent means 1).

use std::collections::HashMap;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use super::dqn::{Head, QNet};
use super::nn::{Mlp, Shape};
use crate::core::sensors::ObsSpec;
use crate::core::sim::{Action, SimParams};

pub const FORMAT: &str = "swarmgate-dqn/1";

/// What a model file holds besides the weights.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    pub preset: String,
    pub obs: ObsSpec,
    pub head: Head,
    pub dt: f64,
    pub a_max: f64,
    pub dqn_config_json: String,
    pub training_command: String,
    pub seed: u64,
    pub episodes: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    pub info: ModelInfo,
    /// The first (or only) network.
    pub net: QNet,
    /// An ensemble's further members, in order: each reads the states `net`
    /// reads through the same layer sizes, and the agent decides by the
    /// greedy action of all members' summed Q values (empty: one network).
    pub others: Vec<QNet>,
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{path}: cannot read model: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a valid safetensors file (truncated or corrupt?): {detail}")]
    Format { path: String, detail: String },
    #[error("{path}: {detail}")]
    Content { path: String, detail: String },
    #[error("{path}: model is for {what} `{found}`, but `{wanted}` is in use")]
    Mismatch {
        path: String,
        what: &'static str,
        found: String,
        wanted: String,
    },
}

fn actions_text() -> String {
    Action::ALL
        .iter()
        .map(|a| a.symbol())
        .collect::<Vec<_>>()
        .join(",")
}

impl Model {
    /// Every member, the first one first, as the agents share them.
    pub fn nets(&self) -> Vec<std::sync::Arc<QNet>> {
        std::iter::once(&self.net)
            .chain(&self.others)
            .map(|n| std::sync::Arc::new(n.clone()))
            .collect()
    }

    pub fn to_bytes(&self) -> Result<Vec<u8>, safetensors::SafeTensorError> {
        let s = &self.net.mlp.shape;
        let mut bufs: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        for (k, net) in std::iter::once(&self.net).chain(&self.others).enumerate() {
            let prefix = member_prefix(k);
            for l in 0..s.layers() {
                let (w, b) = s.offsets(l);
                let out = s.sizes[l + 1];
                let bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
                let inp = s.sizes[l];
                // Stored [in x out]; files hold PyTorch's [out x in].
                let wt = &net.mlp.params[w..b];
                let torch: Vec<f32> = (0..out * inp)
                    .map(|q| wt[(q % inp) * out + q / inp])
                    .collect();
                bufs.push((
                    format!("{prefix}layers.{l}.weight"),
                    vec![out, inp],
                    bytes(&torch),
                ));
                bufs.push((
                    format!("{prefix}layers.{l}.bias"),
                    vec![out],
                    bytes(&net.mlp.params[b..b + out]),
                ));
            }
        }
        let views: Vec<(String, TensorView<'_>)> = bufs
            .iter()
            .map(|(n, shape, data)| {
                (
                    n.clone(),
                    TensorView::new(Dtype::F32, shape.clone(), data).expect("consistent shape"),
                )
            })
            .collect();
        let i = &self.info;
        let mut meta = HashMap::new();
        meta.insert("format".into(), FORMAT.into());
        meta.insert("preset".into(), i.preset.clone());
        meta.insert("sensor".into(), i.obs.sensor.to_string());
        meta.insert(
            "head".into(),
            serde_json::to_value(i.head)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default(),
        );
        meta.insert(
            "hidden".into(),
            s.sizes[1..s.sizes.len() - 1]
                .iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(","),
        );
        meta.insert("actions".into(), actions_text());
        meta.insert("obs_layout".into(), i.obs.layout().join(","));
        meta.insert(
            "obs_spec".into(),
            serde_json::to_string(&i.obs).unwrap_or_default(),
        );
        meta.insert("normalisation".into(), i.obs.normalisation());
        meta.insert("dt".into(), i.dt.to_string());
        meta.insert("a_max".into(), i.a_max.to_string());
        meta.insert("dqn_config".into(), i.dqn_config_json.clone());
        meta.insert("training_command".into(), i.training_command.clone());
        meta.insert("seed".into(), i.seed.to_string());
        meta.insert("episodes".into(), i.episodes.to_string());
        meta.insert("members".into(), (1 + self.others.len()).to_string());
        safetensors::serialize(views, Some(meta))
    }

    pub fn from_bytes(p: &str, bytes: &[u8]) -> Result<Model, ModelError> {
        let content = |detail: String| ModelError::Content {
            path: p.to_string(),
            detail,
        };
        let st = SafeTensors::deserialize(bytes).map_err(|e| ModelError::Format {
            path: p.to_string(),
            detail: e.to_string(),
        })?;
        let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| ModelError::Format {
            path: p.to_string(),
            detail: e.to_string(),
        })?;
        let meta = header.metadata().clone().unwrap_or_default();
        let get = |k: &str| {
            meta.get(k)
                .cloned()
                .ok_or_else(|| content(format!("metadata lacks `{k}`")))
        };
        let format = get("format")?;
        if format != FORMAT {
            return Err(content(format!("format `{format}`, expected `{FORMAT}`")));
        }
        let obs: ObsSpec = serde_json::from_str(&get("obs_spec")?)
            .map_err(|e| content(format!("bad obs_spec: {e}")))?;
        if get("obs_layout")? != obs.layout().join(",") {
            return Err(content("obs_layout does not match obs_spec".into()));
        }
        if let Some(why) = obs.symmetry_problem() {
            return Err(content(format!("obs_spec is symmetric but {why}")));
        }
        if get("sensor")? != obs.sensor.to_string() {
            return Err(content("sensor does not match obs_spec".into()));
        }
        if get("actions")? != actions_text() {
            return Err(content(format!(
                "actions `{}`, expected `{}`",
                get("actions")?,
                actions_text()
            )));
        }
        let head: Head = serde_json::from_value(serde_json::Value::String(get("head")?))
            .map_err(|e| content(format!("bad head: {e}")))?;
        let num = |k: &str| -> Result<f64, ModelError> {
            get(k)?
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or_else(|| content(format!("`{k}` is not a positive number")))
        };
        let (dt, a_max) = (num("dt")?, num("a_max")?);
        let hidden: Vec<usize> = get("hidden")?
            .split(',')
            .filter(|x| !x.is_empty())
            .map(|x| {
                x.parse::<usize>()
                    .map_err(|_| content(format!("bad hidden sizes `{x}`")))
            })
            .collect::<Result<_, _>>()?;
        let state_dim = obs.dim();
        let mut sizes = vec![match head {
            Head::Single => state_dim + Action::COUNT,
            Head::Multi => state_dim,
        }];
        sizes.extend(&hidden);
        sizes.push(match head {
            Head::Single => 1,
            Head::Multi => Action::COUNT,
        });
        let shape = Shape { sizes };
        let mut nets = read_members(&st, &meta, &shape, head, state_dim, &content)?;
        let info = ModelInfo {
            preset: get("preset")?,
            obs,
            head,
            dt,
            a_max,
            dqn_config_json: meta.get("dqn_config").cloned().unwrap_or_default(),
            training_command: meta.get("training_command").cloned().unwrap_or_default(),
            seed: meta.get("seed").and_then(|s| s.parse().ok()).unwrap_or(0),
            episodes: meta
                .get("episodes")
                .and_then(|s| s.parse().ok())
                .unwrap_or(0),
        };
        let net = nets.remove(0);
        Ok(Model {
            info,
            net,
            others: nets,
        })
    }

    /// Refuses a model that does not fit the run: other sensor, other
    /// control period or acceleration bound.
    pub fn check_compatible(
        &self,
        path: &str,
        sensor: crate::core::sensors::SensorKind,
        sim: &SimParams,
    ) -> Result<(), ModelError> {
        if self.info.obs.sensor != sensor {
            return Err(ModelError::Mismatch {
                path: path.into(),
                what: "sensor",
                found: self.info.obs.sensor.to_string(),
                wanted: sensor.to_string(),
            });
        }
        for (what, found, wanted) in [
            ("dt", self.info.dt, sim.dt),
            ("a_max", self.info.a_max, sim.a_max),
        ] {
            if (found - wanted).abs() > 1e-9 {
                return Err(ModelError::Mismatch {
                    path: path.into(),
                    what,
                    found: found.to_string(),
                    wanted: wanted.to_string(),
                });
            }
        }
        Ok(())
    }
}

/// The most members a model file may hold: each costs a forward pass per
/// decision.
pub const MAX_MEMBERS: usize = 16;

/// Where member `k`'s tensors are named: the first member where a reader of
/// one network looks.
fn member_prefix(k: usize) -> String {
    if k == 0 {
        String::new()
    } else {
        format!("members.{k}.")
    }
}

/// Every member's network (one when the metadata names no `members`),
/// the tensor count checked against the count first.
fn read_members(
    st: &SafeTensors<'_>,
    meta: &HashMap<String, String>,
    shape: &Shape,
    head: Head,
    state_dim: usize,
    content: &dyn Fn(String) -> ModelError,
) -> Result<Vec<QNet>, ModelError> {
    let members = match meta.get("members") {
        None => 1,
        Some(m) => m
            .parse::<usize>()
            .ok()
            .filter(|k| (1..=MAX_MEMBERS).contains(k))
            .ok_or_else(|| content(format!("`members` {m}: give 1 to {MAX_MEMBERS}")))?,
    };
    if st.len() != 2 * shape.layers() * members {
        return Err(content(format!(
            "{} tensors, expected {} ({members} member(s) of {} layers)",
            st.len(),
            2 * shape.layers() * members,
            shape.layers()
        )));
    }
    let mut nets = Vec::with_capacity(members);
    for k in 0..members {
        let params = read_params(st, shape, &member_prefix(k), content)?;
        if params.iter().any(|v| !v.is_finite()) {
            return Err(content("weights contain NaN or infinity".into()));
        }
        nets.push(QNet {
            mlp: Mlp {
                shape: shape.clone(),
                params,
            },
            head,
            state_dim,
        });
    }
    Ok(nets)
}

/// The weights of every layer, checked against the layout `shape` expects
/// and turned from PyTorch's [out x in] into the in-memory [in x out].
fn read_params(
    st: &SafeTensors<'_>,
    shape: &Shape,
    prefix: &str,
    content: &dyn Fn(String) -> ModelError,
) -> Result<Vec<f32>, ModelError> {
    let mut params = vec![0.0f32; shape.param_count()];
    for l in 0..shape.layers() {
        let (w, b) = shape.offsets(l);
        let out = shape.sizes[l + 1];
        for (name, want, range) in [
            (
                format!("{prefix}layers.{l}.weight"),
                vec![out, shape.sizes[l]],
                w..b,
            ),
            (format!("{prefix}layers.{l}.bias"), vec![out], b..b + out),
        ] {
            let t = st
                .tensor(&name)
                .map_err(|_| content(format!("tensor `{name}` missing")))?;
            if t.dtype() != Dtype::F32 || t.shape() != want.as_slice() {
                return Err(content(format!(
                    "tensor `{name}` is {:?} {:?}, expected F32 {:?} (a different layout?)",
                    t.dtype(),
                    t.shape(),
                    want
                )));
            }
            let vals: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            let dst = &mut params[range];
            if want.len() == 2 {
                // [out x in] in the file -> [in x out] in memory.
                let (o_n, i_n) = (want[0], want[1]);
                for (q, v) in vals.iter().enumerate() {
                    dst[(q % i_n) * o_n + q / i_n] = *v;
                }
            } else {
                dst.copy_from_slice(&vals);
            }
        }
    }
    Ok(params)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::sensors::SensorKind;
    use crate::learn::dqn::{DqnConfig, QScratch};

    fn model(head: Head) -> Model {
        let mut cfg = DqnConfig::paper();
        cfg.head = head;
        let obs = ObsSpec::paper(SensorKind::Landmarks);
        let mut r = crate::core::rng::stream(9, "model-test", 0);
        let net = QNet::new(&cfg, obs.dim(), &mut r);
        Model {
            info: ModelInfo {
                preset: "paper".into(),
                obs,
                head,
                dt: 0.1,
                a_max: 2.0,
                dqn_config_json: "{}".into(),
                training_command: "swarmgate train".into(),
                seed: 9,
                episodes: 3,
            },
            net,
            others: Vec::new(),
        }
    }

    #[test]
    fn bytes_round_trip_gives_identical_outputs() {
        for head in [Head::Single, Head::Multi] {
            let m = model(head);
            let back = Model::from_bytes("m.safetensors", &m.to_bytes().unwrap()).unwrap();
            assert_eq!(back, m);
            let s: Vec<f32> = (0..m.info.obs.dim())
                .map(|i| i as f32 * 0.1 - 0.4)
                .collect();
            let (mut a, mut b) = (QScratch::default(), QScratch::default());
            m.net.q_all(&s, 1, &mut a);
            back.net.q_all(&s, 1, &mut b);
            assert_eq!(
                a.q.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                b.q.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            );
        }
    }

    #[test]
    fn an_ensemble_round_trips_with_its_first_member_where_one_network_is() {
        let mut m = model(Head::Multi);
        let mut r = crate::core::rng::stream(10, "model-test", 0);
        let mut cfg = DqnConfig::paper();
        cfg.head = Head::Multi;
        m.others = (0..2)
            .map(|_| QNet::new(&cfg, m.info.obs.dim(), &mut r))
            .collect();
        let bytes = m.to_bytes().unwrap();
        let back = Model::from_bytes("e.safetensors", &bytes).unwrap();
        assert_eq!(back, m);
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let mut names = st.names();
        names.sort();
        assert!(names.contains(&"layers.0.weight"), "{names:?}");
        assert!(names.contains(&"members.2.layers.0.weight"));
        assert_eq!(st.len(), 3 * 2 * m.net.mlp.shape.layers());
        // A member count that disagrees with the tensors is refused.
        let lone = Model {
            others: Vec::new(),
            ..m.clone()
        };
        let (_, header) = SafeTensors::read_metadata(&lone.to_bytes().unwrap()).unwrap();
        assert_eq!(header.metadata().as_ref().unwrap()["members"], "1");
        let mut meta = header.metadata().clone().unwrap();
        meta.insert("members".into(), "2".into());
        let views: Vec<(String, TensorView<'_>)> = st
            .tensors()
            .into_iter()
            .filter(|(n, _)| n.starts_with("layers."))
            .collect();
        let forged = safetensors::serialize(views, Some(meta)).unwrap();
        let err = Model::from_bytes("f.safetensors", &forged).unwrap_err();
        assert!(err.to_string().contains("2 member(s)"), "{err}");
    }

    #[test]
    fn bad_files_are_refused_with_a_reason() {
        let m = model(Head::Single);
        let bytes = m.to_bytes().unwrap();
        let err = Model::from_bytes("t.safetensors", &bytes[..bytes.len() - 10]).unwrap_err();
        assert!(matches!(err, ModelError::Format { .. }), "{err}");
        assert!(Model::from_bytes("t.safetensors", b"hello").is_err());
        let err = m
            .check_compatible(
                "t.safetensors",
                SensorKind::Localization,
                &SimParams::default(),
            )
            .unwrap_err();
        assert!(err.to_string().contains("sensor `landmarks`"), "{err}");
        let p = SimParams {
            dt: 0.05,
            ..SimParams::default()
        };
        assert!(m
            .check_compatible("t", SensorKind::Landmarks, &p)
            .unwrap_err()
            .to_string()
            .contains("dt"));
        // A model whose tensors do not fit its declared layout.
        let mut other = model(Head::Single);
        other.info.obs = ObsSpec::paper(SensorKind::Localization);
        let err = Model::from_bytes("t.safetensors", &other.to_bytes().unwrap()).unwrap_err();
        assert!(err.to_string().contains("different layout"), "{err}");
    }
}
