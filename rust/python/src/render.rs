//! The core's render palette for Python: the colours and sizes `render_rgb`
//! draws with, and the colour ramps computed by the core, so the animation
//! overlays (`coopsearch_env/animation.py`) paint exactly what the core paints.

use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use coopsearch_core::render::{self, Rgb};

/// The colours (`(r, g, b)` tuples) and sizes (metres) `render_rgb` draws with.
#[pyfunction]
pub fn render_palette(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let rgb = |c: Rgb| (c[0], c[1], c[2]);
    let d = PyDict::new(py);
    d.set_item("scanned", rgb(render::SCANNED))?;
    d.set_item("uncertain", rgb(render::UNCERTAIN))?;
    d.set_item("obstacle", rgb(render::OBSTACLE))?;
    d.set_item("sensor", rgb(render::SENSOR))?;
    d.set_item("heading", rgb(render::HEADING))?;
    d.set_item("target_fresh", rgb(render::TARGET_FRESH))?;
    d.set_item("target_strong", rgb(render::TARGET_STRONG))?;
    d.set_item("guess", rgb(render::GUESS))?;
    d.set_item("prior", rgb(render::PRIOR))?;
    d.set_item("prior_mix", render::PRIOR_MIX)?;
    d.set_item("track", rgb(render::TRACK))?;
    let agents: Vec<(u8, u8, u8)> = render::PALETTE.iter().map(|&c| rgb(c)).collect();
    d.set_item("agents", agents)?;
    d.set_item("agent_radius", render::AGENT_RADIUS)?;
    d.set_item("heading_length", render::HEADING_LENGTH)?;
    d.set_item("target_half_size", render::TARGET_HALF_SIZE)?;
    Ok(d)
}

/// `colour(v)` of every value of `values`: a uint8 array of shape
/// `values.shape + (3,)`. NaN is refused (`name` names the argument).
fn colours<'py>(
    py: Python<'py>,
    values: PyReadonlyArrayDyn<'py, f64>,
    name: &str,
    colour: fn(f64) -> Rgb,
) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    let values = values.as_array();
    if let Some(at) = values.iter().position(|v| v.is_nan()) {
        return Err(PyValueError::new_err(format!(
            "{name} must be numbers (values outside [0, 1] are clamped to it); \
             got NaN at flat index {at}"
        )));
    }
    let mut shape = values.shape().to_vec();
    shape.push(3);
    let pixels: Vec<u8> = values.iter().flat_map(|&v| colour(v)).collect();
    let array = ArrayD::from_shape_vec(IxDyn(&shape), pixels)
        .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))?;
    Ok(array.into_pyarray(py))
}

/// The colour the core paints a map cell of uncertainty `eta` with (no prior
/// tint), for an array of any shape: `eta.shape + (3,)` uint8.
#[pyfunction]
pub fn eta_colours<'py>(
    py: Python<'py>,
    eta: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    colours(py, eta, "eta", render::eta_colour)
}

/// The colour the core paints a target of strength `strength` with, for an
/// array of any shape: `strength.shape + (3,)` uint8.
#[pyfunction]
pub fn target_colours<'py>(
    py: Python<'py>,
    strength: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
    colours(py, strength, "strength", render::target_colour)
}
