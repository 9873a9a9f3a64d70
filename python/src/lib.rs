//! `swarmgate._core`: the Rust environment behind the Python package. Thin
//! on purpose: formations are loaded, episodes drawn and stepped by the same
//! code the Rust trainer and evaluator run (`core::env::SwarmEnv`,
//! `core::solo::SoloBatch`); this file only turns arrays and errors into
//! Python's. Every error is a Python exception, never a panic: input from
//! Python is checked before it reaches the core.

use std::path::Path;

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyKeyError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use swarmgate::core::env::{Randomise, SwarmEnv};
use swarmgate::core::formation::FormationSet;
use swarmgate::core::sensors::{ObsSpec, SensorKind};
use swarmgate::core::sim::{Action, SimParams};
use swarmgate::core::solo::{self, Actions, SoloBatch};
use swarmgate::learn::Preset;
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
    Ok(p.obs_spec(s, &ObsSpec::paper(s)))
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

fn rows<'py>(py: Python<'py>, flat: &[f32], cols: usize) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let n = flat.len() / cols.max(1);
    PyArray1::from_slice(py, flat).reshape([n, cols])
}

fn points<'py>(py: Python<'py>, p: &[[f64; 2]]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let flat: Vec<f64> = p.iter().flatten().copied().collect();
    PyArray1::from_vec(py, flat).reshape([p.len(), 2])
}

/// K one-vehicle episodes stepped together (Gymnasium's view).
#[pyclass(module = "swarmgate._core")]
struct Batch {
    inner: SoloBatch,
    continuous: bool,
    max_vehicles: usize,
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
        let max_vehicles = swarm
            .formations()
            .iter()
            .map(|f| f.track.slots)
            .max()
            .unwrap_or(0);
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
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.len()
    }
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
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
    #[getter]
    fn layout(&self) -> Vec<String> {
        self.inner.obs_spec.layout()
    }
    /// Every element of a squashed state lies in [-1, 1]; else unbounded.
    #[getter]
    fn bounded(&self) -> bool {
        self.inner.obs_spec.squash
    }
    #[getter]
    fn obs_spec_json(&self) -> String {
        serde_json::to_string(&self.inner.obs_spec).unwrap_or_default()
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
        rows(py, self.inner.observations(), self.inner.dim())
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
            rows(py, self.inner.observations(), self.inner.dim())?,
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
        })
    }

    #[getter]
    fn dim(&self) -> usize {
        self.inner.obs_spec.dim()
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
    #[getter]
    fn layout(&self) -> Vec<String> {
        self.inner.obs_spec.layout()
    }
    /// Every element of a squashed state lies in [-1, 1]; else unbounded.
    #[getter]
    fn bounded(&self) -> bool {
        self.inner.obs_spec.squash
    }

    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.inner.reset(seed);
        rows(py, self.inner.observations(), self.inner.obs_spec.dim())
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
            rows(py, self.inner.observations(), self.inner.obs_spec.dim())?,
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

/// The seed of episode `e` of an env with base seed `base`.
#[pyfunction]
fn episode_seed(base: u64, e: u64) -> u64 {
    solo::episode_seed(base, e)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Batch>()?;
    m.add_class::<Swarm>()?;
    m.add_function(wrap_pyfunction!(episode_seed, m)?)?;
    m.add(
        "ACTIONS",
        Action::ALL.iter().map(|a| a.symbol()).collect::<Vec<_>>(),
    )?;
    Ok(())
}
