//! Core step rate with uniform random controls, n = 6 and 10, open field and
//! obstacles. `cargo bench -p coopsearch-core`.

use coopsearch_core::rng::{stream, Stream};
use coopsearch_core::{observation, Config, Simulator};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("step");
    for preset in ["default", "obstacles"] {
        for n in [6usize, 10] {
            let config = Config {
                n_agents: n,
                ..Config::preset(preset).unwrap()
            };
            let mut sim = Simulator::new(config).unwrap();
            sim.reset(0).unwrap();
            let mut rng = stream(0, Stream::Controls);
            let plan: Vec<_> = (0..4096).map(|_| sim.random_controls(&mut rng)).collect();
            let mut k = 0usize;
            group.throughput(Throughput::Elements(n as u64));
            group.bench_function(BenchmarkId::new(preset, n), |b| {
                b.iter(|| {
                    if sim.is_done() {
                        sim.reset(k as u64).unwrap();
                    }
                    k += 1;
                    sim.step(&plan[k % plan.len()]).unwrap()
                })
            });
        }
    }
    group.finish();
    let mut sim = Simulator::new(Config {
        n_agents: 10,
        ..Config::default()
    })
    .unwrap();
    sim.reset(0).unwrap();
    c.bench_function("observations/n10", |b| {
        b.iter(|| observation::observations(&sim))
    });
    c.bench_function("render/default", |b| {
        b.iter(|| coopsearch_core::render::render(&sim))
    });
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
