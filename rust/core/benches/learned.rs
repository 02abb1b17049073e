//! Inference of a learned actor the size of the shipped ones (601 inputs -> 128
//! -> 128 -> 3, tanh): the network alone, the egocentric features alone and the
//! whole actor, per row, at batch sizes from one agent to a study's step.
//! `cargo bench -p coopsearch-core --bench learned`.
//!
//! The weights are pseudo-random (the speed does not depend on their values
//! beyond the share of saturated units); the observations are real ones, of a
//! default episode with the shipped actors' optional parts (16 rays, the prior).

use coopsearch_core::learned::synthetic::{network, values};
use coopsearch_core::learned::{Actor, Egocentric, FeatureLayout};
use coopsearch_core::rng::{stream, Stream};
use coopsearch_core::{observation, Config, Simulator};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

/// `rows` observations of a default episode (150 x 100 m, 20 x 10 cells, n = 6, k = 5,
/// m = 8, 16 rays, the prior), a few steps apart.
fn observations(rows: usize) -> (FeatureLayout, Vec<f32>) {
    let config = Config {
        obs_rays: 16,
        obs_prior: true,
        ..Config::default()
    };
    let layout = FeatureLayout::of_config(&config).expect("a layout");
    let mut sim = Simulator::new(config).unwrap();
    sim.reset(0).unwrap();
    let mut rng = stream(0, Stream::Controls);
    let mut obs = Vec::new();
    while obs.len() < rows * layout.obs_dim() {
        for _ in 0..5 {
            let controls = sim.random_controls(&mut rng);
            sim.step(&controls).unwrap();
        }
        obs.extend(observation::observations(&sim));
    }
    obs.truncate(rows * layout.obs_dim());
    (layout, obs)
}

fn bench_learned(c: &mut Criterion) {
    const ROWS: [usize; 5] = [1, 6, 30, 64, 256];
    let (layout, obs) = observations(*ROWS.iter().max().unwrap());
    let (obs_dim, extra) = (layout.obs_dim(), layout.extra_dim());
    let sizes = [obs_dim + extra, 128, 128, 3];
    let mlp = network(&sizes);
    let inputs = values(ROWS[ROWS.len() - 1] * sizes[0], 3, 1.0);
    let actor = Actor::new(network(&sizes), Some(layout)).unwrap();
    let features = Egocentric::new(layout);

    let mut group = c.benchmark_group("learned");
    for rows in ROWS {
        group.throughput(Throughput::Elements(rows as u64));
        let mut out = vec![0.0f32; rows * 3];
        let x = &inputs[..rows * sizes[0]];
        group.bench_function(BenchmarkId::new("mlp", rows), |b| {
            b.iter(|| mlp.forward(x, &mut out).unwrap())
        });
        let o = &obs[..rows * obs_dim];
        let mut f = vec![0.0f32; rows * extra];
        group.bench_function(BenchmarkId::new("features", rows), |b| {
            b.iter(|| features.rows(o, &mut f).unwrap())
        });
        group.bench_function(BenchmarkId::new("actor", rows), |b| {
            b.iter(|| actor.forward(o, &mut out).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench_learned);
criterion_main!(benches);
