//! Closed-loop episodes with every agent on the IDC planner, to measure the
//! planner's settings (docs/planner.md). Each agent follows its plan for
//! `replan_every` steps (or until it runs out), then plans again from its own
//! stream `Planner + agent`.
//!
//! `cargo run --release -p coopsearch-core --example idc_rollout -- '<config json>' [seeds] [random]`
//!
//! `random`: instead, random controls held for 1-8 steps (a crude reference,
//! not the project's random-search policy).

use coopsearch_core::planner::{plan, PlannerSettings};
use coopsearch_core::rng::{stream_at, Stream};
use coopsearch_core::{Config, Control, Simulator};
use rand::Rng;
use std::collections::HashMap;
use std::time::Instant;

const REPORTED: [&str; 6] = [
    "mean_uncertainty",
    "uncertainty_variance",
    "agent_collisions",
    "obstacle_collisions",
    "mean_total_target_strength",
    "mean_distance_travelled",
];

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let json = args.get(1).map_or("{}", String::as_str);
    let seeds: u64 = args
        .get(2)
        .map_or(10, |s| s.parse().expect("seeds: an integer"));
    let random = args.get(3).is_some_and(|s| s == "random");
    let config = Config::from_json(json).expect("a valid config");
    let settings = PlannerSettings::from_config(&config);
    let n = config.n_agents;
    let mut sums = [0.0; REPORTED.len()];
    let (mut planning, mut plans) = (0.0, 0usize);
    for seed in 0..seeds {
        let mut sim = Simulator::new(config.clone()).expect("a valid config");
        sim.reset(seed).expect("room for the agents and targets");
        let mut rngs: Vec<_> = (0..n)
            .map(|i| stream_at(seed, Stream::Planner as u64 + i as u64))
            .collect();
        // Each agent's remaining controls, next one last.
        let mut queues: Vec<Vec<Control>> = vec![Vec::new(); n];
        let mut followed = vec![0usize; n];
        while !sim.is_done() {
            for i in 0..n {
                if !queues[i].is_empty() && followed[i] < settings.replan_every {
                    continue;
                }
                queues[i] = if random {
                    let r = &mut rngs[i];
                    let c = Control {
                        v: r.random_range(config.v_min..=config.v_max),
                        phi: r.random_range(-config.phi_max..=config.phi_max),
                    };
                    vec![c; r.random_range(1..=8)]
                } else {
                    let input = sim.plan_input(i).expect("agent in range");
                    let start = Instant::now();
                    let p = plan(&input, &settings, &mut rngs[i]);
                    planning += start.elapsed().as_secs_f64();
                    plans += 1;
                    p.controls
                };
                queues[i].reverse();
                followed[i] = 0;
            }
            let controls: Vec<Control> = queues.iter_mut().map(|q| q.pop().unwrap()).collect();
            followed.iter_mut().for_each(|f| *f += 1);
            sim.step(&controls).expect("controls within the limits");
        }
        let summary: HashMap<_, _> = sim.metrics().summary().into_iter().collect();
        for (sum, key) in sums.iter_mut().zip(REPORTED) {
            *sum += summary[key];
        }
    }
    let mean: Vec<f64> = sums.iter().map(|s| s / seeds as f64).collect();
    let per_plan = if plans > 0 {
        planning / plans as f64 * 1e6
    } else {
        0.0
    };
    println!(
        "M'[eta] {:.4}  var {:.4}  agent contacts {:.2}  obstacle collisions {:.2}  mean T {:.3}  distance {:.0} m  plan {per_plan:.1} us  ({seeds} seeds)",
        mean[0], mean[1], mean[2], mean[3], mean[4], mean[5]
    );
}
