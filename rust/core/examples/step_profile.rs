//! A single-threaded core-step workload for profilers (callgrind, perf):
//! `steps` steps of one simulator with uniform random controls drawn before
//! the loop, restarting the episode when it ends, and (unless `obs` is 0)
//! every agent's observation written into one reused buffer after each step,
//! as a vector env does. With `obs` 2 it also hashes every bit of every
//! observation and of the episode metrics and prints the hash, a check that
//! an optimisation leaves them as they were (compare before and after).
//!
//! `step_profile [steps = 2000] [obs = 0 | 1 | 2] ['<config json>']`
//!
//! The figures in the README's speed section are
//! `valgrind --tool=callgrind target/release/examples/step_profile 2000 1`
//! (the defaults, n = 6).

use coopsearch_core::observation::{obs_dim, write_observations};
use coopsearch_core::rng::{stream, Stream};
use coopsearch_core::{Config, Simulator};
use std::hash::{DefaultHasher, Hash, Hasher};

fn main() {
    let mut args = std::env::args().skip(1);
    let steps: usize = args.next().map_or(2000, |s| s.parse().expect("steps"));
    let obs: u8 = args.next().map_or(1, |s| s.parse().expect("obs 0, 1 or 2"));
    let config = args
        .next()
        .map_or_else(Config::default, |j| Config::from_json(&j).expect("config"));
    let mut sim = Simulator::new(config).expect("a valid config");
    let mut rng = stream(3, Stream::Controls);
    sim.reset(3).expect("reset");
    let controls: Vec<_> = (0..steps).map(|_| sim.random_controls(&mut rng)).collect();
    let mut out = vec![0f32; sim.config().n_agents * obs_dim(&sim)];
    let mut check = 0f64;
    let mut hash = DefaultHasher::new();
    for (k, c) in controls.iter().enumerate() {
        if sim.is_done() {
            if obs > 1 {
                format!("{:?}", sim.metrics()).hash(&mut hash);
            }
            sim.reset(3 + k as u64).expect("reset");
        }
        let outcome = sim.step(c).expect("step");
        if obs > 0 {
            write_observations(&sim, &mut out);
            check += out[7] as f64;
        }
        if obs > 1 {
            out.iter().for_each(|v| v.to_bits().hash(&mut hash));
            format!("{outcome:?}").hash(&mut hash);
        }
    }
    if obs > 1 {
        format!("{:?}", sim.metrics()).hash(&mut hash);
        println!("{check} {:016x}", hash.finish());
    } else {
        println!("{check}");
    }
}
