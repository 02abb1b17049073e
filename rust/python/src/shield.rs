//! `Shield`: the core's safety filter of continuous actions
//! (`coopsearch_core::controllers::Shield`), applied to the actions a learned
//! policy chose for the agents of a `Simulator` or of every sub-environment
//! of a `VectorSimulator`.

use std::sync::Mutex;

use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use coopsearch_core::controllers::Shield as CoreShield;

use crate::error::to_py;
use crate::simulator::Simulator;
use crate::vector::VectorSimulator;

/// The filter of one environment (of each of its sub-environments), which
/// builds the episode's obstacles into a checker once per episode: use one
/// `Shield` per environment.
#[pyclass(module = "coopsearch_env._core", frozen)]
pub struct Shield {
    shields: Mutex<Vec<CoreShield>>,
}

/// `actions` as a C-contiguous float32 array of `shape`, copied.
fn rows(actions: &Bound<'_, PyAny>, shape: &[usize]) -> PyResult<Vec<f32>> {
    let array: PyReadonlyArrayDyn<'_, f32> = actions.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "the shield takes the actions as a float32 numpy array of shape {shape:?}"
        ))
    })?;
    if array.shape() != shape || !array.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "the shield takes the actions as a C-contiguous float32 array of shape {shape:?}, \
             got shape {:?}",
            array.shape()
        )));
    }
    Ok(array.as_slice()?.to_vec())
}

#[pymethods]
impl Shield {
    #[new]
    fn new() -> Self {
        Shield {
            shields: Mutex::new(Vec::new()),
        }
    }

    /// The actions `(len(agents), width)` of agents `agents` of `sim`,
    /// filtered: a row whose control is unsafe gets the nearest safe one.
    fn filter<'py>(
        &self,
        py: Python<'py>,
        sim: &Simulator,
        actions: &Bound<'py, PyAny>,
        agents: Vec<usize>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let inner = sim.lock()?;
        let width = inner.config().action_mode.width();
        let mut data = rows(actions, &[agents.len(), width])?;
        let mut shields = self.lock()?;
        if shields.is_empty() {
            shields.push(CoreShield::new(inner.config()));
        }
        shields[0]
            .filter(&inner, &agents, &mut data)
            .map_err(to_py)?;
        numpy::PyArray1::from_vec(py, data).reshape(vec![agents.len(), width])
    }

    /// The actions `(num_envs, n_agents, width)` of every agent of `vector`,
    /// filtered sub-environment by sub-environment.
    fn filter_vector<'py>(
        &self,
        py: Python<'py>,
        vector: &VectorSimulator,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let inner = vector.lock()?;
        let (num_envs, n) = (inner.num_envs(), inner.n_agents());
        let first = inner.env(0).ok_or_else(|| {
            PyRuntimeError::new_err("the vector environment has no sub-environments")
        })?;
        let width = first.config().action_mode.width();
        let mut data = rows(actions, &[num_envs, n, width])?;
        let mut shields = self.lock()?;
        while shields.len() < num_envs {
            shields.push(CoreShield::new(first.config()));
        }
        let agents: Vec<usize> = (0..n).collect();
        for (i, chunk) in data.chunks_exact_mut(n * width).enumerate() {
            let sim = inner
                .env(i)
                .ok_or_else(|| PyRuntimeError::new_err(format!("no sub-environment {i}")))?;
            shields[i].filter(sim, &agents, chunk).map_err(to_py)?;
        }
        numpy::PyArray1::from_vec(py, data).reshape(vec![num_envs, n, width])
    }
}

impl Shield {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Vec<CoreShield>>> {
        self.shields
            .try_lock()
            .map_err(|_| PyRuntimeError::new_err("this shield is in use by another thread"))
    }
}
