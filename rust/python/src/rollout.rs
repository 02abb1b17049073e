//! `rollout`: whole episodes of a built-in policy inside the core, for studies.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use coopsearch_core::rollout::{run_episodes, Driver};
use coopsearch_core::Config;

use crate::error::to_py;
use crate::simulator::Simulator;

/// The most rollout threads, as many as a vector environment may have.
pub const MAX_THREADS: usize = 1024;

/// One finished `Simulator` per seed: each reset with its seed and stepped to
/// the end by the built-in policy `policy` (`"idc"`, `"random"`, `"lawnmower"`
/// or `"greedy"`, default settings, its randomness reset with the same seed),
/// agents acting in the config's `action_mode`. The episodes run on
/// `num_threads` threads (0: all cores; at most [`MAX_THREADS`], and never
/// more than there are seeds) with the interpreter lock released; results do
/// not depend on it.
#[pyfunction]
#[pyo3(signature = (config_json, policy, seeds, *, num_threads=1))]
pub fn rollout(
    py: Python<'_>,
    config_json: &str,
    policy: &str,
    seeds: Vec<u64>,
    num_threads: usize,
) -> PyResult<Vec<Simulator>> {
    if num_threads > MAX_THREADS {
        return Err(PyValueError::new_err(format!(
            "num_threads={num_threads} is out of range; allowed values: 0 (all cores) or 1 to {MAX_THREADS}"
        )));
    }
    // a thread per episode at most: more would only wait
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = match num_threads {
        0 => cores,
        t => t,
    }
    .min(seeds.len().max(1));
    let config = Config::from_json(config_json).map_err(to_py)?;
    let mode = config.action_mode;
    // Fail on a bad name here, before any thread starts.
    Driver::named(policy, &config, mode).map_err(to_py)?;
    let sims = py
        .detach(|| {
            run_episodes(&config, &seeds, threads, || {
                Driver::named(policy, &config, mode)
            })
        })
        .map_err(to_py)?;
    Ok(sims.into_iter().map(Simulator::wrap).collect())
}
