//! `ScriptedController`: the core's scripted controllers (random search,
//! lawnmower, greedy) for the policies of `coopsearch_env.policies`, which
//! drive them with the agents' observations.

use std::sync::{Mutex, MutexGuard, TryLockError};

use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyTuple};

use coopsearch_core::action::ActionMode;
use coopsearch_core::controllers::{
    obs_dim, Action, Codec, Controller, Greedy, GreedySettings, Lawnmower, LawnmowerSettings,
    Orientation, OwnView, RandomSearch, RandomSearchSettings, Scripted,
};
use coopsearch_core::dynamics::Control;
use coopsearch_core::Config;

use crate::error::{borrow_refused, to_py};

/// The error of a call that meets another thread's call on the same controller.
const BUSY: &str = "this policy is being called by another thread; use one policy per thread";

/// What `__reduce__` gives pickle: the class, `(kind, args)` and the state.
type Reduced<'py> = (
    Bound<'py, PyAny>,
    (&'static str, Bound<'py, PyTuple>),
    Bound<'py, PyBytes>,
);

/// The arguments of one of the constructors, kept for pickling.
#[derive(Debug, Clone)]
enum Recipe {
    RandomSearch {
        config_json: String,
        n_agents: usize,
        hold_steps: (usize, usize),
        collision_aware: bool,
        attempts: usize,
        lookahead: Option<f64>,
        choices: usize,
        seed: u64,
    },
    Lawnmower {
        config_json: String,
        orientation: String,
        lane_spacing: Option<f64>,
        lookahead: Option<f64>,
        end_margin: Option<f64>,
    },
    Greedy {
        config_json: String,
        horizon: usize,
        samples_per_step: usize,
    },
}

/// A scripted controller of every agent of one config, deciding from the
/// agents' own observations (their own pose and map). Built by
/// `random_search`, `lawnmower` or `greedy`; stepped by `actions`.
#[pyclass(module = "coopsearch_env._core", frozen)]
pub struct ScriptedController {
    inner: Mutex<Scripted>,
    recipe: Recipe,
    config: Config,
    mode: ActionMode,
    /// Whether `actions` reads the observations.
    reads_observations: bool,
}

fn parse_config(config_json: &str) -> PyResult<Config> {
    Config::from_json(config_json).map_err(to_py)
}

/// The rows of a `(k, 2)` array, or an error naming `what` and its shape.
fn pairs<'py, T: numpy::Element + Copy>(
    array: &PyReadonlyArray2<'py, T>,
    what: &str,
) -> PyResult<Vec<[T; 2]>> {
    let shape = array.shape();
    if shape[1] != 2 {
        return Err(PyValueError::new_err(format!(
            "{what} must have shape (k, 2), got {shape:?}"
        )));
    }
    let view = array.as_array();
    Ok(view.rows().into_iter().map(|r| [r[0], r[1]]).collect())
}

/// The env's map between physical controls and control-mode actions for one
/// config's car (the scripted controllers' [`Codec`]), parsed once: what a
/// policy that acts outside the core (the learned ones, the imitation of IDC)
/// needs to encode controls or to find the nearest primitive.
#[pyclass(module = "coopsearch_env._core", frozen)]
pub struct ControlCodec {
    codec: Codec,
}

#[pymethods]
impl ControlCodec {
    #[new]
    fn new(config_json: &str) -> PyResult<Self> {
        Ok(ControlCodec {
            codec: Codec::new(ActionMode::Control, &parse_config(config_json)?),
        })
    }

    /// The control-mode actions (`(k, 2)` float32 in `[-1, 1]`) nearest the
    /// physical `controls` (`(k, 2)`: speed in m/s, steering in rad): the
    /// inverse of the env's own map from actions to controls, clipped to
    /// `[-1, 1]` (NaN maps to 0), as the scripted controllers encode theirs.
    fn encode<'py>(
        &self,
        py: Python<'py>,
        controls: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let rows = pairs(&controls, "controls")?;
        let flat: Vec<f32> = rows
            .iter()
            .flat_map(
                |&[v, phi]| match self.codec.encode(Control { v, phi }).action {
                    Action::Continuous(a) => a,
                    Action::Discrete(_) => {
                        unreachable!("a control-mode codec encodes continuously")
                    }
                },
            )
            .collect();
        PyArray1::from_vec(py, flat).reshape([rows.len(), 2])
    }

    /// For control-mode `actions` (`(k, 2)` float32, finite), the index of the
    /// control primitive nearest the control each one drives (in speed /
    /// `v_max` and steering / `phi_max`, the first on ties): how a
    /// control-mode policy acts in `"discrete"` mode.
    fn nearest_primitives<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let rows = pairs(&actions, "actions")?;
        if let Some(k) = rows.iter().position(|r| !r.iter().all(|a| a.is_finite())) {
            return Err(PyValueError::new_err(format!(
                "actions[{k}] = {:?} is not finite; a control-mode action is two numbers in \
                 [-1, 1]",
                rows[k]
            )));
        }
        let codec = &self.codec;
        let nearest: Vec<i64> = rows
            .iter()
            .map(|&a| codec.nearest_primitive(codec.decode(Action::Continuous(a))) as i64)
            .collect();
        Ok(PyArray1::from_vec(py, nearest))
    }
}

impl ScriptedController {
    fn build(recipe: Recipe) -> PyResult<Self> {
        let (controller, config, mode, reads) = match &recipe {
            Recipe::RandomSearch {
                config_json,
                n_agents,
                hold_steps,
                collision_aware,
                attempts,
                lookahead,
                choices,
                seed,
            } => {
                let config = parse_config(config_json)?;
                let mode = config.action_mode;
                if config.n_agents != *n_agents {
                    return Err(PyValueError::new_err(format!(
                        "n_agents={n_agents} does not match the config's n_agents = {}",
                        config.n_agents
                    )));
                }
                let settings = RandomSearchSettings {
                    hold_steps: [hold_steps.0, hold_steps.1],
                    collision_aware: *collision_aware,
                    attempts: *attempts,
                    lookahead: *lookahead,
                    choices: *choices,
                };
                let search = RandomSearch::new(&config, mode, settings, *seed).map_err(to_py)?;
                (
                    Scripted::RandomSearch(search),
                    config,
                    mode,
                    *collision_aware,
                )
            }
            Recipe::Lawnmower {
                config_json,
                orientation,
                lane_spacing,
                lookahead,
                end_margin,
            } => {
                let config = parse_config(config_json)?;
                let mode = config.action_mode;
                let orientation = Orientation::parse(orientation).ok_or_else(|| {
                    PyValueError::new_err(format!(
                        "orientation={orientation:?}; allowed values: {}",
                        Orientation::NAMES.map(|n| format!("'{n}'")).join(", ")
                    ))
                })?;
                let settings = LawnmowerSettings {
                    orientation,
                    lane_spacing: *lane_spacing,
                    lookahead: *lookahead,
                    end_margin: *end_margin,
                };
                let mower = Lawnmower::new(&config, mode, settings).map_err(to_py)?;
                (Scripted::Lawnmower(mower), config, mode, true)
            }
            Recipe::Greedy {
                config_json,
                horizon,
                samples_per_step,
            } => {
                let config = parse_config(config_json)?;
                let mode = config.action_mode;
                let settings = GreedySettings {
                    horizon: *horizon,
                    samples_per_step: *samples_per_step,
                };
                let greedy = Greedy::new(&config, mode, settings).map_err(to_py)?;
                (Scripted::Greedy(greedy), config, mode, true)
            }
        };
        Ok(ScriptedController {
            inner: Mutex::new(controller),
            recipe,
            config,
            mode,
            reads_observations: reads,
        })
    }

    fn lock(&self) -> PyResult<MutexGuard<'_, Scripted>> {
        self.inner.try_lock().map_err(|e| match e {
            TryLockError::WouldBlock => PyRuntimeError::new_err(BUSY),
            TryLockError::Poisoned(_) => PyRuntimeError::new_err(
                "this policy was interrupted by an internal error in the middle of a call and cannot be used; build a new one",
            ),
        })
    }

    fn recipe_args<'py>(&self, py: Python<'py>) -> PyResult<(&'static str, Bound<'py, PyTuple>)> {
        Ok(match self.recipe.clone() {
            Recipe::RandomSearch {
                config_json,
                n_agents,
                hold_steps,
                collision_aware,
                attempts,
                lookahead,
                choices,
                seed,
            } => (
                "random",
                (
                    config_json,
                    n_agents,
                    hold_steps,
                    collision_aware,
                    attempts,
                    lookahead,
                    choices,
                    seed,
                )
                    .into_pyobject(py)?,
            ),
            Recipe::Lawnmower {
                config_json,
                orientation,
                lane_spacing,
                lookahead,
                end_margin,
            } => (
                "lawnmower",
                (
                    config_json,
                    orientation,
                    lane_spacing,
                    lookahead,
                    end_margin,
                )
                    .into_pyobject(py)?,
            ),
            Recipe::Greedy {
                config_json,
                horizon,
                samples_per_step,
            } => (
                "greedy",
                (config_json, horizon, samples_per_step).into_pyobject(py)?,
            ),
        })
    }
}

#[pymethods]
impl ScriptedController {
    /// Rebuilds a controller from `kind` (`"random"`, `"lawnmower"`,
    /// `"greedy"`) and the arguments of that constructor (what pickling uses).
    #[new]
    fn new(kind: &str, args: &Bound<'_, PyTuple>) -> PyResult<Self> {
        let recipe = match kind {
            "random" => {
                let (
                    config_json,
                    n_agents,
                    hold_steps,
                    collision_aware,
                    attempts,
                    lookahead,
                    choices,
                    seed,
                ) = args.extract()?;
                Recipe::RandomSearch {
                    config_json,
                    n_agents,
                    hold_steps,
                    collision_aware,
                    attempts,
                    lookahead,
                    choices,
                    seed,
                }
            }
            "lawnmower" => {
                let (config_json, orientation, lane_spacing, lookahead, end_margin) =
                    args.extract()?;
                Recipe::Lawnmower {
                    config_json,
                    orientation,
                    lane_spacing,
                    lookahead,
                    end_margin,
                }
            }
            "greedy" => {
                let (config_json, horizon, samples_per_step) = args.extract()?;
                Recipe::Greedy {
                    config_json,
                    horizon,
                    samples_per_step,
                }
            }
            other => {
                return Err(PyValueError::new_err(format!(
                    "unknown controller kind {other:?}; allowed values: 'random', 'lawnmower', 'greedy'"
                )))
            }
        };
        ScriptedController::build(recipe)
    }

    /// Random search (see `coopsearch_env.policies.RandomSearchPolicy`) of
    /// `n_agents` agents (the config's), acting in the config's `action_mode`.
    /// Only `collision_aware` checks read the rest of `config_json` (the
    /// env's core config). `choices`: discrete draws are uniform over the
    /// first `choices` primitives. `lookahead` in m, `None` for twice the
    /// turning radius.
    #[staticmethod]
    #[pyo3(signature = (config_json, n_agents, hold_steps, collision_aware, attempts, lookahead, choices, seed))]
    #[allow(clippy::too_many_arguments)]
    fn random_search(
        config_json: String,
        n_agents: usize,
        hold_steps: (usize, usize),
        collision_aware: bool,
        attempts: usize,
        lookahead: Option<f64>,
        choices: usize,
        seed: u64,
    ) -> PyResult<Self> {
        ScriptedController::build(Recipe::RandomSearch {
            config_json,
            n_agents,
            hold_steps,
            collision_aware,
            attempts,
            lookahead,
            choices,
            seed,
        })
    }

    /// Lawnmower strips (see `coopsearch_env.classical.LawnmowerPolicy`) in
    /// the config's `action_mode`; `None` parameters take their defaults.
    #[staticmethod]
    fn lawnmower(
        config_json: String,
        orientation: String,
        lane_spacing: Option<f64>,
        lookahead: Option<f64>,
        end_margin: Option<f64>,
    ) -> PyResult<Self> {
        ScriptedController::build(Recipe::Lawnmower {
            config_json,
            orientation,
            lane_spacing,
            lookahead,
            end_margin,
        })
    }

    /// The greedy look-ahead (see `coopsearch_env.classical.GreedyPolicy`) in
    /// the config's `action_mode`.
    #[staticmethod]
    fn greedy(config_json: String, horizon: usize, samples_per_step: usize) -> PyResult<Self> {
        ScriptedController::build(Recipe::Greedy {
            config_json,
            horizon,
            samples_per_step,
        })
    }

    /// `"random"`, `"lawnmower"` or `"greedy"`.
    #[getter]
    fn kind(&self) -> PyResult<&'static str> {
        Ok(self.lock()?.name())
    }

    #[getter]
    fn n_agents(&self) -> PyResult<usize> {
        Ok(self.lock()?.n_agents())
    }

    #[getter]
    fn action_mode(&self) -> &'static str {
        match self.mode {
            ActionMode::Hybrid => "hybrid",
            ActionMode::Control => "control",
            ActionMode::Discrete => "discrete",
        }
    }

    /// Length of the observation rows `actions` reads (0 when it reads none).
    #[getter]
    fn obs_dim(&self) -> usize {
        if self.reads_observations {
            obs_dim(&self.config)
        } else {
            0
        }
    }

    /// The parameters in use, defaults resolved.
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        match &*self.lock()? {
            Scripted::RandomSearch(s) => {
                let settings = s.settings();
                dict.set_item(
                    "hold_steps",
                    (settings.hold_steps[0], settings.hold_steps[1]),
                )?;
                dict.set_item("collision_aware", settings.collision_aware)?;
                dict.set_item("attempts", settings.attempts)?;
                dict.set_item("lookahead", s.lookahead())?;
                dict.set_item("choices", settings.choices)?;
            }
            Scripted::Lawnmower(m) => {
                dict.set_item("orientation", m.orientation().name())?;
                dict.set_item("lookahead", m.lookahead())?;
            }
            Scripted::Greedy(g) => {
                let settings = g.settings();
                dict.set_item("horizon", settings.horizon)?;
                dict.set_item("samples_per_step", settings.samples_per_step)?;
            }
        }
        Ok(dict)
    }

    /// The episode's prior map (float64 `(ny, nx)`, the probability of a
    /// target per cell, as `Simulator.prior()` gives it), or `None` for no
    /// prior. Only the greedy controller uses it (it weights each cell's
    /// `eta` by `p * nx * ny`); the others ignore it. A wrong shape raises
    /// and changes nothing.
    #[pyo3(signature = (prior=None))]
    fn set_prior<'py>(&self, prior: Option<&Bound<'py, PyAny>>) -> PyResult<()> {
        let [nx, ny] = self.config.grid;
        let values: Option<Vec<f64>> = match prior {
            None => None,
            Some(p) => {
                let wrong = || {
                    PyValueError::new_err(format!(
                        "prior must be None or a float64 numpy array of shape ({ny}, {nx}) (the config's grid)"
                    ))
                };
                let array = p.cast::<PyArray2<f64>>().map_err(|_| wrong())?;
                let array = array
                    .try_readonly()
                    .map_err(|e| borrow_refused("prior", e))?;
                if array.shape() != [ny, nx] {
                    return Err(wrong());
                }
                Some(array.as_array().iter().copied().collect())
            }
        };
        self.lock()?.set_prior(values.as_deref());
        Ok(())
    }

    /// A new episode: with `seed`, the random streams of that seed; without,
    /// the streams go on where they are.
    #[pyo3(signature = (seed=None))]
    fn reset(&self, seed: Option<u64>) -> PyResult<()> {
        let mut controller = self.lock()?;
        match seed {
            Some(seed) => controller.reset(seed),
            None => controller.restart(),
        }
        Ok(())
    }

    /// Makes the collision checks use the episode's obstacles, as JSON in the
    /// config's format (`Simulator.obstacles_json()`): they differ from the
    /// config's with `clutter_count`. The same obstacles change nothing; bad
    /// JSON raises and changes nothing.
    fn set_obstacles(&self, obstacles_json: &str) -> PyResult<()> {
        let obstacles =
            coopsearch_core::layout::obstacles_from_json(obstacles_json).map_err(to_py)?;
        self.lock()?.set_obstacles(&obstacles);
        Ok(())
    }

    /// The actions of agents `agents` (int64 indices) this step, each from its
    /// row of `observations` (float32 `(len(agents), obs_dim)`; `None` when
    /// the controller reads none): float32 `(k, 3)` in hybrid mode (the third
    /// entry -1: never the planner), `(k, 2)` in control mode, int64 `(k,)`
    /// in discrete mode. Bad input raises and changes nothing.
    #[pyo3(signature = (agents, observations=None))]
    fn actions<'py>(
        &self,
        py: Python<'py>,
        agents: &Bound<'py, PyAny>,
        observations: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let agents: PyReadonlyArray1<'py, i64> = agents
            .cast::<PyArray1<i64>>()
            .map_err(|_| {
                PyValueError::new_err("agents must be an int64 numpy array of shape (k,)")
            })?
            .try_readonly()
            .map_err(|e| borrow_refused("agents", e))?;
        let dim = obs_dim(&self.config);
        let observations: Option<PyReadonlyArray2<'py, f32>> = observations
            .map(|o| {
                o.cast::<PyArray2<f32>>()
                    .map_err(|_| {
                        PyValueError::new_err(format!(
                            "observations must be a float32 numpy array of shape (k, {dim})"
                        ))
                    })?
                    .try_readonly()
                    .map_err(|e| borrow_refused("observations", e))
            })
            .transpose()?;
        let mut controller = self.lock()?;
        let n = controller.n_agents();
        let agents: Vec<usize> = agents
            .as_array()
            .iter()
            .map(|&a| {
                usize::try_from(a).ok().filter(|&a| a < n).ok_or_else(|| {
                    PyValueError::new_err(format!("agent index {a} outside [0, {n})"))
                })
            })
            .collect::<PyResult<_>>()?;
        let rows = match (&observations, self.reads_observations) {
            (Some(obs), true) => {
                if obs.shape() != [agents.len(), dim] {
                    return Err(PyValueError::new_err(format!(
                        "observations must have shape ({}, {dim}) (one observation per agent), got {:?}",
                        agents.len(),
                        obs.shape()
                    )));
                }
                Some(obs.as_array())
            }
            (None, true) => {
                return Err(PyValueError::new_err(format!(
                    "this controller reads the agents' observations: pass a float32 array of shape ({}, {dim})",
                    agents.len()
                )))
            }
            (_, false) => None,
        };
        let mut commands = Vec::with_capacity(agents.len());
        let mut row = Vec::new();
        for (k, &agent) in agents.iter().enumerate() {
            let view = match &rows {
                Some(rows) => {
                    row.clear();
                    row.extend(rows.row(k).iter().copied());
                    OwnView::from_observation(&row, &self.config).map_err(to_py)?
                }
                None => OwnView {
                    pose: coopsearch_core::Pose::new(0.0, 0.0, 0.0),
                    eta: &[],
                },
            };
            // Cannot fail: indices and rows were checked above.
            commands.push(controller.command(agent, &view).map_err(to_py)?);
        }
        drop(controller);
        match self.mode {
            ActionMode::Discrete => {
                let index: Vec<i64> = commands
                    .iter()
                    .map(|c| match c.action {
                        Action::Discrete(k) => k as i64,
                        Action::Continuous(_) => 0,
                    })
                    .collect();
                Ok(PyArray1::from_vec(py, index).into_any())
            }
            ActionMode::Control | ActionMode::Hybrid => {
                let width = self.mode.width();
                let mut data = Vec::with_capacity(commands.len() * width);
                for c in &commands {
                    let [speed, steer] = match c.action {
                        Action::Continuous(a) => a,
                        Action::Discrete(_) => [-1.0, 0.0],
                    };
                    data.extend_from_slice(&[speed, steer, -1.0][..width]);
                }
                Ok(PyArray1::from_vec(py, data)
                    .reshape([commands.len(), width])?
                    .into_any())
            }
        }
    }

    /// Pickles as the constructor's arguments and the controller's state.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py>> {
        let this = slf.get();
        let (kind, args) = this.recipe_args(slf.py())?;
        let state = PyBytes::new(slf.py(), &this.lock()?.state_bytes());
        Ok((slf.get_type().into_any(), (kind, args), state))
    }

    /// Loads the state `__reduce__` saved (untrusted bytes are checked; bad
    /// ones raise and change nothing).
    fn __setstate__(&self, state: &[u8]) -> PyResult<()> {
        self.lock()?.load_state(state).map_err(to_py)
    }
}
