//! `VectorSimulator`: `num_envs` simulators stepped in one call, the
//! interpreter lock released while a thread pool works. Outputs are written
//! into numpy arrays that the caller owns (fresh or reused, its choice).

use numpy::{PyArray1, PyReadonlyArrayDyn, PyReadwriteArrayDyn};
use pyo3::exceptions::{PyIndexError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use coopsearch_core::action::ActionMode;
use coopsearch_core::vector::{episode_seed, Actions, Autoreset, StepBuffers, VectorSim};
use coopsearch_core::Config;

use crate::error::to_py;

/// `num_envs` independent environments of one config, stepped together.
#[pyclass(module = "coopsearch_env._core")]
pub struct VectorSimulator {
    inner: VectorSim,
}

const BUSY: &str =
    "this vector environment is being stepped by another thread; use one environment per thread";

fn busy<T>(_: T) -> PyErr {
    PyRuntimeError::new_err(BUSY)
}

/// A writable, C-contiguous numpy array's data.
fn slice_mut<'a, T: numpy::Element>(
    array: &'a mut PyReadwriteArrayDyn<'_, T>,
    name: &str,
) -> PyResult<&'a mut [T]> {
    array.as_slice_mut().map_err(|_| {
        PyValueError::new_err(format!(
            "the {name} buffer must be a C-contiguous numpy array"
        ))
    })
}

#[pymethods]
impl VectorSimulator {
    /// `action_mode`: `"hybrid"`, `"control"` or `"discrete"`; `autoreset_mode`:
    /// `"next_step"`, `"same_step"` or `"disabled"`; `num_threads=None`: all cores.
    #[new]
    #[pyo3(signature = (config_json, num_envs, action_mode, clip_actions, autoreset_mode, num_threads=None))]
    fn new(
        config_json: &str,
        num_envs: usize,
        action_mode: &str,
        clip_actions: bool,
        autoreset_mode: &str,
        num_threads: Option<usize>,
    ) -> PyResult<Self> {
        let mode = ActionMode::parse(action_mode).ok_or_else(|| {
            PyValueError::new_err(format!(
                "action_mode={action_mode:?} is not supported; allowed values: {}",
                ActionMode::NAMES.join(", ")
            ))
        })?;
        let autoreset = Autoreset::parse(autoreset_mode).ok_or_else(|| {
            PyValueError::new_err(format!(
                "autoreset_mode={autoreset_mode:?} is not supported; allowed values: {}",
                Autoreset::NAMES.join(", ")
            ))
        })?;
        let config = Config::from_json(config_json).map_err(to_py)?;
        VectorSim::new(config, num_envs, mode, clip_actions, autoreset, num_threads)
            .map(|inner| VectorSimulator { inner })
            .map_err(to_py)
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    #[getter]
    fn n_agents(&self) -> usize {
        self.inner.n_agents()
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }

    #[getter]
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }

    #[getter]
    fn num_threads(&self) -> usize {
        self.inner.num_threads()
    }

    #[getter]
    fn is_reset(&self) -> bool {
        self.inner.is_started()
    }

    /// Names of the episode metrics, in the column order of `step`'s `episode` buffer.
    #[getter]
    fn metric_names(&self) -> Vec<String> {
        self.inner
            .metric_names()
            .iter()
            .map(|s| s.to_string())
            .collect()
    }

    /// Resets sub-environment `i` with `seeds[i]` (uint64 `(num_envs,)`) and
    /// writes the first observations into `obs` (float32 `(num_envs, n, obs_dim)`).
    fn reset(
        slf: &Bound<'_, Self>,
        py: Python<'_>,
        seeds: PyReadonlyArrayDyn<'_, u64>,
        mut obs: PyReadwriteArrayDyn<'_, f32>,
    ) -> PyResult<()> {
        let mut this = slf.try_borrow_mut().map_err(busy)?;
        let seeds = seeds
            .as_slice()
            .map_err(|_| PyValueError::new_err("seeds must be a C-contiguous uint64 array"))?;
        let obs = slice_mut(&mut obs, "observations")?;
        let inner = &mut this.inner;
        py.detach(|| inner.reset(seeds, obs)).map_err(to_py)
    }

    /// Resets the sub-environments where the bool `(num_envs,)` `mask` is true
    /// into their next episode; writes their rows of `obs` only.
    fn reset_envs(
        slf: &Bound<'_, Self>,
        py: Python<'_>,
        mask: PyReadonlyArrayDyn<'_, bool>,
        mut obs: PyReadwriteArrayDyn<'_, f32>,
    ) -> PyResult<()> {
        let mut this = slf.try_borrow_mut().map_err(busy)?;
        let mask = mask
            .as_slice()
            .map_err(|_| PyValueError::new_err("mask must be a C-contiguous bool array"))?;
        let obs = slice_mut(&mut obs, "observations")?;
        let inner = &mut this.inner;
        py.detach(|| inner.reset_envs(mask, obs)).map_err(to_py)
    }

    /// Steps every sub-environment with `actions` (float64
    /// `(num_envs, n, width)` in the continuous modes, int64 `(num_envs, n)` in
    /// discrete mode) and writes the results into the given arrays. A rejected
    /// call writes nothing and changes no sub-environment.
    #[allow(clippy::too_many_arguments)]
    fn step(
        slf: &Bound<'_, Self>,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        mut obs: PyReadwriteArrayDyn<'_, f32>,
        mut rewards: PyReadwriteArrayDyn<'_, f32>,
        mut terminated: PyReadwriteArrayDyn<'_, bool>,
        mut truncated: PyReadwriteArrayDyn<'_, bool>,
        mut terms: PyReadwriteArrayDyn<'_, f32>,
        mut agent_collisions: PyReadwriteArrayDyn<'_, i32>,
        mut obstacle_collisions: PyReadwriteArrayDyn<'_, i32>,
        mut detections: PyReadwriteArrayDyn<'_, i32>,
        mut used_planner: PyReadwriteArrayDyn<'_, bool>,
        mut finished: PyReadwriteArrayDyn<'_, bool>,
        mut was_reset: PyReadwriteArrayDyn<'_, bool>,
        mut final_obs: PyReadwriteArrayDyn<'_, f32>,
        mut episode: PyReadwriteArrayDyn<'_, f64>,
    ) -> PyResult<()> {
        let mut this = slf.try_borrow_mut().map_err(busy)?;
        let continuous: Option<PyReadonlyArrayDyn<'_, f64>> = actions.extract().ok();
        let discrete: Option<PyReadonlyArrayDyn<'_, i64>> = if continuous.is_none() {
            actions.extract().ok()
        } else {
            None
        };
        let contiguous =
            || PyValueError::new_err("actions must be a C-contiguous float64 or int64 array");
        let actions = match (&continuous, &discrete) {
            (Some(a), _) => Actions::Continuous(a.as_slice().map_err(|_| contiguous())?),
            (None, Some(a)) => Actions::Discrete(a.as_slice().map_err(|_| contiguous())?),
            (None, None) => return Err(contiguous()),
        };
        let buffers = StepBuffers {
            obs: slice_mut(&mut obs, "observations")?,
            rewards: slice_mut(&mut rewards, "rewards")?,
            terminated: slice_mut(&mut terminated, "terminations")?,
            truncated: slice_mut(&mut truncated, "truncations")?,
            terms: slice_mut(&mut terms, "reward terms")?,
            agent_collisions: slice_mut(&mut agent_collisions, "agent collisions")?,
            obstacle_collisions: slice_mut(&mut obstacle_collisions, "obstacle collisions")?,
            detections: slice_mut(&mut detections, "detections")?,
            used_planner: slice_mut(&mut used_planner, "used_planner")?,
            finished: slice_mut(&mut finished, "finished")?,
            was_reset: slice_mut(&mut was_reset, "was_reset")?,
            final_obs: slice_mut(&mut final_obs, "final observations")?,
            episode: slice_mut(&mut episode, "episode metrics")?,
        };
        let inner = &mut this.inner;
        py.detach(|| inner.step(actions, buffers)).map_err(to_py)
    }

    /// Writes every sub-environment's global state into `out` (float32 `(num_envs, state_dim)`).
    fn states(&self, mut out: PyReadwriteArrayDyn<'_, f32>) -> PyResult<()> {
        let out = slice_mut(&mut out, "states")?;
        self.inner.write_states(out).map_err(to_py)
    }

    /// Sub-environment `index`'s whole state as bytes (`Simulator.from_bytes` reads it).
    fn env_bytes<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyBytes>> {
        let env = self.env(index)?;
        Ok(PyBytes::new(py, &env.to_bytes()))
    }

    /// Sub-environment `index`'s episode metrics so far.
    fn env_metrics<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        for (name, value) in self.env(index)?.metrics().summary() {
            dict.set_item(name, value)?;
        }
        Ok(dict)
    }

    /// Episodes each sub-environment began since the last `reset`, uint64 `(num_envs,)`.
    fn episode_indices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        let counts = (0..self.inner.num_envs())
            .map(|i| self.inner.episode_index(i).unwrap_or(0))
            .collect();
        PyArray1::from_vec(py, counts)
    }

    /// The seed of episode `episode` of a sub-environment first seeded `first`.
    #[staticmethod]
    fn episode_seed(first: u64, episode: u64) -> u64 {
        episode_seed(first, episode)
    }
}

impl VectorSimulator {
    fn env(&self, index: usize) -> PyResult<&coopsearch_core::Simulator> {
        let n = self.inner.num_envs();
        self.inner.env(index).ok_or_else(|| {
            PyIndexError::new_err(format!("sub-environment {index} outside [0, {n})"))
        })
    }
}
