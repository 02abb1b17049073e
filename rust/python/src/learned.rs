//! `LearnedActor` and `FeatureLayout`: the inference of exported actors
//! (`coopsearch_env.learned`) in the core, the same bits for a row in any batch.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use coopsearch_core::learned::{
    features, mlp, Activation, Actor, Dense, Egocentric, FeatureLayout as CoreLayout, Mlp,
    Normalisation,
};
use coopsearch_core::CoreError;

use crate::error::to_py;

/// The rows of a C-contiguous `(B, width)` float32 batch, as one slice.
fn batch<'a>(obs: &'a PyReadonlyArrayDyn<'_, f32>, width: usize) -> PyResult<(usize, &'a [f32])> {
    let shape = obs.shape();
    if shape.len() != 2 || shape[1] != width {
        return Err(refused(format!(
            "observations must have shape (B, {width}), got {shape:?}"
        )));
    }
    // (as_slice also takes a Fortran-ordered array, whose rows are not contiguous)
    let not_rows = || refused("observations must be a C-contiguous float32 array".into());
    if !obs.is_c_contiguous() {
        return Err(not_rows());
    }
    let data = obs.as_slice().map_err(|_| not_rows())?;
    Ok((shape[0], data))
}

/// A count from Python, refused when negative.
fn count(name: &str, value: i64) -> PyResult<usize> {
    usize::try_from(value)
        .map_err(|_| refused(format!("feature layout {name} {value}; allowed: >= 0")))
}

/// A refusal of this module as a Python exception (through the one conversion place).
fn refused(what: String) -> PyErr {
    to_py(CoreError::Policy(what))
}

/// `value` as a float32 numpy array of any shape, or a ValueError naming `name`.
fn float32<'py>(name: &str, value: &Bound<'py, PyAny>) -> PyResult<PyReadonlyArrayDyn<'py, f32>> {
    value.extract().map_err(|_| {
        let dtype = value
            .getattr("dtype")
            .map_or_else(|_| String::new(), |d| format!(" of dtype {d}"));
        let kind = value
            .get_type()
            .name()
            .map_or_else(|_| "?".into(), |n| n.to_string());
        refused(format!(
            "{name} must be a float32 numpy array; got {kind}{dtype}"
        ))
    })
}

/// The geometry the egocentric features decode an observation with: the area
/// `width x height` (m), the grid `nx x ny`, `k` neighbour slots, `m` targets.
#[pyclass(module = "coopsearch_env._core", frozen)]
pub struct FeatureLayout {
    features: Egocentric,
}

#[pymethods]
impl FeatureLayout {
    /// `rays` and `prior`: the observation ends with that many range readings
    /// and with the prior map.
    #[new]
    #[pyo3(signature = (width, height, nx, ny, k, m, *, rays=0, prior=false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        width: f64,
        height: f64,
        nx: i64,
        ny: i64,
        k: i64,
        m: i64,
        rays: i64,
        prior: bool,
    ) -> PyResult<Self> {
        let rays = count("rays", rays)?;
        let layout = CoreLayout::new(
            width,
            height,
            count("nx", nx)?,
            count("ny", ny)?,
            count("k", k)?,
            count("m", m)?,
        )
        .and_then(|l| l.with_tail(rays, prior))
        .map_err(to_py)?;
        Ok(FeatureLayout {
            features: Egocentric::new(layout),
        })
    }

    /// Entries of the observation this layout decodes.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.features.layout().obs_dim()
    }

    /// Entries of the features of one observation.
    #[getter]
    fn extra_dim(&self) -> usize {
        self.features.layout().extra_dim()
    }

    /// Egocentric features `(B, extra_dim)` of float32 observations
    /// `(B, obs_dim)` (C-contiguous, finite), computed with the interpreter
    /// lock released.
    fn features<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let obs = float32("observations", obs)?;
        let layout = self.features.layout();
        let (rows, data) = batch(&obs, layout.obs_dim())?;
        let extra = layout.extra_dim();
        let mut out = vec![0.0f32; rows * extra];
        py.detach(|| self.features.rows(data, &mut out))
            .map_err(to_py)?;
        PyArray1::from_vec(py, out).reshape([rows, extra])
    }
}

/// Checked weights of an exported actor, and its forward pass.
#[pyclass(module = "coopsearch_env._core", frozen)]
pub struct LearnedActor {
    actor: Actor,
}

#[pymethods]
impl LearnedActor {
    /// Layer `k` is `act_k(weights[k] @ x + biases[k])` (weights `(outputs,
    /// inputs)`, biases `(outputs,)`, float32); with `obs_mean` and `obs_var`
    /// the input is first normalised, `clip((x - mean) / sqrt(var + eps),
    /// -obs_clip, obs_clip)`; with `layout` the network takes the observation
    /// followed by its egocentric features. Every value is checked here.
    #[new]
    #[pyo3(signature = (
        weights, biases, activations, *, obs_mean=None, obs_var=None, obs_epsilon=1e-8,
        obs_clip=10.0, layout=None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new<'py>(
        weights: Vec<Bound<'py, PyAny>>,
        biases: Vec<Bound<'py, PyAny>>,
        activations: Vec<String>,
        obs_mean: Option<Bound<'py, PyAny>>,
        obs_var: Option<Bound<'py, PyAny>>,
        obs_epsilon: f64,
        obs_clip: f64,
        layout: Option<PyRef<'py, FeatureLayout>>,
    ) -> PyResult<Self> {
        if weights.len() != biases.len() || weights.len() != activations.len() {
            return Err(refused(format!(
                "{} weights, {} biases and {} activations; an exported actor has one of each \
                 per layer",
                weights.len(),
                biases.len(),
                activations.len()
            )));
        }
        if weights.len() > mlp::MAX_LAYERS {
            return Err(refused(format!(
                "an exported actor has 1 to {} layers, this one {}",
                mlp::MAX_LAYERS,
                weights.len()
            )));
        }
        let values = |a: &PyReadonlyArrayDyn<'_, f32>| a.as_array().iter().copied().collect();
        let mut layers = Vec::with_capacity(weights.len());
        for (k, ((w, b), act)) in weights.iter().zip(&biases).zip(&activations).enumerate() {
            let w = float32(&format!("weights[{k}]"), w)?;
            let b = float32(&format!("biases[{k}]"), b)?;
            let (wv, bv): (Vec<f32>, Vec<f32>) = (values(&w), values(&b));
            layers.push(Dense::new(k, &wv, w.shape(), &bv, b.shape(), act).map_err(to_py)?);
        }
        let obs_mean = obs_mean.map(|m| float32("obs_mean", &m)).transpose()?;
        let obs_var = obs_var.map(|v| float32("obs_var", &v)).transpose()?;
        let normalisation = match (&obs_mean, &obs_var) {
            (None, None) => None,
            (Some(mean), Some(var)) => {
                if mean.ndim() != 1 || var.ndim() != 1 {
                    return Err(refused(format!(
                        "obs_mean {:?} and obs_var {:?} must be 1-dimensional",
                        mean.shape(),
                        var.shape()
                    )));
                }
                let (mean, var): (Vec<f32>, Vec<f32>) = (values(mean), values(var));
                Some(Normalisation::new(&mean, &var, obs_epsilon, obs_clip).map_err(to_py)?)
            }
            _ => return Err(refused("obs_mean and obs_var come together".into())),
        };
        let network = Mlp::new(layers, normalisation).map_err(to_py)?;
        let layout = layout.map(|l| *l.features.layout());
        let actor = Actor::new(network, layout).map_err(to_py)?;
        Ok(LearnedActor { actor })
    }

    /// Entries of the observation the actor takes.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.actor.obs_dim()
    }

    /// Inputs of the network (the observation, then its features).
    #[getter]
    fn input_dim(&self) -> usize {
        self.actor.mlp().input_dim()
    }

    #[getter]
    fn action_dim(&self) -> usize {
        self.actor.action_dim()
    }

    /// Deterministic actions `(B, action_dim)` in `[-1, 1]` of float32
    /// observations `(B, obs_dim)` (C-contiguous, finite), computed with the
    /// interpreter lock released; a row's actions are the same bits in any batch.
    fn forward<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let obs = float32("observations", obs)?;
        let (rows, data) = batch(&obs, self.actor.obs_dim())?;
        let width = self.actor.action_dim();
        let mut out = vec![0.0f32; rows * width];
        py.detach(|| self.actor.forward(data, &mut out))
            .map_err(to_py)?;
        PyArray1::from_vec(py, out).reshape([rows, width])
    }
}

/// The constants of the learned policies: the egocentric features' bins, rays
/// and scales, the activations, and the limits an exported actor must keep.
#[pyfunction]
pub fn learned_constants(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("sectors", features::SECTORS)?;
    d.set_item("rings_m", features::RINGS_M.to_vec())?;
    d.set_item("ray_angles", features::RAY_ANGLES.to_vec())?;
    d.set_item("ray_scale_m", features::RAY_SCALE_M)?;
    d.set_item("target_scale_m", features::TARGET_SCALE_M)?;
    d.set_item("activations", Activation::NAMES.to_vec())?;
    d.set_item("max_layers", mlp::MAX_LAYERS)?;
    d.set_item("max_width", mlp::MAX_WIDTH)?;
    d.set_item("max_parameters", mlp::MAX_PARAMETERS)?;
    d.set_item("max_abs_parameter", f64::from(mlp::MAX_ABS_PARAMETER))?;
    d.set_item("max_obs_clip", mlp::MAX_OBS_CLIP)?;
    Ok(d)
}
