//! The extension module `coopsearch_env._core`: a thin pyo3 layer over
//! `coopsearch-core`. Arrays cross as numpy arrays; every core error becomes a
//! Python exception in one place (`error.rs`).

mod controllers;
mod error;
mod learned;
mod render;
mod rollout;
mod shield;
mod simulator;
mod vector;

use pyo3::prelude::*;

use coopsearch_core::config::{Config, PRESET_NAMES};
use error::to_py;

/// The full default config, as a JSON object.
#[pyfunction]
fn default_config_json() -> String {
    Config::default().to_json()
}

/// The full config of a named preset (one of `preset_names()`), as JSON.
#[pyfunction]
fn preset_config_json(name: &str) -> PyResult<String> {
    Config::preset(name).map(|c| c.to_json()).map_err(to_py)
}

/// Names of the presets.
#[pyfunction]
fn preset_names() -> Vec<String> {
    PRESET_NAMES.iter().map(|s| s.to_string()).collect()
}

/// Parses and validates a config (JSON object; missing fields take defaults,
/// unknown fields are rejected) and returns it in full, normalised.
#[pyfunction]
fn validate_config_json(text: &str) -> PyResult<String> {
    Config::from_json(text).map(|c| c.to_json()).map_err(to_py)
}

/// The config's schema, as a JSON list: for every field (in declaration
/// order) its `name`, `type`, `default`, `allowed` (the text the core's errors
/// use) and, where the range is one, `int`, `float` with `open`, or `choice`.
#[pyfunction]
fn config_schema_json() -> String {
    coopsearch_core::config::schema_json()
}

/// The discrete control primitives as `(speed / v_max, steering / phi_max)`;
/// the discrete action after the last one means "use the IDC planner".
#[pyfunction]
fn control_primitives() -> Vec<(f64, f64)> {
    coopsearch_core::action::CONTROL_PRIMITIVES.to_vec()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // What a call that meets another thread's call on the same object raises:
    // the Python environments refuse with the same words for their own calls.
    m.add("BUSY_MESSAGE", simulator::BUSY)?;
    m.add("VECTOR_BUSY_MESSAGE", vector::BUSY)?;
    m.add_function(wrap_pyfunction!(default_config_json, m)?)?;
    m.add_function(wrap_pyfunction!(preset_config_json, m)?)?;
    m.add_function(wrap_pyfunction!(preset_names, m)?)?;
    m.add_function(wrap_pyfunction!(validate_config_json, m)?)?;
    m.add_function(wrap_pyfunction!(config_schema_json, m)?)?;
    m.add_function(wrap_pyfunction!(control_primitives, m)?)?;
    m.add_function(wrap_pyfunction!(simulator::bench_core, m)?)?;
    m.add_function(wrap_pyfunction!(simulator::observation_parts, m)?)?;
    m.add_function(wrap_pyfunction!(simulator::reward_terms, m)?)?;
    m.add_function(wrap_pyfunction!(rollout::rollout, m)?)?;
    m.add_function(wrap_pyfunction!(learned::learned_constants, m)?)?;
    m.add_function(wrap_pyfunction!(render::render_palette, m)?)?;
    m.add_function(wrap_pyfunction!(render::eta_colours, m)?)?;
    m.add_function(wrap_pyfunction!(render::target_colours, m)?)?;
    m.add_class::<simulator::Simulator>()?;
    m.add_class::<vector::VectorSimulator>()?;
    m.add_class::<controllers::ScriptedController>()?;
    m.add_class::<controllers::ControlCodec>()?;
    m.add_class::<learned::LearnedActor>()?;
    m.add_class::<learned::FeatureLayout>()?;
    m.add_class::<shield::Shield>()?;
    Ok(())
}
