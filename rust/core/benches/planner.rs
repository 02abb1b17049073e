//! Time per IDC decision for one agent with 0, 3 and 9 perceived neighbours
//! at the default config (open field and obstacles), and nodes expanded per
//! second. `cargo bench -p coopsearch-core --bench planner`.

use coopsearch_core::config::SpawnMode;
use coopsearch_core::planner::{plan, PlannerSettings};
use coopsearch_core::rng::{stream_at, Stream};
use coopsearch_core::{Config, Simulator};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

/// Agent 0 in the middle with `neighbours` others within its perception
/// radius, after 20 steps of scanning so that the map is not uniform.
fn scene(preset: &str, neighbours: usize) -> Simulator {
    let n = neighbours + 1;
    let mut start_poses = vec![[100.0, 55.0, 0.3]];
    for k in 0..neighbours {
        let a = std::f64::consts::TAU * k as f64 / neighbours as f64;
        start_poses.push([100.0 + 12.0 * a.cos(), 55.0 + 12.0 * a.sin(), a]);
    }
    let config = Config {
        n_agents: n,
        spawn: SpawnMode::Explicit,
        start_poses,
        neighbor_radius: Some(40.0),
        ..Config::preset(preset).unwrap()
    };
    let mut sim = Simulator::new(config).unwrap();
    sim.reset(1).unwrap();
    let controls = vec![coopsearch_core::Control { v: 0.0, phi: 0.0 }; n];
    for _ in 0..20 {
        sim.step(&controls).unwrap();
    }
    assert_eq!(sim.perceived(0).len(), neighbours);
    sim
}

fn bench_plan(c: &mut Criterion) {
    let mut group = c.benchmark_group("plan");
    for preset in ["default", "obstacles"] {
        for neighbours in [0usize, 3, 9] {
            let sim = scene(preset, neighbours);
            let input = sim.plan_input(0).unwrap();
            let settings = PlannerSettings::from_config(sim.config());
            // Nodes per decision, averaged over seeds, for the throughput.
            let probes = 64;
            let nodes: usize = (0..probes)
                .map(|s| {
                    plan(&input, &settings, &mut stream_at(s, Stream::Planner as u64))
                        .nodes_expanded
                })
                .sum();
            let per_decision = nodes as f64 / probes as f64;
            println!("plan/{preset}/{neighbours}: {per_decision:.1} nodes expanded per decision");
            group.throughput(Throughput::Elements(per_decision.round() as u64));
            let mut seed = 0u64;
            group.bench_function(BenchmarkId::new(preset, neighbours), |b| {
                b.iter(|| {
                    seed += 1;
                    plan(
                        &input,
                        &settings,
                        &mut stream_at(seed, Stream::Planner as u64),
                    )
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_plan);
criterion_main!(benches);
