//! `swarmgate._core`: the Rust environment behind the Python package. Thin
//! on purpose: formations are loaded, episodes drawn and stepped by the same
//! code the Rust trainer and evaluator run (`core::env::SwarmEnv`,
//! `core::solo::SoloBatch`); this file only turns arrays and errors into
//! Python's. Every error is a Python exception, never a panic: input from
//! Python is checked before it reaches the core.

use std::path::Path;

use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyFileNotFoundError, PyKeyError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use swarmgate::core::env::{Randomise, SwarmEnv};
use swarmgate::core::formation::FormationSet;
use swarmgate::core::rng;
use swarmgate::core::sensors::{ObsSpec, SensorKind};
use swarmgate::core::sim::{Action, SimParams};
use swarmgate::core::solo::{self, Actions, SoloBatch};
use swarmgate::learn::dqn::{Head, QNet};
use swarmgate::learn::model::{Model, ModelError, ModelInfo};
use swarmgate::learn::nn::{Mlp, Shape};
use swarmgate::learn::{AgentPolicy, Preset};
use swarmgate::service::files::{self, LoadError};

/// A formation set from what a user writes: `train`, `test`, `all`-style
/// set names, `gen:FAMILY:SEED:COUNT`, a folder or file of formation files,
/// or the name of one library formation.
fn load_set(spec: &str) -> PyResult<FormationSet> {
    match files::formation_set(None, spec) {
        Ok(set) => return Ok(set),
        Err(LoadError::Usage(_)) => {}
        Err(e) => return Err(PyValueError::new_err(e.to_string())),
    }
    let library = files::sitl_library(None).map_err(|e| PyValueError::new_err(e.to_string()))?;
    if let Ok(one) = library.select(spec) {
        return Ok(one);
    }
    if spec.contains('/') || spec.ends_with(".toml") || Path::new(spec).extension().is_some() {
        return Err(PyFileNotFoundError::new_err(format!(
            "formation `{spec}`: no such file or directory"
        )));
    }
    Err(PyKeyError::new_err(format!(
        "no formation or set named `{spec}`: use train, test, swarm, gen:FAMILY:SEED:COUNT, a folder, a file, or one of {}",
        library.names().join(", ")
    )))
}

/// The set with every formation flown by `vehicles` when given.
fn with_vehicles(set: FormationSet, vehicles: Option<usize>) -> PyResult<FormationSet> {
    let Some(n) = vehicles else {
        return Ok(set);
    };
    let all = (0..set.len())
        .map(|i| set.instance(i, n))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| PyValueError::new_err(format!("vehicles={n}: {e}")))?;
    Ok(FormationSet::new(all))
}

fn sensor(name: &str) -> PyResult<SensorKind> {
    match name {
        "localization" => Ok(SensorKind::Localization),
        "landmarks" => Ok(SensorKind::Landmarks),
        _ => Err(PyValueError::new_err(format!(
            "sensor `{name}`: use localization or landmarks"
        ))),
    }
}

fn obs_spec(preset: &str, s: SensorKind) -> PyResult<ObsSpec> {
    let p = Preset::by_name(preset).ok_or_else(|| {
        PyValueError::new_err(format!(
            "preset `{preset}`: use paper, paper-relative or tuned"
        ))
    })?;
    let mut spec = p.obs_spec(s, &ObsSpec::paper(s));
    // The env's states are not turned into the canonical frame (that is the
    // Rust agent's step before its network), so a model trained on them
    // must not claim it was.
    spec.symmetric = false;
    Ok(spec)
}

fn randomise(shift: f64, turns: bool) -> PyResult<Randomise> {
    if !(shift.is_finite() && shift >= 0.0) {
        return Err(PyValueError::new_err(format!(
            "randomise_shift={shift}: a distance in metres, at least 0"
        )));
    }
    Ok(Randomise {
        shift,
        quarter_turns: turns,
    })
}

fn rows_f32<'py>(
    py: Python<'py>,
    flat: &[f32],
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let n = flat.len() / cols.max(1);
    PyArray1::from_slice(py, flat).reshape([n, cols])
}

fn points<'py>(py: Python<'py>, p: &[[f64; 2]]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let flat: Vec<f64> = p.iter().flatten().copied().collect();
    PyArray1::from_vec(py, flat).reshape([p.len(), 2])
}

/// What a Python env tells of its state vector. A squashed state (every
/// element through x / (1 + |x|)) lies in [-1, 1]; else it is unbounded.
fn spec_dict<'py>(py: Python<'py>, spec: &ObsSpec, preset: &str) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("dim", spec.dim())?;
    d.set_item("layout", spec.layout())?;
    d.set_item("bounded", spec.squash)?;
    d.set_item(
        "obs_spec_json",
        serde_json::to_string(spec).map_err(|e| PyValueError::new_err(e.to_string()))?,
    )?;
    d.set_item("preset", preset)?;
    Ok(d)
}

/// K one-vehicle episodes stepped together (Gymnasium's view).
#[pyclass(module = "swarmgate._core")]
struct Batch {
    inner: SoloBatch,
    continuous: bool,
    max_vehicles: usize,
    preset: String,
}

#[pymethods]
impl Batch {
    #[new]
    #[pyo3(signature = (formation, sensor_name, preset, num_envs, vehicle=None, vehicles=None, continuous=false, randomise_shift=0.0, randomise_turns=false, autoreset=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        formation: &str,
        sensor_name: &str,
        preset: &str,
        num_envs: usize,
        vehicle: Option<usize>,
        vehicles: Option<usize>,
        continuous: bool,
        randomise_shift: f64,
        randomise_turns: bool,
        autoreset: bool,
    ) -> PyResult<Batch> {
        let s = sensor(sensor_name)?;
        let spec = obs_spec(preset, s)?;
        let set = with_vehicles(load_set(formation)?, vehicles)?;
        let params = SimParams::default();
        let swarm = SwarmEnv::new(&set, params.clone(), spec.clone());
        let max_vehicles = swarm.max_vehicles();
        let inner = SoloBatch::new(
            swarm.formations().to_vec(),
            params,
            spec,
            randomise(randomise_shift, randomise_turns)?,
            vehicle,
            num_envs,
            autoreset,
        )
        .map_err(PyValueError::new_err)?;
        Ok(Batch {
            inner,
            continuous,
            max_vehicles,
            preset: preset.to_string(),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.len()
    }
    #[getter]
    fn a_max(&self) -> f64 {
        self.inner.params.a_max
    }
    #[getter]
    fn episode_steps(&self) -> usize {
        self.inner.params.episode_steps
    }
    #[getter]
    fn max_vehicles(&self) -> usize {
        self.max_vehicles
    }
    /// The state: `dim`, `layout`, `bounded`, `obs_spec_json`, `preset`.
    #[getter]
    fn spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        spec_dict(py, &self.inner.obs_spec, &self.preset)
    }

    /// Env `j` on episode 0 of base seed `seed`, or on its next episode.
    #[pyo3(signature = (j, seed=None))]
    fn reset(&mut self, j: usize, seed: Option<u64>) -> PyResult<()> {
        if j >= self.inner.len() {
            return Err(PyValueError::new_err(format!(
                "env {j} of {}",
                self.inner.len()
            )));
        }
        match seed {
            Some(s) => self.inner.reset(j, s),
            None => self.inner.reset_next(j),
        }
        Ok(())
    }

    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        rows_f32(py, self.inner.observations(), self.inner.dim())
    }

    /// One step of every env: discrete actions as int64 (K,), continuous as
    /// float64 (K, 2). Returns (observations, rewards, truncated).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
    )> {
        let result = if self.continuous {
            let a: PyReadonlyArray1<f64> = actions.extract().map_err(|_| {
                PyValueError::new_err(
                    "continuous actions: a float64 array of shape (num_envs * 2,)",
                )
            })?;
            let u = a.as_slice()?.to_vec();
            let inner = &mut self.inner;
            py.allow_threads(|| inner.step(Actions::Continuous(&u)))
        } else {
            let a: PyReadonlyArray1<i64> = actions.extract().map_err(|_| {
                PyValueError::new_err("discrete actions: an int64 array of shape (num_envs,)")
            })?;
            let idx = a.as_slice()?.to_vec();
            let inner = &mut self.inner;
            py.allow_threads(|| inner.step(Actions::Discrete(&idx)))
        };
        result.map_err(PyValueError::new_err)?;
        Ok((
            rows_f32(py, self.inner.observations(), self.inner.dim())?,
            PyArray1::from_slice(py, self.inner.rewards()),
            PyArray1::from_slice(py, self.inner.truncated()),
        ))
    }

    /// What env `j` flies: formation name, slot, step, episode seed.
    fn info<'py>(&self, py: Python<'py>, j: usize) -> PyResult<Bound<'py, PyDict>> {
        if j >= self.inner.len() {
            return Err(PyValueError::new_err(format!(
                "env {j} of {}",
                self.inner.len()
            )));
        }
        let (_, slot, k, seed) = self.inner.episode_of(j);
        let d = PyDict::new(py);
        d.set_item("formation", self.inner.formation_name(j))?;
        d.set_item("vehicle", slot)?;
        d.set_item("step", k)?;
        d.set_item("episode_seed", seed)?;
        Ok(d)
    }

    /// Env `j`'s vehicle position and its formation's slots, for drawing.
    #[allow(clippy::type_complexity)]
    fn scene<'py>(
        &self,
        py: Python<'py>,
        j: usize,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        if j >= self.inner.len() {
            return Err(PyValueError::new_err(format!(
                "env {j} of {}",
                self.inner.len()
            )));
        }
        let p = self.inner.state(j).pos;
        let slots: Vec<[f64; 2]> = self.inner.slots(j).iter().map(|s| [s.x, s.y]).collect();
        Ok((points(py, &[[p.x, p.y]])?, points(py, &slots)?))
    }
}

/// One whole episode of the swarm (PettingZoo's view): every vehicle of
/// the formation, one shared clock.
#[pyclass(module = "swarmgate._core")]
struct Swarm {
    inner: SwarmEnv,
    max_vehicles: usize,
    preset: String,
}

#[pymethods]
impl Swarm {
    #[new]
    #[pyo3(signature = (formation, sensor_name, preset, vehicles=None, randomise_shift=0.0, randomise_turns=false))]
    fn new(
        formation: &str,
        sensor_name: &str,
        preset: &str,
        vehicles: Option<usize>,
        randomise_shift: f64,
        randomise_turns: bool,
    ) -> PyResult<Swarm> {
        let s = sensor(sensor_name)?;
        let spec = obs_spec(preset, s)?;
        let set = with_vehicles(load_set(formation)?, vehicles)?;
        let mut inner = SwarmEnv::new(&set, SimParams::default(), spec);
        inner.randomise = randomise(randomise_shift, randomise_turns)?;
        let max_vehicles = inner
            .formations()
            .iter()
            .map(|f| f.track.slots)
            .max()
            .unwrap_or(0);
        inner.reset(0);
        Ok(Swarm {
            inner,
            max_vehicles,
            preset: preset.to_string(),
        })
    }

    #[getter]
    fn max_vehicles(&self) -> usize {
        self.max_vehicles
    }
    #[getter]
    fn vehicles(&self) -> usize {
        self.inner.vehicles()
    }
    #[getter]
    fn episode_steps(&self) -> usize {
        self.inner.params.episode_steps
    }
    #[getter]
    fn step_index(&self) -> usize {
        self.inner.step_index()
    }
    #[getter]
    fn formation(&self) -> String {
        self.inner.current().formation.name.clone()
    }
    /// The state: `dim`, `layout`, `bounded`, `obs_spec_json`, `preset`.
    #[getter]
    fn spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        spec_dict(py, &self.inner.obs_spec, &self.preset)
    }

    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.inner.reset(seed);
        rows_f32(py, self.inner.observations(), self.inner.obs_spec.dim())
    }

    /// One step: int64 actions, one per vehicle. Returns (observations,
    /// rewards, done).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f64>>, bool)> {
        let n = self.inner.vehicles();
        if actions.len() != n {
            return Err(PyValueError::new_err(format!(
                "{} actions for {n} vehicles",
                actions.len()
            )));
        }
        if self.inner.done() {
            return Err(PyValueError::new_err("the episode is over: reset first"));
        }
        let acts = actions
            .as_slice()?
            .iter()
            .map(|&i| {
                usize::try_from(i)
                    .ok()
                    .and_then(Action::try_from_index)
                    .ok_or_else(|| PyValueError::new_err(format!("action {i} is not in 0..5")))
            })
            .collect::<PyResult<Vec<_>>>()?;
        let (r, done) = self.inner.step(&acts);
        let r = PyArray1::from_slice(py, r);
        Ok((
            rows_f32(py, self.inner.observations(), self.inner.obs_spec.dim())?,
            r,
            done,
        ))
    }

    /// Vehicle positions and slot positions now, for drawing.
    #[allow(clippy::type_complexity)]
    fn scene<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let k = self.inner.step_index();
        let track = &self.inner.current().track;
        let pos: Vec<[f64; 2]> = self
            .inner
            .states()
            .iter()
            .map(|s| [s.pos.x, s.pos.y])
            .collect();
        let slots: Vec<[f64; 2]> = (0..track.slots)
            .map(|i| {
                let p = track.pos(i, k);
                [p.x, p.y]
            })
            .collect();
        Ok((points(py, &pos)?, points(py, &slots)?))
    }
}

/// A model file of the project's format (`swarmgate-dqn/1`): what the SITL,
/// `eval` and `agent` load.
#[pyclass(module = "swarmgate._core")]
struct Policy {
    model: Model,
    agent: AgentPolicy,
}

impl Policy {
    fn states<'a>(&self, obs: &'a PyReadonlyArray2<'_, f32>) -> PyResult<(&'a [f32], usize)> {
        let d = self.model.net.state_dim;
        let shape = obs.shape();
        if shape.len() != 2 || shape[1] != d {
            return Err(PyValueError::new_err(format!(
                "observations of shape {shape:?}: this model reads states of {d} elements ({})",
                self.model.info.obs.layout().join(", ")
            )));
        }
        let flat = obs
            .as_slice()
            .map_err(|_| PyValueError::new_err("observations: a C-contiguous float32 array"))?;
        Ok((flat, shape[0]))
    }
}

#[pymethods]
impl Policy {
    #[getter]
    fn sensor(&self) -> String {
        self.model.info.obs.sensor.to_string()
    }
    #[getter]
    fn preset(&self) -> String {
        self.model.info.preset.clone()
    }
    #[getter]
    fn layout(&self) -> Vec<String> {
        self.model.info.obs.layout()
    }
    #[getter]
    fn obs_spec_json(&self) -> String {
        serde_json::to_string(&self.model.info.obs).unwrap_or_default()
    }
    #[getter]
    fn head(&self) -> &'static str {
        match self.model.net.head {
            Head::Single => "single",
            Head::Multi => "multi",
        }
    }
    #[getter]
    fn training_command(&self) -> String {
        self.model.info.training_command.clone()
    }
    #[getter]
    fn seed(&self) -> u64 {
        self.model.info.seed
    }
    #[getter]
    fn episodes(&self) -> usize {
        self.model.info.episodes
    }

    /// How many networks the model sums (1: one network).
    #[getter]
    fn members(&self) -> usize {
        1 + self.model.others.len()
    }

    /// One member's layers as (weight [out x in], bias [out]) pairs,
    /// PyTorch's layout (member 0: the first, or only, network).
    #[allow(clippy::type_complexity)]
    #[pyo3(signature = (member=0))]
    fn weights<'py>(
        &self,
        py: Python<'py>,
        member: usize,
    ) -> PyResult<Vec<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>)>> {
        let net = match member {
            0 => &self.model.net,
            k => self.model.others.get(k - 1).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "member {k}: this model has {} member(s), numbered from 0",
                    1 + self.model.others.len()
                ))
            })?,
        };
        let mlp = &net.mlp;
        let s = &mlp.shape;
        (0..s.layers())
            .map(|l| {
                let (w, b) = s.offsets(l);
                let (inp, out) = (s.sizes[l], s.sizes[l + 1]);
                let wt = &mlp.params[w..b];
                let torch: Vec<f32> = (0..out * inp)
                    .map(|q| wt[(q % inp) * out + q / inp])
                    .collect();
                Ok((
                    PyArray1::from_vec(py, torch).reshape([out, inp])?,
                    PyArray1::from_slice(py, &mlp.params[b..b + out]),
                ))
            })
            .collect()
    }

    /// Q values of the five actions, in the paper's action order, for each
    /// state row, as the Rust agent ranks them: a symmetric model reads the
    /// state in its canonical frame and its actions are turned back; an
    /// ensemble's members are summed.
    fn q_values<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (flat, rows) = self.states(&obs)?;
        let d = self.model.net.state_dim;
        let mut out = Vec::with_capacity(rows * Action::COUNT);
        for r in 0..rows {
            out.extend(self.agent.q_values(&flat[r * d..(r + 1) * d]));
        }
        rows_f32(py, &out, Action::COUNT)
    }

    /// The Rust agent's greedy action for each state row.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let (flat, rows) = self.states(&obs)?;
        let d = self.model.net.state_dim;
        let acts: Vec<i64> = (0..rows)
            .map(|r| self.agent.decide(&flat[r * d..(r + 1) * d]).index() as i64)
            .collect();
        Ok(PyArray1::from_vec(py, acts))
    }
}

fn model_error(e: ModelError) -> PyErr {
    match &e {
        ModelError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        _ => PyValueError::new_err(e.to_string()),
    }
}

fn policy_of(model: Model) -> Policy {
    let agent = AgentPolicy::of_model(&model);
    Policy { model, agent }
}

/// Reads a model file; `sensor`, when given, must be the model's.
#[pyfunction]
#[pyo3(signature = (path, sensor_name=None))]
fn load_policy(path: &str, sensor_name: Option<&str>) -> PyResult<Policy> {
    let model = files::load_model(Path::new(path)).map_err(model_error)?;
    if let Some(name) = sensor_name {
        let want = sensor(name)?;
        model
            .check_compatible(path, want, &SimParams::default())
            .map_err(model_error)?;
    }
    Ok(policy_of(model))
}

/// Writes a multi-head ReLU network (PyTorch-layout layers) as a model file
/// for states of `obs_spec_json`; returns the policy as it reads back.
#[pyfunction]
#[pyo3(signature = (path, weights, obs_spec_json, preset, training_command, seed, episodes))]
#[allow(clippy::too_many_arguments)]
fn save_policy(
    path: &str,
    weights: Vec<(PyReadonlyArray2<'_, f32>, PyReadonlyArray1<'_, f32>)>,
    obs_spec_json: &str,
    preset: &str,
    training_command: &str,
    seed: u64,
    episodes: usize,
) -> PyResult<Policy> {
    let obs: ObsSpec = serde_json::from_str(obs_spec_json)
        .map_err(|e| PyValueError::new_err(format!("obs_spec: {e}")))?;
    let d = obs.dim();
    if weights.is_empty() {
        return Err(PyValueError::new_err("weights: at least one layer"));
    }
    let mut sizes = vec![d];
    let mut params = Vec::new();
    for (l, (w, b)) in weights.iter().enumerate() {
        let (ws, bs) = (w.shape(), b.shape());
        let inp = *sizes.last().unwrap_or(&0);
        if ws[1] != inp || bs[0] != ws[0] {
            return Err(PyValueError::new_err(format!(
                "layer {l}: weight {ws:?} and bias {bs:?} do not follow an input of {inp} (weights are [out, in], PyTorch's layout)"
            )));
        }
        let (out, wv) = (ws[0], w.as_array());
        for i in 0..inp {
            for o in 0..out {
                params.push(wv[[o, i]]);
            }
        }
        params.extend(b.as_array().iter().copied());
        sizes.push(out);
    }
    if sizes.last() != Some(&Action::COUNT) {
        return Err(PyValueError::new_err(format!(
            "the last layer has {} outputs: a Q-network here has one per action ({})",
            sizes.last().copied().unwrap_or(0),
            Action::COUNT
        )));
    }
    if params.iter().any(|v| !v.is_finite()) {
        return Err(PyValueError::new_err("weights contain NaN or infinity"));
    }
    let p = SimParams::default();
    let model = Model {
        info: ModelInfo {
            preset: preset.to_string(),
            obs,
            head: Head::Multi,
            dt: p.dt,
            a_max: p.a_max,
            dqn_config_json: String::new(),
            training_command: training_command.to_string(),
            seed,
            episodes,
        },
        net: QNet {
            mlp: Mlp {
                shape: Shape { sizes },
                params,
            },
            head: Head::Multi,
            state_dim: d,
        },
        others: Vec::new(),
    };
    let bytes = model
        .to_bytes()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let back = Model::from_bytes(path, &bytes).map_err(model_error)?;
    files::write_atomic(Path::new(path), &bytes)
        .map_err(|e| PyValueError::new_err(format!("{path}: {e}")))?;
    Ok(policy_of(back))
}

/// Seed for stream (`purpose`, `index`) under `master`: the Rust side's
/// seed derivation (`swarmgate eval` seeds episode i with
/// `derive(seed, "eval-episode", i)`).
#[pyfunction]
fn derive(master: u64, purpose: &str, index: u64) -> u64 {
    rng::derive(master, purpose, index)
}

/// The seed of episode `e` of an env with base seed `base`.
#[pyfunction]
fn episode_seed(base: u64, e: u64) -> u64 {
    solo::episode_seed(base, e)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Batch>()?;
    m.add_class::<Swarm>()?;
    m.add_class::<Policy>()?;
    m.add_function(wrap_pyfunction!(episode_seed, m)?)?;
    m.add_function(wrap_pyfunction!(derive, m)?)?;
    m.add_function(wrap_pyfunction!(load_policy, m)?)?;
    m.add_function(wrap_pyfunction!(save_policy, m)?)?;
    m.add(
        "ACTIONS",
        Action::ALL.iter().map(|a| a.symbol()).collect::<Vec<_>>(),
    )?;
    Ok(())
}
