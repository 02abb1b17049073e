//! `Simulator`: one episode of the core, stepped with an array of the agents'
//! normalised actions (the core decodes them).

use std::sync::{Mutex, MutexGuard, TryLockError};
use std::time::Instant;

use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyIndexError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use coopsearch_core::action::{ActionDecoder, ActionMode, Actions};
use coopsearch_core::observation::{self, Part};
use coopsearch_core::rng::{stream, Stream};
use coopsearch_core::sim::{task, AgentAction};
use coopsearch_core::{render, Config, Control, Pose, Simulator as CoreSimulator};

use crate::error::{borrow_refused, to_py};

/// One environment instance of the Rust core. The state sits behind a mutex
/// (the class is frozen, so pyo3 keeps no borrow flag): a call made while
/// another thread is inside one (a step releases the interpreter lock while
/// agents plan) gets [`BUSY`] instead of waiting or pyo3's "Already borrowed".
#[pyclass(module = "coopsearch_env._core", frozen)]
pub struct Simulator {
    inner: Mutex<CoreSimulator>,
}

/// The error of a call that meets another thread's call on the same simulator.
pub const BUSY: &str =
    "this environment is being stepped by another thread; use one environment per thread";

/// Longest `free_time` horizon, s: the closed-form arc keeps its heading exact
/// to well under a degree up to there at any allowed yaw rate.
const MAX_FREE_TIME: f64 = 1e9;

/// Relative slack on `free_time`'s controls, as the step allows.
const CONTROL_SLACK: f64 = 1e-9;

type StepResult<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray2<i64>>,
    Bound<'py, PyArray1<bool>>,
);

/// `(low, high)` float32 arrays.
type Bounds<'py> = (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>);

fn layout(parts: Vec<Part>) -> Vec<(String, usize, usize)> {
    parts
        .into_iter()
        .map(|p| (p.name.to_string(), p.start, p.len))
        .collect()
}

fn matrix<'py, T: numpy::Element>(
    py: Python<'py>,
    data: Vec<T>,
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    PyArray1::from_vec(py, data).reshape([rows, cols])
}

#[pymethods]
impl Simulator {
    /// Builds a simulator from a config JSON object (missing fields default).
    #[new]
    fn new(config_json: &str) -> PyResult<Self> {
        let config = Config::from_json(config_json).map_err(to_py)?;
        let inner = CoreSimulator::new(config).map_err(to_py)?;
        Ok(Simulator::wrap(inner))
    }

    /// Rebuilds a simulator from `to_bytes()`.
    #[staticmethod]
    fn from_bytes(data: &[u8]) -> PyResult<Self> {
        CoreSimulator::from_bytes(data)
            .map(Simulator::wrap)
            .map_err(to_py)
    }

    /// The whole state as bytes.
    fn to_bytes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        Ok(PyBytes::new(py, &self.lock()?.to_bytes()))
    }

    /// Pickles through `to_bytes` / `from_bytes`.
    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
        let from_bytes = slf.get_type().getattr("from_bytes")?;
        Ok((from_bytes, (slf.get().to_bytes(slf.py())?,)))
    }

    /// The full config, as JSON.
    fn config_json(&self) -> PyResult<String> {
        Ok(self.lock()?.config().to_json())
    }

    /// The episode's obstacles as JSON, in the format of the config's
    /// `obstacles` (the config's own followed by those generated for this
    /// episode with `clutter_count`).
    fn obstacles_json(&self) -> PyResult<String> {
        let sim = self.lock()?;
        Ok(coopsearch_core::layout::obstacles_to_json(
            &sim.world().obstacles,
        ))
    }

    /// The episode's obstacles as a list of dicts in the config's format:
    /// `{"type": "circle", "center": [x, y], "radius": r}`, `{"type": "rect",
    /// "min": [x0, y0], "max": [x1, y1]}`, `{"type": "polygon", "vertices": [[x, y], ...]}`.
    fn obstacles<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = self.obstacles_json()?;
        py.import("json")?.call_method1("loads", (text,))
    }

    #[getter]
    fn n_agents(&self) -> PyResult<usize> {
        Ok(self.lock()?.config().n_agents)
    }

    #[getter]
    fn n_targets(&self) -> PyResult<usize> {
        Ok(self.lock()?.config().n_targets)
    }

    #[getter]
    fn obs_dim(&self) -> PyResult<usize> {
        Ok(observation::obs_dim(&*self.lock()?))
    }

    #[getter]
    fn state_dim(&self) -> PyResult<usize> {
        Ok(observation::state_dim(&*self.lock()?))
    }

    /// Checks `actions` as `step` would (same errors) without stepping.
    fn check_actions(&self, actions: &Bound<'_, PyAny>) -> PyResult<()> {
        let guard = self.lock()?;
        let values = ActionValues::read(actions, guard.config().n_agents, guard.decoder())?;
        guard.decode(values.as_actions()).map_err(to_py)?;
        Ok(())
    }

    /// One agent's action space: `("box", width)` for `width` real numbers in
    /// `[-1, 1]` (the continuous modes), or `("discrete", n)` for an index in
    /// `[0, n - 1]`, the last meaning "use the IDC planner".
    #[getter]
    fn action_space_spec(&self) -> PyResult<(&'static str, usize)> {
        Ok(self.lock()?.decoder().space_spec())
    }

    /// What one agent's action may be, the text that ends every error about one.
    #[getter]
    fn action_expected(&self) -> PyResult<String> {
        Ok(self.lock()?.decoder().expected())
    }

    #[getter]
    fn step_count(&self) -> PyResult<usize> {
        Ok(self.lock()?.step_count())
    }

    #[getter]
    fn time(&self) -> PyResult<f64> {
        Ok(self.lock()?.time())
    }

    #[getter]
    fn is_reset(&self) -> PyResult<bool> {
        Ok(self.lock()?.is_started())
    }

    #[getter]
    fn is_truncated(&self) -> PyResult<bool> {
        Ok(self.lock()?.is_truncated())
    }

    #[getter]
    fn is_terminated(&self) -> PyResult<bool> {
        Ok(self.lock()?.is_terminated())
    }

    /// `(name, start, length)` of each part of one agent's observation.
    fn obs_layout(&self) -> PyResult<Vec<(String, usize, usize)>> {
        Ok(layout(observation::obs_layout(&*self.lock()?)))
    }

    /// `(name, start, length)` of each part of the state.
    fn state_layout(&self) -> PyResult<Vec<(String, usize, usize)>> {
        Ok(layout(observation::state_layout(&*self.lock()?)))
    }

    /// `(low, high)` of the observation, float32.
    fn obs_bounds<'py>(&self, py: Python<'py>) -> PyResult<Bounds<'py>> {
        let (low, high) = observation::obs_bounds(&*self.lock()?);
        Ok((PyArray1::from_vec(py, low), PyArray1::from_vec(py, high)))
    }

    /// `(low, high)` of the state, float32.
    fn state_bounds<'py>(&self, py: Python<'py>) -> PyResult<Bounds<'py>> {
        let (low, high) = observation::state_bounds(&*self.lock()?);
        Ok((PyArray1::from_vec(py, low), PyArray1::from_vec(py, high)))
    }

    /// Starts a new episode determined by `seed` alone.
    fn reset(&self, seed: u64) -> PyResult<()> {
        self.lock()?.reset(seed).map_err(to_py)
    }

    /// Steps every agent with its normalised action: `actions` is a float32 or
    /// float64 `(n, width)` array in the continuous modes, an int64 `(n,)`
    /// array in discrete mode (`action_space_spec` says which), read by the
    /// core's decoder as `action_mode` and `clip_actions` say. A bad action is
    /// a `ValueError` naming the agent and the allowed values, and changes
    /// nothing. Returns `(rewards, terms, agent_collisions,
    /// obstacle_collisions, detections, used_planner)`. The interpreter lock
    /// is released while agents plan.
    fn step<'py>(&self, py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<StepResult<'py>> {
        let mut guard = self.lock()?;
        let n = guard.config().n_agents;
        let values = ActionValues::read(actions, n, guard.decoder())?;
        let decoded = guard.decode(values.as_actions()).map_err(to_py)?;
        let plans = decoded.iter().any(|a| matches!(a, AgentAction::Planner));
        let inner: &mut CoreSimulator = &mut guard;
        let out = if plans {
            py.detach(|| inner.step_actions(&decoded))
        } else {
            inner.step_actions(&decoded)
        }
        .map_err(to_py)?;
        drop(guard);
        let terms: Vec<f64> = out.terms.iter().flat_map(|t| t.as_array()).collect();
        let detections: Vec<i64> = out
            .detections
            .iter()
            .flat_map(|&(i, k)| [i as i64, k as i64])
            .collect();
        let pairs = out.detections.len();
        Ok((
            PyArray1::from_vec(py, out.rewards),
            matrix(py, terms, n, task::TERM_NAMES.len())?,
            PyArray1::from_vec(py, out.agent_collisions.iter().map(|&c| c as i64).collect()),
            PyArray1::from_vec(
                py,
                out.obstacle_collisions.iter().map(|&c| c as i64).collect(),
            ),
            matrix(py, detections, pairs, 2)?,
            PyArray1::from_vec(py, out.used_planner),
        ))
    }

    /// The latest IDC decision of agent `agent`, or `None` before it used the
    /// planner: a dict with `chosen` (float64 `(k + 1, 3)` states `x, y, theta`
    /// at each step), `controls` (`(k, 2)`), `candidates` and `guesses` (lists of
    /// `(*, 3)` arrays), `scores` (`(d,)`), `chosen_index` (int or None),
    /// `evaluations` and `nodes_expanded`.
    fn last_plan<'py>(
        &self,
        py: Python<'py>,
        agent: usize,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let sim = self.lock()?;
        let n = sim.config().n_agents;
        if agent >= n {
            return Err(PyIndexError::new_err(format!(
                "agent index {agent} outside [0, {n})"
            )));
        }
        let Some(plan) = sim.last_plan(agent) else {
            return Ok(None);
        };
        let states = |poses: &[Pose]| {
            let data: Vec<f64> = poses.iter().flat_map(|p| [p.x, p.y, p.theta]).collect();
            matrix(py, data, poses.len(), 3)
        };
        let dict = PyDict::new(py);
        dict.set_item("chosen", states(&plan.chosen)?)?;
        let controls: Vec<f64> = plan.controls.iter().flat_map(|c| [c.v, c.phi]).collect();
        dict.set_item("controls", matrix(py, controls, plan.controls.len(), 2)?)?;
        let candidates: PyResult<Vec<_>> = plan.candidates.iter().map(|c| states(c)).collect();
        dict.set_item("candidates", candidates?)?;
        let guesses: PyResult<Vec<_>> = plan.guesses.iter().map(|g| states(g)).collect();
        dict.set_item("guesses", guesses?)?;
        dict.set_item("scores", PyArray1::from_slice(py, &plan.scores))?;
        dict.set_item("chosen_index", plan.chosen_index)?;
        dict.set_item("evaluations", plan.evaluations)?;
        dict.set_item("nodes_expanded", plan.nodes_expanded)?;
        Ok(Some(dict))
    }

    /// Seconds a car starting at `(x, y, theta)` could drive with `(v, phi)`
    /// before a wall or obstacle stops it, at most `duration`: the binary
    /// collision checker of the planner, for scripted policies. `(v, phi)`
    /// must be within the car's limits and `duration` in `[0, 1e9]` s; the
    /// cost does not grow with `duration` (a free circle is checked once round).
    fn free_time(
        &self,
        x: f64,
        y: f64,
        theta: f64,
        v: f64,
        phi: f64,
        duration: f64,
    ) -> PyResult<f64> {
        let sim = self.lock()?;
        let c = sim.config();
        let finite = [x, y, theta, v, phi, duration]
            .iter()
            .all(|a| a.is_finite());
        if !finite || !(0.0..=MAX_FREE_TIME).contains(&duration) {
            return Err(PyValueError::new_err(format!(
                "free_time needs finite numbers and duration in [0, {MAX_FREE_TIME:e}] s, got ({x}, {y}, {theta}, {v}, {phi}, {duration})"
            )));
        }
        let slack_v = CONTROL_SLACK * c.v_max.max(1.0);
        let slack_phi = CONTROL_SLACK * c.phi_max.max(1.0);
        let v_ok = v >= c.v_min - slack_v && v <= c.v_max + slack_v;
        if !(v_ok && phi.abs() <= c.phi_max + slack_phi) {
            return Err(PyValueError::new_err(format!(
                "free_time: control (v = {v}, phi = {phi}) outside v in [{}, {}] m/s, phi in [-{}, {}] rad",
                c.v_min, c.v_max, c.phi_max, c.phi_max
            )));
        }
        let control = Control {
            v: v.clamp(c.v_min, c.v_max),
            phi: phi.clamp(-c.phi_max, c.phi_max),
        };
        let drive = sim
            .world()
            .drive(Pose::new(x, y, theta), control, duration, c.wheelbase);
        Ok(drive.time)
    }

    /// Every agent's observation, a fresh float32 `(n, obs_dim)` array.
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let sim = self.lock()?;
        let n = sim.config().n_agents;
        let dim = observation::obs_dim(&sim);
        matrix(py, observation::observations(&sim), n, dim)
    }

    /// The global state, a fresh float32 `(state_dim,)` array.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        Ok(PyArray1::from_vec(py, observation::state(&*self.lock()?)))
    }

    /// A picture of the current state, uint8 `(height_px, width_px, 3)`.
    fn render_rgb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let canvas = render::render(&*self.lock()?);
        PyArray1::from_vec(py, canvas.pixels).reshape([canvas.height, canvas.width, 3])
    }

    /// The episode summary so far (SPEC section 5).
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        for (name, value) in self.lock()?.metrics().summary() {
            dict.set_item(name, value)?;
        }
        Ok(dict)
    }

    /// Per-step series: time, mean uncertainty, total target strength, coverage,
    /// agent collisions so far; and per-cell time averages and variances of eta,
    /// per-target first detection times (NaN if never) and per-agent distances.
    fn time_series<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let sim = self.lock()?;
        let m = sim.metrics();
        let s = &m.series;
        let dict = PyDict::new(py);
        for (name, values) in [
            ("time", &s.time),
            ("mean_uncertainty", &s.mean_uncertainty),
            ("total_target_strength", &s.total_target_strength),
            ("coverage", &s.coverage),
            ("agent_collisions", &s.agent_collisions),
        ] {
            dict.set_item(name, PyArray1::from_slice(py, values))?;
        }
        dict.set_item(
            "cell_mean_uncertainty",
            PyArray1::from_vec(py, m.cell_means()),
        )?;
        dict.set_item(
            "cell_uncertainty_variance",
            PyArray1::from_vec(py, m.cell_variances()),
        )?;
        let first: Vec<f64> = m
            .first_detection
            .iter()
            .map(|t| t.unwrap_or(f64::NAN))
            .collect();
        dict.set_item("first_detection_time", PyArray1::from_vec(py, first))?;
        dict.set_item("distance_travelled", PyArray1::from_slice(py, &m.distance))?;
        Ok(dict)
    }

    /// Agent poses, float64 `(n, 3)`: `x, y, theta`.
    fn poses<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let sim = self.lock()?;
        let data: Vec<f64> = sim
            .poses()
            .iter()
            .flat_map(|p| [p.x, p.y, p.theta])
            .collect();
        matrix(py, data, sim.poses().len(), 3)
    }

    /// Target positions, float64 `(m, 2)`.
    fn targets<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let sim = self.lock()?;
        let data: Vec<f64> = sim.targets().iter().flat_map(|p| [p.x, p.y]).collect();
        matrix(py, data, sim.targets().len(), 2)
    }

    /// The prior map, float64 `(ny, nx)`: the probability of a target per
    /// cell (row 0 at the bottom), summing to 1; flat without hotspot clusters.
    fn prior<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let sim = self.lock()?;
        let c = sim.config();
        matrix(py, sim.prior().to_vec(), c.grid[1], c.grid[0])
    }

    /// Whether the episode has a prior that is not flat (hotspot clusters).
    fn has_prior(&self) -> PyResult<bool> {
        Ok(self.lock()?.has_prior())
    }

    /// The episode's hotspot cluster centres, float64 `(k, 2)` (`(0, 2)`
    /// without clusters).
    fn hotspots<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let sim = self.lock()?;
        let data: Vec<f64> = sim.hotspots().iter().flat_map(|p| [p.x, p.y]).collect();
        matrix(py, data, sim.hotspots().len(), 2)
    }

    /// The global uncertainty map, float64 `(ny, nx)`.
    fn global_uncertainty<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let sim = self.lock()?;
        uncertainty(py, &sim, sim.global_map())
    }

    /// Agent `agent`'s own uncertainty map `U_i`, float64 `(ny, nx)`.
    fn agent_uncertainty<'py>(
        &self,
        py: Python<'py>,
        agent: usize,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let sim = self.lock()?;
        let n = sim.config().n_agents;
        if agent >= n {
            return Err(PyIndexError::new_err(format!(
                "agent index {agent} outside [0, {n})"
            )));
        }
        uncertainty(py, &sim, sim.agent_map(agent))
    }
}

/// One step's actions copied out of their numpy array.
enum ActionValues {
    Continuous(Vec<f64>),
    Discrete(Vec<i64>),
}

impl ActionValues {
    /// `array` as the actions of `n` agents: float32 or float64 `(n, width)`,
    /// or int64 `(n,)`; which of them the mode takes, the decoder checks.
    fn read(array: &Bound<'_, PyAny>, n: usize, decoder: &ActionDecoder) -> PyResult<Self> {
        let width = decoder.mode.width();
        let shape_error = |got: &[usize]| {
            PyValueError::new_err(format!(
                "actions must have shape {}, one row per agent, got {got:?}; {}",
                match decoder.mode {
                    ActionMode::Discrete => format!("({n},)"),
                    _ => format!("({n}, {width})"),
                },
                decoder.expected()
            ))
        };
        if let Ok(a) = array.cast::<PyArray2<f32>>() {
            let a = a.try_readonly().map_err(|e| borrow_refused("actions", e))?;
            if a.shape() != [n, width] {
                return Err(shape_error(a.shape()));
            }
            return Ok(ActionValues::Continuous(
                a.as_array().iter().map(|&x| f64::from(x)).collect(),
            ));
        }
        if let Ok(a) = array.cast::<PyArray2<f64>>() {
            let a = a.try_readonly().map_err(|e| borrow_refused("actions", e))?;
            if a.shape() != [n, width] {
                return Err(shape_error(a.shape()));
            }
            return Ok(ActionValues::Continuous(
                a.as_array().iter().copied().collect(),
            ));
        }
        if let Ok(a) = array.cast::<PyArray1<i64>>() {
            let a = a.try_readonly().map_err(|e| borrow_refused("actions", e))?;
            if a.shape() != [n] {
                return Err(shape_error(a.shape()));
            }
            return Ok(ActionValues::Discrete(
                a.as_array().iter().copied().collect(),
            ));
        }
        Err(PyValueError::new_err(format!(
            "actions must be a float32 or float64 numpy array of shape (n_agents, width) in the \
             continuous modes, or an int64 array of shape (n_agents,) in discrete mode; {}",
            decoder.expected()
        )))
    }

    fn as_actions(&self) -> Actions<'_> {
        match self {
            ActionValues::Continuous(v) => Actions::Continuous(v),
            ActionValues::Discrete(v) => Actions::Discrete(v),
        }
    }
}

impl Simulator {
    pub(crate) fn wrap(inner: CoreSimulator) -> Self {
        Simulator {
            inner: Mutex::new(inner),
        }
    }

    /// The state, or [`BUSY`] when another thread is inside a call on it.
    pub(crate) fn lock(&self) -> PyResult<MutexGuard<'_, CoreSimulator>> {
        self.inner.try_lock().map_err(|e| match e {
            TryLockError::WouldBlock => PyRuntimeError::new_err(BUSY),
            // Nothing in the core panics; should it, the state may be half-stepped.
            TryLockError::Poisoned(_) => PyRuntimeError::new_err(
                "this environment was interrupted by an internal error in the middle of a call and cannot be used; build a new one",
            ),
        })
    }
}

fn uncertainty<'py>(
    py: Python<'py>,
    sim: &CoreSimulator,
    map: &coopsearch_core::uncertainty::ScanMap,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let c = sim.config();
    let t = sim.time();
    matrix(py, map.etas(t, c.tau).collect(), c.grid[1], c.grid[0])
}

/// The names of the reward terms, in the order of the columns of `step`'s
/// `terms` (and of the vector step's `terms` buffer): each is the config field
/// that weights it, and its key in the environments' infos.
#[pyfunction]
pub fn reward_terms() -> Vec<&'static str> {
    task::TERM_NAMES.to_vec()
}

/// Every part an observation may have, in order, with the rule of its shape:
/// `(name, kind, width)`, `kind` one of `"fixed"` (always `width` values),
/// `"map"` (one value per cell, shaped `(ny, nx)`), `"rows"` (rows of
/// `width`, one per neighbour slot or target) and `"vector"` (a length the
/// config sets). `rays` and `prior` are in an observation only when the
/// config asks for them (`obs_layout` lists those present).
#[pyfunction]
pub fn observation_parts() -> Vec<(&'static str, &'static str, usize)> {
    observation::OBS_PARTS
        .iter()
        .map(|&(name, rule)| {
            let (kind, width) = rule.describe();
            (name, kind, width)
        })
        .collect()
}

/// Seconds taken by `steps` core steps with uniform random controls drawn in
/// Rust (no Python in the loop); the episode restarts when it ends. With
/// `observations`, every agent's observation is also written after each step
/// into one reused buffer (as the vector env writes its output rows), and
/// the time includes those writes.
#[pyfunction]
#[pyo3(signature = (config_json, steps, seed, *, observations = false))]
pub fn bench_core(
    py: Python<'_>,
    config_json: &str,
    steps: usize,
    seed: u64,
    observations: bool,
) -> PyResult<f64> {
    let config = Config::from_json(config_json).map_err(to_py)?;
    let mut sim = CoreSimulator::new(config).map_err(to_py)?;
    py.detach(move || {
        let mut rng = stream(seed, Stream::Controls);
        sim.reset(seed)?;
        let controls: Vec<Vec<Control>> =
            (0..steps).map(|_| sim.random_controls(&mut rng)).collect();
        let rows = if observations {
            sim.config().n_agents * observation::obs_dim(&sim)
        } else {
            0
        };
        let mut buffer = vec![0f32; rows];
        let start = Instant::now();
        for (k, c) in controls.iter().enumerate() {
            if sim.is_done() {
                sim.reset(seed.wrapping_add(k as u64))?;
            }
            sim.step(c)?;
            if observations {
                observation::write_observations(&sim, &mut buffer);
            }
        }
        let seconds = start.elapsed().as_secs_f64();
        std::hint::black_box(&buffer);
        Ok(seconds)
    })
    .map_err(to_py)
}
