//! A single-threaded planner workload for profilers (callgrind, perf): the
//! decision of the planner bench's scene (agent 0 with `neighbours` others
//! within its perception radius) repeated `reps` times with fresh streams,
//! or, with `closed`, closed-loop episodes where every agent plans from its
//! own stream and the core steps (a decision mix as in the study).
//!
//! `plan_profile scene <preset> <neighbours> <reps>`
//! `plan_profile closed '<config json>' <seeds>`

use coopsearch_core::config::SpawnMode;
use coopsearch_core::planner::{plan, PlannerSettings};
use coopsearch_core::rng::{stream_at, Stream};
use coopsearch_core::{Config, Control, Simulator};
use std::time::Instant;

/// The planner bench's scene (benches/planner.rs).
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
    let controls = vec![Control { v: 0.0, phi: 0.0 }; n];
    for _ in 0..20 {
        sim.step(&controls).unwrap();
    }
    sim
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |k: usize, default: &str| args.get(k).cloned().unwrap_or_else(|| default.into());
    let start = Instant::now();
    let mut plans = 0usize;
    let mut check = 0.0;
    if arg(1, "scene") == "scene" {
        let sim = scene(&arg(2, "default"), arg(3, "3").parse().unwrap());
        let reps: u64 = arg(4, "2000").parse().unwrap();
        let input = sim.plan_input(0).unwrap();
        let settings = PlannerSettings::from_config(sim.config());
        for seed in 0..reps {
            let p = plan(
                &input,
                &settings,
                &mut stream_at(seed, Stream::Planner as u64),
            );
            check += p.scores[0];
            plans += 1;
        }
    } else {
        let config = Config::from_json(&arg(2, "{}")).expect("a valid config");
        let seeds: u64 = arg(3, "2").parse().unwrap();
        let settings = PlannerSettings::from_config(&config);
        let n = config.n_agents;
        for seed in 0..seeds {
            let mut sim = Simulator::new(config.clone()).unwrap();
            sim.reset(seed).unwrap();
            let mut rngs: Vec<_> = (0..n)
                .map(|i| stream_at(seed, Stream::Planner as u64 + i as u64))
                .collect();
            let mut queues: Vec<Vec<Control>> = vec![Vec::new(); n];
            let mut followed = vec![0usize; n];
            while !sim.is_done() {
                for i in 0..n {
                    if !queues[i].is_empty() && followed[i] < settings.replan_every {
                        continue;
                    }
                    let input = sim.plan_input(i).unwrap();
                    let p = plan(&input, &settings, &mut rngs[i]);
                    check += p.scores.first().copied().unwrap_or(0.0);
                    plans += 1;
                    queues[i] = p.controls;
                    queues[i].reverse();
                    followed[i] = 0;
                }
                let controls: Vec<Control> = queues.iter_mut().map(|q| q.pop().unwrap()).collect();
                followed.iter_mut().for_each(|f| *f += 1);
                sim.step(&controls).unwrap();
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    println!(
        "{plans} plans, {:.2} us per plan (wall, everything), check {check:.12e}",
        elapsed / plans.max(1) as f64 * 1e6
    );
}
