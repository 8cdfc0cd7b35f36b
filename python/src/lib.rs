//! The native half of the `crane_rl` Python package: crane-rl's environments, exactly as the
//! binary steps them, behind a thin layer that only converts values. The Gymnasium classes
//! (spaces, `render_mode`, the SB3 `VecEnv`) are written in Python on top of these two
//! classes (`crane_rl/envs.py`, `crane_rl/vec_env.py`).
//!
//! - [`NativeEnv`]: one environment; `reset(seed)` gives the episode `crane-rl play --seed`
//!   plays, and `step` the same numbers, bit for bit.
//! - [`NativeVecEnv`]: crane-rl's own [`VecEnv`] (automatic reset, episode `k` of env `i`
//!   seeded as training seeds it), with NumPy arrays in and out.
//!
//! Every setting error is a `ValueError` carrying the message the TOML loader gives.

use std::collections::BTreeMap;

use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crane_rl::config::{env_from_table, EnvConfig};
use crane_rl::env::crane::Crane;
use crane_rl::env::lunar::LunarLander;
use crane_rl::env::{Env, EnvError, EpisodeEnd, Info, ResetOptions, Step, VecEnv};
use crane_rl::render::crane::CraneRecording;
use crane_rl::render::lunar::LunarRecording;
use crane_rl::render::{rasterise, Recording};

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// An environment error: a bad action or option is the caller's (`ValueError`); stepping a
/// finished or unreset episode is a misuse of the API (`RuntimeError`, as Gymnasium's
/// order-enforcing wrapper raises).
fn env_error(e: EnvError) -> PyErr {
    match e {
        EnvError::StepAfterDone | EnvError::NotReset => PyRuntimeError::new_err(e.to_string()),
        other => value_error(other),
    }
}

/// A Python value as TOML: bool, int, float, str, sequences and dicts of them.
fn to_toml(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v
            .extract()
            .map_err(|_| value_error(format!("{key}: the integer {v} does not fit in 64 bits")))?;
        return Ok(toml::Value::Integer(i));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        return Ok(toml::Value::Table(to_table(d, Some(key))?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = v.extract()?;
        let items = items
            .iter()
            .map(|x| to_toml(key, x))
            .collect::<PyResult<_>>()?;
        return Ok(toml::Value::Array(items));
    }
    // NumPy scalars and the like: whatever converts to a float.
    if let Ok(f) = v.extract::<f64>() {
        return Ok(toml::Value::Float(f));
    }
    Err(value_error(format!(
        "{key}: cannot use a value of type {} as a setting",
        v.get_type().name()?
    )))
}

/// Keyword arguments as an `[env]` table; a key with dots (`"slew.max_speed"`) is a nested
/// one, as in `--set env.slew.max_speed=...`.
fn to_table(d: &Bound<'_, PyDict>, prefix: Option<&str>) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let k: String = k
            .extract()
            .map_err(|_| value_error(format!("setting names are strings, not {k}")))?;
        let full = prefix.map_or(k.clone(), |p| format!("{p}.{k}"));
        let value = to_toml(&full, &v)?;
        let mut parts: Vec<&str> = k.split('.').collect();
        let last = parts.pop().unwrap_or_default();
        let mut cur = &mut t;
        for p in parts {
            let next = cur
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            cur = next
                .as_table_mut()
                .ok_or_else(|| value_error(format!("{full}: `{p}` is set twice")))?;
        }
        cur.insert(last.to_string(), value);
    }
    Ok(t)
}

/// The checked settings of environment `id` (`crane` or `lunar`) from keyword arguments.
fn env_config(source: &str, id: &str, settings: Option<&Bound<'_, PyDict>>) -> PyResult<EnvConfig> {
    let table = settings.map_or(Ok(toml::Table::new()), |d| to_table(d, None))?;
    env_from_table(source, id, table).map_err(value_error)
}

/// Reset options: a dict of names to sequences of numbers (`start`, `goal` on the crane).
fn reset_options(options: Option<&Bound<'_, PyDict>>) -> PyResult<ResetOptions> {
    let mut values = BTreeMap::new();
    for (k, v) in options.into_iter().flat_map(|d| d.iter()) {
        let name: String = k.extract()?;
        let nums: Vec<f64> = v.extract().map_err(|_| {
            value_error(format!(
                "reset option `{name}`: expected a sequence of numbers"
            ))
        })?;
        values.insert(name, nums);
    }
    Ok(ResetOptions { values })
}

/// `info` as Gymnasium expects it: the metrics by name, and `events` as a list of strings.
fn info_dict<'py>(py: Python<'py>, info: &Info) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in &info.metrics {
        d.set_item(*k, *v)?;
    }
    d.set_item("events", info.events.clone())?;
    Ok(d)
}

/// The concrete environment: rendering needs to know which it is.
enum Concrete {
    Crane(Box<Crane>),
    Lunar(Box<LunarLander>),
}

impl Concrete {
    fn new(cfg: &EnvConfig) -> Result<Self, EnvError> {
        Ok(match cfg {
            EnvConfig::Crane(c) => Concrete::Crane(Box::new(Crane::new(c.clone())?)),
            EnvConfig::Lunar(c) => Concrete::Lunar(Box::new(LunarLander::new(c.clone())?)),
        })
    }

    fn env(&mut self) -> &mut dyn Env {
        match self {
            Concrete::Crane(e) => e.as_mut(),
            Concrete::Lunar(e) => e.as_mut(),
        }
    }

    fn env_ref(&self) -> &dyn Env {
        match self {
            Concrete::Crane(e) => e.as_ref(),
            Concrete::Lunar(e) => e.as_ref(),
        }
    }

    /// A recording that starts at the state just reset into.
    fn start_recording(&self, obs: &[f32]) -> Option<Recording> {
        match self {
            Concrete::Crane(e) => Some(Recording::Crane(CraneRecording::new(e))),
            Concrete::Lunar(e) => LunarRecording::new(e, obs).map(Recording::Lunar),
        }
    }

    fn record(&self, rec: &mut Recording, action: &[f32], step: &Step) {
        match (self, rec) {
            (Concrete::Crane(e), Recording::Crane(r)) => {
                r.record(e, step.reward, &step.info.events)
            }
            (Concrete::Lunar(e), Recording::Lunar(r)) => {
                let a = [action[0], action[1]];
                r.record(e, a, step);
            }
            _ => {}
        }
    }
}

/// One environment (`_native.Env("crane", {"divider": {"enabled": False}}, record=True)`).
#[pyclass(module = "crane_rl._native", name = "Env")]
struct NativeEnv {
    env: Concrete,
    config: EnvConfig,
    /// The episode so far, when frames are to be rendered.
    recording: Option<Recording>,
    record: bool,
}

#[pymethods]
impl NativeEnv {
    #[new]
    #[pyo3(signature = (id, settings=None, record=false, source=None))]
    fn new(
        id: &str,
        settings: Option<&Bound<'_, PyDict>>,
        record: bool,
        source: Option<&str>,
    ) -> PyResult<Self> {
        let config = env_config(source.unwrap_or(id), id, settings)?;
        let env = Concrete::new(&config).map_err(value_error)?;
        Ok(NativeEnv {
            env,
            config,
            recording: None,
            record,
        })
    }

    /// `(low, high)` of the observation space.
    fn observation_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let s = self.env.env_ref().observation_space();
        (s.low.clone(), s.high.clone())
    }

    /// `(low, high)` of the action space.
    fn action_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let s = self.env.env_ref().action_space();
        (s.low.clone(), s.high.clone())
    }

    /// Seconds of simulated time per step (the crane's `dt_s`; the lander runs at 50 Hz).
    #[getter]
    fn dt_s(&self) -> f64 {
        match &self.config {
            EnvConfig::Crane(c) => c.dt_s,
            EnvConfig::Lunar(_) => 1.0 / 50.0,
        }
    }

    /// The resolved `[env]` table as TOML, every default filled in (what a run's config.toml
    /// would say).
    fn config_toml(&self) -> PyResult<String> {
        let mut doc = toml::Table::new();
        let env = toml::Value::try_from(&self.config).map_err(value_error)?;
        doc.insert("env".into(), env);
        toml::to_string(&doc).map_err(value_error)
    }

    #[pyo3(signature = (seed=None, options=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        options: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let options = reset_options(options)?;
        let obs = self.env.env().reset(seed, &options).map_err(env_error)?;
        self.recording = if self.record {
            self.env.start_recording(&obs)
        } else {
            None
        };
        Ok(obs.into_pyarray(py))
    }

    /// `(obs, reward, terminated, truncated, info)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: Vec<f32>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f32>>,
        f64,
        bool,
        bool,
        Bound<'py, PyDict>,
    )> {
        let step = self.env.env().step(&action).map_err(env_error)?;
        if let Some(rec) = self.recording.as_mut() {
            self.env.record(rec, &action, &step);
        }
        let info = info_dict(py, &step.info)?;
        let Step {
            obs,
            reward,
            terminated,
            truncated,
            ..
        } = step;
        Ok((obs.into_pyarray(py), reward, terminated, truncated, info))
    }

    /// The last recorded step as an `H × W × 3` uint8 array, drawn as `play --render` draws
    /// it; `None` when the env was made without `record` or before the first reset.
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray3<u8>>>> {
        let Some(scene) = self.recording.as_ref().and_then(Recording::latest) else {
            return Ok(None);
        };
        let pm = rasterise(&scene).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let (w, h) = (pm.width() as usize, pm.height() as usize);
        // Every pixel is opaque, so the premultiplied RGBA bytes are the colours.
        let rgb: Vec<u8> = pm
            .data()
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        let arr = numpy::ndarray::Array3::from_shape_vec((h, w, 3), rgb)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(Some(arr.into_pyarray(py)))
    }

    /// The crane's state as `play --trace` writes it (joints, velocities, tip, hook, goal,
    /// distance, steps); `None` on the lander.
    fn crane_state<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Concrete::Crane(c) = &self.env else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("q", c.joints().to_vec())?;
        d.set_item("v", c.joint_velocities().to_vec())?;
        d.set_item("tip", c.tip().to_vec())?;
        d.set_item("hook", c.hook().to_vec())?;
        d.set_item("goal", c.goal().to_vec())?;
        d.set_item("distance", c.distance())?;
        d.set_item("steps", c.steps())?;
        Ok(Some(d))
    }
}

/// What [`NativeVecEnv::step`] returns for an episode that ended: `(env index, final obs,
/// return, length, terminated, truncated, info)`.
type Ended<'py> = (
    usize,
    Bound<'py, PyArray1<f32>>,
    f64,
    u32,
    bool,
    bool,
    Bound<'py, PyDict>,
);

/// crane-rl's [`VecEnv`]: `n` environments with automatic reset.
#[pyclass(module = "crane_rl._native", name = "VecEnv")]
struct NativeVecEnv {
    vec: VecEnv,
    obs: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    ends: Vec<EpisodeEnd>,
}

#[pymethods]
impl NativeVecEnv {
    /// `seed` seeds episode `k` of env `i` as a crane-rl training run with that seed does;
    /// `threads` > 1 steps the envs on helper threads too.
    #[new]
    #[pyo3(signature = (id, n, seed, settings=None, threads=1, source=None))]
    fn new(
        id: &str,
        n: usize,
        seed: u64,
        settings: Option<&Bound<'_, PyDict>>,
        threads: usize,
        source: Option<&str>,
    ) -> PyResult<Self> {
        let config = env_config(source.unwrap_or(id), id, settings)?;
        let envs = (0..n)
            .map(|_| config.make())
            .collect::<Result<Vec<_>, _>>()
            .map_err(value_error)?;
        let vec = VecEnv::new(envs, seed, threads).map_err(value_error)?;
        Ok(NativeVecEnv {
            obs: vec![0.0; n * vec.obs_dim()],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            ends: Vec::new(),
            vec,
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.vec.num_envs()
    }

    /// Resets every env to its first episode; `n × obs_dim` observations.
    fn reset<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        self.vec.reset(&mut self.obs).map_err(env_error)?;
        self.observations(py)
    }

    /// `(obs, rewards, terminated, truncated, ended)`: after a done step, env i's row of `obs`
    /// is the next episode's first observation and its entry in `ended` holds the final one.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<f32>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Vec<Ended<'py>>,
    )> {
        let (n, ad) = (self.vec.num_envs(), self.vec.act_dim());
        if actions.shape() != [n, ad] {
            return Err(value_error(format!(
                "actions have shape {:?}, expected [{n}, {ad}]",
                actions.shape()
            )));
        }
        let flat: Vec<f32> = actions.as_array().iter().copied().collect();
        self.ends.clear();
        let vec = &mut self.vec;
        let (obs, rewards, terminated, truncated, ends) = (
            &mut self.obs,
            &mut self.rewards,
            &mut self.terminated,
            &mut self.truncated,
            &mut self.ends,
        );
        py.detach(|| vec.step(&flat, obs, rewards, terminated, truncated, ends))
            .map_err(env_error)?;
        let ended = self
            .ends
            .drain(..)
            .map(|e| {
                let info = info_dict(py, &e.info)?;
                Ok((
                    e.env,
                    e.final_obs.into_pyarray(py),
                    e.episode_return,
                    e.length,
                    e.terminated,
                    e.truncated,
                    info,
                ))
            })
            .collect::<PyResult<Vec<_>>>()?;
        Ok((
            self.observations(py)?,
            PyArray1::from_slice(py, &self.rewards),
            PyArray1::from_slice(py, &self.terminated),
            PyArray1::from_slice(py, &self.truncated),
            ended,
        ))
    }
}

impl NativeVecEnv {
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let n = self.vec.num_envs();
        let arr = numpy::ndarray::Array2::from_shape_vec((n, self.vec.obs_dim()), self.obs.clone())
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(arr.into_pyarray(py))
    }
}

/// Seconds the Rust [`VecEnv`] alone takes for `steps` batched steps of `n` envs with uniform
/// random actions drawn beforehand: the floor `bench/bench-python.py` compares the Python
/// stepping with (the same loop as `CraneRLVecEnv.step`, without Python in it).
#[pyfunction]
#[pyo3(signature = (id, n, steps, seed=0, settings=None))]
fn time_rust_steps(
    py: Python<'_>,
    id: &str,
    n: usize,
    steps: usize,
    seed: u64,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<f64> {
    let mut v = NativeVecEnv::new(id, n, seed, settings, 1, None)?;
    let mut rng = crane_rl::rng::Rng::seed_from(seed);
    let actions: Vec<f32> = (0..steps * n * v.vec.act_dim())
        .map(|_| rng.uniform_range(-1.0, 1.0) as f32)
        .collect();
    v.vec.reset(&mut v.obs).map_err(env_error)?;
    py.detach(|| {
        let t0 = std::time::Instant::now();
        for a in actions.chunks(n * v.vec.act_dim()) {
            v.ends.clear();
            let NativeVecEnv {
                vec,
                obs,
                rewards,
                terminated,
                truncated,
                ends,
            } = &mut v;
            vec.step(a, obs, rewards, terminated, truncated, ends)?;
        }
        Ok(t0.elapsed().as_secs_f64())
    })
    .map_err(env_error)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<NativeEnv>()?;
    m.add_class::<NativeVecEnv>()?;
    m.add_function(wrap_pyfunction!(time_rust_steps, m)?)?;
    // Held-out episode seeds, as `crane-rl eval` numbers them: test episode j has seed
    // TEST_SEED_BASE + j, validation episode j VALIDATION_SEED_BASE + j.
    m.add("TEST_SEED_BASE", crane_rl::eval::SeedSet::Test.base())?;
    m.add(
        "VALIDATION_SEED_BASE",
        crane_rl::eval::SeedSet::Validation.base(),
    )?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
