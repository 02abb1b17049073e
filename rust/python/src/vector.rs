//! `VectorSimulator`: `num_envs` simulators stepped in one call, the
//! interpreter lock released while a thread pool works. Outputs are written
//! into numpy arrays that the caller owns (fresh or reused, its choice).
//!
//! Every array argument is borrowed with rust-numpy's fallible borrows: a
//! read-only output, or one array passed for two arguments, is a `ValueError`
//! naming the arguments, never a panic.

use std::sync::{Mutex, MutexGuard, TryLockError};

use numpy::{
    BorrowError, Element, PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn,
    PyReadwriteArrayDyn, PyUntypedArray,
};
use pyo3::exceptions::{PyIndexError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyTuple};

use coopsearch_core::action::ActionDecoder;
use coopsearch_core::observation;
use coopsearch_core::vector::{
    episode_seed, Actions, Autoreset, BufferData, BufferSizes, Dtype, Fill, StepBuffer,
    StepBuffers, VectorSim, STEP_BUFFERS,
};
use coopsearch_core::Config;

use crate::error::to_py;

/// `num_envs` independent environments of one config, stepped together. The
/// state sits behind a mutex (the class is frozen, so pyo3 keeps no borrow
/// flag): any call made while another thread is inside one (a step releases
/// the interpreter lock) gets [`BUSY`]; the sizes fixed at construction are
/// plain fields, readable at any time.
#[pyclass(module = "coopsearch_env._core", frozen)]
pub struct VectorSimulator {
    inner: Mutex<VectorSim>,
    num_envs: usize,
    n_agents: usize,
    obs_dim: usize,
    state_dim: usize,
    num_threads: usize,
    metric_names: Vec<String>,
    /// One agent's action space as the core's decoder reads it.
    action_space_spec: (&'static str, usize),
}

/// One step buffer as `step_buffers` describes it: `(name, dtype, shape, fill)`.
type BufferLayout = (&'static str, &'static str, Vec<usize>, Option<f64>);

/// `(low, high)` float32 arrays.
type Bounds<'py> = (Bound<'py, PyArray1<f32>>, Bound<'py, PyArray1<f32>>);

/// The error of a call that meets another thread's call on the same vector simulator.
pub const BUSY: &str =
    "this vector environment is being stepped by another thread; use one environment per thread";

/// The array arguments of one call borrowed so far, so that an array given
/// twice is refused naming both arguments.
struct Borrows<'py> {
    py: Python<'py>,
    taken: Vec<(&'static str, Bound<'py, PyUntypedArray>)>,
}

impl<'py> Borrows<'py> {
    fn new(py: Python<'py>) -> Self {
        Borrows {
            py,
            taken: Vec::new(),
        }
    }

    /// `array` (argument `name`) borrowed for reading.
    fn read<T: Element>(
        &mut self,
        name: &'static str,
        array: &Bound<'py, PyArrayDyn<T>>,
    ) -> PyResult<PyReadonlyArrayDyn<'py, T>> {
        let borrowed = array
            .try_readonly()
            .map_err(|e| self.refusal(name, array.as_untyped(), e))?;
        self.taken.push((name, array.as_untyped().clone()));
        Ok(borrowed)
    }

    /// `array` (argument `name`) borrowed for writing.
    fn write<T: Element>(
        &mut self,
        name: &'static str,
        array: &Bound<'py, PyArrayDyn<T>>,
    ) -> PyResult<PyReadwriteArrayDyn<'py, T>> {
        let borrowed = array
            .try_readwrite()
            .map_err(|e| self.refusal(name, array.as_untyped(), e))?;
        self.taken.push((name, array.as_untyped().clone()));
        Ok(borrowed)
    }

    /// Why `array` cannot be borrowed, naming the earlier argument it repeats.
    fn refusal(&self, name: &str, array: &Bound<'py, PyUntypedArray>, err: BorrowError) -> PyErr {
        if let BorrowError::NotWriteable = err {
            return PyValueError::new_err(format!(
                "{name}: the array is read-only; pass a writable array (this call writes into it)"
            ));
        }
        for (other, earlier) in &self.taken {
            if earlier.is(array) {
                return PyValueError::new_err(format!(
                    "{other} and {name} are the same array; pass a separate array for each"
                ));
            }
            if self.may_share_memory(earlier, array) {
                return PyValueError::new_err(format!(
                    "{other} and {name} share memory (views of one buffer); pass separate arrays"
                ));
            }
        }
        PyValueError::new_err(format!(
            "{name}: the array is in use by a call on another thread; pass an array that no \
             running call reads or writes"
        ))
    }

    fn may_share_memory(
        &self,
        a: &Bound<'py, PyUntypedArray>,
        b: &Bound<'py, PyUntypedArray>,
    ) -> bool {
        // numpy's bounds test, as conservative as rust-numpy's own borrow check
        self.py
            .import("numpy")
            .and_then(|np| np.call_method1("may_share_memory", (a, b)))
            .and_then(|r| r.is_truthy())
            .unwrap_or(false)
    }
}

/// `autoreset_mode` by name, or a `ValueError` listing the names.
fn parse_autoreset(autoreset_mode: &str) -> PyResult<Autoreset> {
    Autoreset::parse(autoreset_mode).ok_or_else(|| {
        PyValueError::new_err(format!(
            "autoreset_mode={autoreset_mode:?} is not supported; allowed values: {}",
            Autoreset::NAMES.join(", ")
        ))
    })
}

/// One output array of `step`, borrowed for writing as its description's type.
enum Held<'py> {
    Float32(PyReadwriteArrayDyn<'py, f32>),
    Float64(PyReadwriteArrayDyn<'py, f64>),
    Int32(PyReadwriteArrayDyn<'py, i32>),
    Bool(PyReadwriteArrayDyn<'py, bool>),
}

impl<'py> Held<'py> {
    /// `array` borrowed as the buffer `spec`; a `ValueError` naming it when it
    /// is not a numpy array of its type.
    fn borrow(
        borrows: &mut Borrows<'py>,
        spec: &'static StepBuffer,
        array: &Bound<'py, PyAny>,
    ) -> PyResult<Self> {
        fn typed<'a, 'py, T: Element>(
            array: &'a Bound<'py, PyAny>,
            spec: &StepBuffer,
        ) -> PyResult<&'a Bound<'py, PyArrayDyn<T>>> {
            array.cast::<PyArrayDyn<T>>().map_err(|_| {
                let got = match array.cast::<PyUntypedArray>() {
                    Ok(a) => a
                        .getattr("dtype")
                        .and_then(|d| d.str())
                        .map(|s| s.to_string()),
                    Err(_) => array.get_type().name().map(|s| s.to_string()),
                }
                .unwrap_or_else(|_| "another type".to_string());
                PyValueError::new_err(format!(
                    "{}: the array must be a numpy array of {}, got {got}",
                    spec.name,
                    spec.dtype.name()
                ))
            })
        }
        let name = spec.name;
        Ok(match spec.dtype {
            Dtype::Float32 => Held::Float32(borrows.write(name, typed(array, spec)?)?),
            Dtype::Float64 => Held::Float64(borrows.write(name, typed(array, spec)?)?),
            Dtype::Int32 => Held::Int32(borrows.write(name, typed(array, spec)?)?),
            Dtype::Bool => Held::Bool(borrows.write(name, typed(array, spec)?)?),
        })
    }

    /// The array's data (argument `name`).
    fn data(&mut self, name: &str) -> PyResult<BufferData<'_>> {
        Ok(match self {
            Held::Float32(a) => BufferData::Float32(slice_mut(a, name)?),
            Held::Float64(a) => BufferData::Float64(slice_mut(a, name)?),
            Held::Int32(a) => BufferData::Int32(slice_mut(a, name)?),
            Held::Bool(a) => BufferData::Bool(slice_mut(a, name)?),
        })
    }
}

/// A C-contiguous numpy array's data, for writing.
fn slice_mut<'a, T: Element>(
    array: &'a mut PyReadwriteArrayDyn<'_, T>,
    name: &str,
) -> PyResult<&'a mut [T]> {
    array.as_slice_mut().map_err(|_| {
        PyValueError::new_err(format!(
            "{name}: the array must be C-contiguous (numpy.ascontiguousarray makes one)"
        ))
    })
}

/// A C-contiguous numpy array's data, for reading.
fn slice<'a, T: Element>(array: &'a PyReadonlyArrayDyn<'_, T>, name: &str) -> PyResult<&'a [T]> {
    array.as_slice().map_err(|_| {
        PyValueError::new_err(format!(
            "{name}: the array must be C-contiguous (numpy.ascontiguousarray makes one)"
        ))
    })
}

#[pymethods]
impl VectorSimulator {
    /// Actions are read as the config's `action_mode` and `clip_actions` say;
    /// `autoreset_mode`: `"next_step"`, `"same_step"` or `"disabled"`;
    /// `num_threads=None`: all cores.
    /// `extra_bytes_per_env`: memory the caller will allocate per sub-environment
    /// (its buffers), counted with the core's own when checking, before anything
    /// is allocated, that `num_envs` sub-environments fit in the available memory
    /// (`MemoryError` if not).
    #[new]
    #[pyo3(signature = (config_json, num_envs, autoreset_mode, num_threads=None, extra_bytes_per_env=0))]
    fn new(
        py: Python<'_>,
        config_json: &str,
        num_envs: usize,
        autoreset_mode: &str,
        num_threads: Option<usize>,
        extra_bytes_per_env: usize,
    ) -> PyResult<Self> {
        let autoreset = parse_autoreset(autoreset_mode)?;
        let config = Config::from_json(config_json).map_err(to_py)?;
        let inner = py
            .detach(|| {
                VectorSim::new(
                    config,
                    num_envs,
                    autoreset,
                    num_threads,
                    extra_bytes_per_env,
                )
            })
            .map_err(to_py)?;
        Ok(VectorSimulator {
            num_envs: inner.num_envs(),
            n_agents: inner.n_agents(),
            obs_dim: inner.obs_dim(),
            state_dim: inner.state_dim(),
            num_threads: inner.num_threads(),
            metric_names: inner.metric_names().iter().map(|s| s.to_string()).collect(),
            action_space_spec: inner.decoder().space_spec(),
            inner: Mutex::new(inner),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    #[getter]
    fn n_agents(&self) -> usize {
        self.n_agents
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    #[getter]
    fn state_dim(&self) -> usize {
        self.state_dim
    }

    #[getter]
    fn num_threads(&self) -> usize {
        self.num_threads
    }

    /// One agent's action space: `("box", width)` for `width` real numbers in
    /// `[-1, 1]` (the continuous modes), or `("discrete", n)` for an index in
    /// `[0, n - 1]`, the last meaning "use the IDC planner".
    #[getter]
    fn action_space_spec(&self) -> (&'static str, usize) {
        self.action_space_spec
    }

    #[getter]
    fn is_reset(&self) -> PyResult<bool> {
        Ok(self.lock()?.is_started())
    }

    /// Names of the episode metrics, in the column order of `step`'s `episode` buffer.
    #[getter]
    fn metric_names(&self) -> Vec<String> {
        self.metric_names.clone()
    }

    /// Resets sub-environment `i` with `seeds[i]` (uint64 `(num_envs,)`) and
    /// writes the first observations into `obs` (float32 `(num_envs, n, obs_dim)`).
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seeds: &Bound<'py, PyArrayDyn<u64>>,
        obs: &Bound<'py, PyArrayDyn<f32>>,
    ) -> PyResult<()> {
        let mut inner = self.lock()?;
        let mut borrows = Borrows::new(py);
        let seeds = borrows.read("seeds", seeds)?;
        let mut obs = borrows.write("obs", obs)?;
        let seeds = slice(&seeds, "seeds")?;
        let obs = slice_mut(&mut obs, "obs")?;
        let inner = &mut *inner;
        py.detach(|| inner.reset(seeds, obs)).map_err(to_py)
    }

    /// Resets the sub-environments where the bool `(num_envs,)` `mask` is true
    /// into their next episode; writes their rows of `obs` only.
    fn reset_envs<'py>(
        &self,
        py: Python<'py>,
        mask: &Bound<'py, PyArrayDyn<bool>>,
        obs: &Bound<'py, PyArrayDyn<f32>>,
    ) -> PyResult<()> {
        let mut inner = self.lock()?;
        let mut borrows = Borrows::new(py);
        let mask = borrows.read("mask", mask)?;
        let mut obs = borrows.write("obs", obs)?;
        let mask = slice(&mask, "mask")?;
        let obs = slice_mut(&mut obs, "obs")?;
        let inner = &mut *inner;
        py.detach(|| inner.reset_envs(mask, obs)).map_err(to_py)
    }

    /// Steps every sub-environment with `actions` (float64
    /// `(num_envs, n, width)` in the continuous modes, int64 `(num_envs, n)` in
    /// discrete mode) and writes the results into `buffers`, one C-contiguous
    /// array each of `step_buffers`, in its order. A rejected call writes
    /// nothing and changes no sub-environment.
    #[pyo3(signature = (actions, *buffers))]
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        buffers: &Bound<'py, PyTuple>,
    ) -> PyResult<()> {
        let mut inner = self.lock()?;
        let mut borrows = Borrows::new(py);
        let wrong_type =
            || PyValueError::new_err("actions must be a C-contiguous float64 or int64 array");
        let (continuous, discrete) = if let Ok(a) = actions.cast::<PyArrayDyn<f64>>() {
            (Some(borrows.read("actions", a)?), None)
        } else if let Ok(a) = actions.cast::<PyArrayDyn<i64>>() {
            (None, Some(borrows.read("actions", a)?))
        } else {
            return Err(wrong_type());
        };
        if buffers.len() != STEP_BUFFERS.len() {
            let names: Vec<&str> = STEP_BUFFERS.iter().map(|b| b.name).collect();
            return Err(PyValueError::new_err(format!(
                "step takes the actions and {} output arrays ({}), got {} arrays",
                STEP_BUFFERS.len(),
                names.join(", "),
                buffers.len()
            )));
        }
        let mut held = Vec::with_capacity(STEP_BUFFERS.len());
        for (spec, array) in STEP_BUFFERS.iter().zip(buffers.iter()) {
            held.push(Held::borrow(&mut borrows, spec, &array)?);
        }
        let actions = match (&continuous, &discrete) {
            (Some(a), _) => Actions::Continuous(slice(a, "actions")?),
            (None, Some(a)) => Actions::Discrete(slice(a, "actions")?),
            (None, None) => return Err(wrong_type()),
        };
        let data = held
            .iter_mut()
            .zip(&STEP_BUFFERS)
            .map(|(h, spec)| h.data(spec.name))
            .collect::<PyResult<Vec<_>>>()?;
        let buffers = StepBuffers::from_data(data).map_err(to_py)?;
        let inner = &mut *inner;
        py.detach(|| inner.step(actions, buffers)).map_err(to_py)
    }

    /// The arrays `step` writes, in its order, for `num_envs`
    /// sub-environments of `config_json` in `autoreset_mode`: `(name, dtype,
    /// shape, fill)` each, `fill` the value a new array starts with (`None`:
    /// anything, as every step writes it in full). `final_obs` is `(0,)`
    /// outside same-step mode.
    #[staticmethod]
    fn step_buffers(
        config_json: &str,
        num_envs: usize,
        autoreset_mode: &str,
    ) -> PyResult<Vec<BufferLayout>> {
        let autoreset = parse_autoreset(autoreset_mode)?;
        let config = Config::from_json(config_json).map_err(to_py)?;
        let sizes = BufferSizes::of(&config, num_envs, autoreset).map_err(to_py)?;
        Ok(STEP_BUFFERS
            .iter()
            .map(|b| {
                let fill = match b.fill {
                    Fill::Unset => None,
                    Fill::Zero => Some(0.0),
                    Fill::Nan => Some(f64::NAN),
                };
                (b.name, b.dtype.name(), b.shape(&sizes), fill)
            })
            .collect())
    }

    /// Writes every sub-environment's global state into `out` (float32 `(num_envs, state_dim)`).
    fn states<'py>(&self, py: Python<'py>, out: &Bound<'py, PyArrayDyn<f32>>) -> PyResult<()> {
        let inner = self.lock()?;
        let mut out = Borrows::new(py).write("out", out)?;
        let out = slice_mut(&mut out, "out")?;
        let inner = &*inner;
        py.detach(|| inner.write_states(out)).map_err(to_py)
    }

    /// Sub-environment `index`'s whole state as bytes (`Simulator.from_bytes` reads it).
    fn env_bytes<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyBytes>> {
        let inner = self.lock()?;
        let env = self.env(&inner, index)?;
        Ok(PyBytes::new(py, &env.to_bytes()))
    }

    /// Sub-environment `index`'s episode metrics so far.
    fn env_metrics<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let inner = self.lock()?;
        let dict = PyDict::new(py);
        for (name, value) in self.env(&inner, index)?.metrics().summary() {
            dict.set_item(name, value)?;
        }
        Ok(dict)
    }

    /// Episodes each sub-environment began since the last `reset`, uint64 `(num_envs,)`.
    fn episode_indices<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<u64>>> {
        let inner = self.lock()?;
        let counts = (0..inner.num_envs())
            .map(|i| inner.episode_index(i).unwrap_or(0))
            .collect();
        Ok(PyArray1::from_vec(py, counts))
    }

    /// `(n_agents, obs_dim, state_dim, action_space_spec)` of a vector
    /// simulator of `config_json`, without building one (the caller sizes its
    /// buffers, and the memory check, from them).
    #[staticmethod]
    fn sizes(config_json: &str) -> PyResult<(usize, usize, usize, (&'static str, usize))> {
        let c = Config::from_json(config_json).map_err(to_py)?;
        let state_dim = observation::state_layout_of(&c)
            .last()
            .map_or(0, |p| p.start + p.len);
        Ok((
            c.n_agents,
            observation::obs_dim_of(&c),
            state_dim,
            ActionDecoder::of(&c).space_spec(),
        ))
    }

    /// `(low, high)` of one agent's observation, float32 (every sub-environment's).
    fn obs_bounds<'py>(&self, py: Python<'py>) -> PyResult<Bounds<'py>> {
        let inner = self.lock()?;
        let (low, high) = observation::obs_bounds(self.env(&inner, 0)?);
        Ok((PyArray1::from_vec(py, low), PyArray1::from_vec(py, high)))
    }

    /// `(low, high)` of one sub-environment's state, float32.
    fn state_bounds<'py>(&self, py: Python<'py>) -> PyResult<Bounds<'py>> {
        let inner = self.lock()?;
        let (low, high) = observation::state_bounds(self.env(&inner, 0)?);
        Ok((PyArray1::from_vec(py, low), PyArray1::from_vec(py, high)))
    }

    /// The seed of episode `episode` of a sub-environment first seeded `first`.
    #[staticmethod]
    fn episode_seed(first: u64, episode: u64) -> u64 {
        episode_seed(first, episode)
    }
}

impl VectorSimulator {
    /// The state, or [`BUSY`] when another thread is inside a call on it.
    pub(crate) fn lock(&self) -> PyResult<MutexGuard<'_, VectorSim>> {
        self.inner.try_lock().map_err(|e| match e {
            TryLockError::WouldBlock => PyRuntimeError::new_err(BUSY),
            // Nothing in the core panics; should it, a step may be half done.
            TryLockError::Poisoned(_) => PyRuntimeError::new_err(
                "this vector environment was interrupted by an internal error in the middle of a call and cannot be used; build a new one",
            ),
        })
    }

    fn env<'a>(
        &self,
        inner: &'a VectorSim,
        index: usize,
    ) -> PyResult<&'a coopsearch_core::Simulator> {
        let n = inner.num_envs();
        inner.env(index).ok_or_else(|| {
            PyIndexError::new_err(format!("sub-environment {index} outside [0, {n})"))
        })
    }
}
