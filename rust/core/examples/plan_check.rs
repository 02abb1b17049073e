//! A bit-exactness check for planner and core-step optimisations: closed-loop
//! episodes with every agent on the IDC planner (through
//! `Simulator::step_actions`, the environment's own path), over several
//! configs. Prints every new plan (its controls, chosen states and scores
//! exactly, and a hash of everything else in it), every step's rewards and
//! every episode's metrics; then episodes of the scripted controllers, which
//! share the core's arcs and edge checks (their metrics and final poses).
//! Run it before and after a change and compare the outputs byte for byte:
//!
//! `cargo run --release -p coopsearch-core --example plan_check -- [seeds] [steps] > before.txt`

use coopsearch_core::action::ActionMode;
use coopsearch_core::config::{NeighborGuess, PlannerCost, PlannerSampling, PlannerVariant};
use coopsearch_core::planner::Plan;
use coopsearch_core::rollout::{run_episode, Driver};
use coopsearch_core::sim::AgentAction;
use coopsearch_core::{Config, Simulator};
use std::fmt::Write as _;
use std::hash::{DefaultHasher, Hash, Hasher};

/// The configs checked: defaults, obstacles, n = 10, sigma = 4, hull cost,
/// the paper variant and the rarer planner paths (constant-velocity guesses,
/// uniform sampling, several control samples, separation off).
fn configs() -> Vec<(&'static str, Config)> {
    let obstacles = Config::preset("obstacles").expect("a preset");
    vec![
        ("default", Config::default()),
        ("obstacles", obstacles.clone()),
        (
            "n10",
            Config {
                n_agents: 10,
                ..Config::default()
            },
        ),
        (
            "sigma4",
            Config {
                sigma: 4.0,
                ..Config::default()
            },
        ),
        (
            "hull",
            Config {
                planner_cost: PlannerCost::Hull,
                ..Config::default()
            },
        ),
        (
            "hull-obstacles-sigma2",
            Config {
                planner_cost: PlannerCost::Hull,
                sigma: 2.0,
                ..obstacles.clone()
            },
        ),
        (
            "cv-uniform-samples4",
            Config {
                neighbor_guess: NeighborGuess::ConstantVelocity,
                planner_sampling: PlannerSampling::Uniform,
                planner_control_samples: 4,
                planner_weight_separation: 0.0,
                ..obstacles.clone()
            },
        ),
        (
            "paper",
            Config {
                planner_variant: PlannerVariant::Paper,
                ..Config::default()
            },
        ),
        (
            "paper-hull-obstacles",
            Config {
                planner_variant: PlannerVariant::Paper,
                planner_cost: PlannerCost::Hull,
                ..obstacles.clone()
            },
        ),
        (
            "n10-obstacles-sigma4-long",
            Config {
                n_agents: 10,
                sigma: 4.0,
                planner_nodes: 40,
                planner_duration_steps: [1, 6],
                replan_every: 3,
                ..obstacles
            },
        ),
    ]
}

fn bits(out: &mut String, x: f64) {
    write!(out, "{:016x} ", x.to_bits()).unwrap();
}

fn digest<T: std::fmt::Debug>(value: &T) -> u64 {
    let mut h = DefaultHasher::new();
    format!("{value:?}").hash(&mut h);
    h.finish()
}

fn print_plan(out: &mut String, step: usize, agent: usize, plan: &Plan) {
    write!(out, "plan {step} {agent} {:?} c ", plan.chosen_index).unwrap();
    for c in &plan.controls {
        bits(out, c.v);
        bits(out, c.phi);
    }
    out.push_str("s ");
    for p in &plan.chosen {
        bits(out, p.x);
        bits(out, p.y);
        bits(out, p.theta);
    }
    out.push_str("j ");
    for &s in &plan.scores {
        bits(out, s);
    }
    writeln!(
        out,
        "e {} n {} h {:016x}",
        plan.evaluations,
        plan.nodes_expanded,
        digest(plan)
    )
    .unwrap();
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args.get(1).map_or(3, |s| s.parse().expect("seeds"));
    let steps: Option<usize> = args.get(2).map(|s| s.parse().expect("steps"));
    let mut out = String::new();
    for (name, base) in configs() {
        let config = Config {
            max_steps: steps.unwrap_or(base.max_steps),
            ..base
        };
        for seed in 0..seeds {
            writeln!(out, "episode {name} {seed}").unwrap();
            let mut sim = Simulator::new(config.clone()).expect("a valid config");
            sim.reset(seed).expect("room for everything");
            let n = config.n_agents;
            let actions = vec![AgentAction::Planner; n];
            let mut last: Vec<Option<Plan>> = vec![None; n];
            let mut step = 0;
            while !sim.is_done() {
                let outcome = sim.step_actions(&actions).expect("a valid step");
                for (i, seen) in last.iter_mut().enumerate() {
                    let plan = sim.last_plan(i).expect("every agent plans");
                    if seen.as_ref() != Some(plan) {
                        print_plan(&mut out, step, i, plan);
                        *seen = Some(plan.clone());
                    }
                }
                out.push_str("r ");
                for &r in &outcome.rewards {
                    bits(&mut out, r);
                }
                writeln!(
                    out,
                    "{:?} {:?} {:?}",
                    outcome.agent_collisions, outcome.obstacle_collisions, outcome.detections
                )
                .unwrap();
                step += 1;
            }
            for (key, value) in sim.metrics().summary() {
                write!(out, "{key} ").unwrap();
                bits(&mut out, value);
            }
            writeln!(out, "\nmetrics {:016x}", digest(sim.metrics())).unwrap();
            print!("{out}");
            out.clear();
        }
    }
    for name in ["random", "lawnmower", "greedy"] {
        for (preset, base) in [
            ("default", Config::default()),
            ("obstacles", Config::preset("obstacles").expect("a preset")),
        ] {
            let config = Config {
                max_steps: steps.unwrap_or(base.max_steps),
                ..base
            };
            for seed in 0..seeds {
                let mut driver =
                    Driver::named(name, &config, ActionMode::Hybrid).expect("a built-in policy");
                let mut sim = Simulator::new(config.clone()).expect("a valid config");
                run_episode(&mut sim, &mut driver, seed).expect("an episode");
                write!(out, "scripted {name} {preset} {seed} poses ").unwrap();
                for p in sim.poses() {
                    bits(&mut out, p.x);
                    bits(&mut out, p.y);
                    bits(&mut out, p.theta);
                }
                for (key, value) in sim.metrics().summary() {
                    write!(out, "{key} ").unwrap();
                    bits(&mut out, value);
                }
                writeln!(out, "\nmetrics {:016x}", digest(sim.metrics())).unwrap();
                print!("{out}");
                out.clear();
            }
        }
    }
}
