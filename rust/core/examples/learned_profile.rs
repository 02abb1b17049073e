//! A single-threaded workload of a learned actor for profilers (callgrind):
//! `reps` forward passes of `rows` observations of a default episode (the
//! shipped actors' layout: 16 rays and the prior) through an actor of their
//! size, 601 -> 128 -> 128 -> 3, with pseudo-random weights. Prints a hash of
//! every output bit, so that a change of the kernel can be checked to leave
//! them as they were (compare before and after).
//!
//! `learned_profile [rows = 6] [reps = 200] [part = actor | mlp | features]`

use coopsearch_core::learned::synthetic::{network, values};
use coopsearch_core::learned::{Actor, Egocentric, FeatureLayout};
use coopsearch_core::rng::{stream, Stream};
use coopsearch_core::{observation, Config, Simulator};
use std::hash::{DefaultHasher, Hash, Hasher};

fn main() {
    let mut args = std::env::args().skip(1);
    let rows: usize = args.next().map_or(6, |s| s.parse().expect("rows"));
    let reps: usize = args.next().map_or(200, |s| s.parse().expect("reps"));
    let part = args.next().unwrap_or_else(|| "actor".into());
    let config = Config {
        obs_rays: 16,
        obs_prior: true,
        ..Config::default()
    };
    let layout = FeatureLayout::of_config(&config).expect("a layout");
    let (obs_dim, extra) = (layout.obs_dim(), layout.extra_dim());
    let mut sim = Simulator::new(config).expect("a config");
    sim.reset(0).expect("reset");
    let mut rng = stream(0, Stream::Controls);
    let mut obs = Vec::new();
    while obs.len() < rows * obs_dim {
        for _ in 0..5 {
            let controls = sim.random_controls(&mut rng);
            sim.step(&controls).expect("a step");
        }
        obs.extend(observation::observations(&sim));
    }
    obs.truncate(rows * obs_dim);
    let sizes = [obs_dim + extra, 128, 128, 3];
    let actor = Actor::new(network(&sizes), Some(layout)).expect("an actor");
    let features = Egocentric::new(layout);
    let mut hash = DefaultHasher::new();
    let mut out = vec![0.0f32; rows * 3];
    let mut f = vec![0.0f32; rows * extra];
    let inputs = values(rows * sizes[0], 3, 1.0);
    for _ in 0..reps {
        match part.as_str() {
            "actor" => actor.forward(&obs, &mut out).expect("forward"),
            "mlp" => actor.mlp().forward(&inputs, &mut out).expect("forward"),
            "features" => features.rows(&obs, &mut f).expect("features"),
            other => panic!("part {other}; allowed: actor, mlp, features"),
        }
    }
    for v in out.iter().chain(&f) {
        v.to_bits().hash(&mut hash);
    }
    println!("{:016x}", hash.finish());
}
