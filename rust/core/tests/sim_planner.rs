//! The IDC planner inside the simulator: parallel planning, completeness, bookkeeping.

use coopsearch_core::sim::AgentAction;
use coopsearch_core::{Config, Control, Simulator};

fn all_planning(sim: &mut Simulator, steps: usize) {
    let n = sim.config().n_agents;
    for _ in 0..steps {
        if sim.is_done() {
            break;
        }
        let out = sim.step_actions(&vec![AgentAction::Planner; n]).unwrap();
        assert!(out.used_planner.iter().all(|&p| p));
    }
}

#[test]
fn plans_are_identical_whether_agents_plan_in_parallel_or_one_after_another() {
    let config = Config {
        n_agents: 8,
        sigma: 4.0,
        max_steps: 60,
        ..Config::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut sim = Simulator::new(config.clone()).unwrap();
            sim.reset(21).unwrap();
            all_planning(&mut sim, 60);
            sim.to_bytes()
        })
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(4));
}

/// The paper's probabilistic completeness, in practice: one agent on the
/// planner in the open field scans every cell. Measured over seeds 0..10 at
/// the defaults: full coverage after 312-1353 steps (156-677 s; the last
/// cells are corners, which the rate-based scoring visits late); the
/// horizon of 2000 steps (1000 s) leaves margin.
#[test]
fn one_agent_on_the_planner_scans_every_cell() {
    const HORIZON_STEPS: usize = 2000;
    for seed in 0..10 {
        let config = Config {
            n_agents: 1,
            max_steps: HORIZON_STEPS,
            ..Config::default()
        };
        let mut sim = Simulator::new(config).unwrap();
        sim.reset(seed).unwrap();
        let mut steps = 0;
        while sim.metrics().coverage() < 1.0 && !sim.is_done() {
            sim.step_actions(&[AgentAction::Planner]).unwrap();
            steps += 1;
        }
        assert_eq!(
            sim.metrics().coverage(),
            1.0,
            "seed {seed}: not covered in {steps} steps"
        );
        eprintln!("seed {seed}: every cell scanned after {steps} steps");
    }
}

#[test]
fn planner_steps_are_counted_and_leaving_the_planner_drops_the_plan() {
    let config = Config {
        n_agents: 2,
        n_targets: 0,
        ..Config::default()
    };
    let mut sim = Simulator::new(config).unwrap();
    sim.reset(5).unwrap();
    let drive = AgentAction::Control(Control { v: 1.0, phi: 0.0 });
    for _ in 0..3 {
        sim.step_actions(&[AgentAction::Planner, drive]).unwrap();
    }
    assert!(sim.is_planning(0) && !sim.is_planning(1));
    assert!(sim.last_plan(0).is_some() && sim.last_plan(1).is_none());
    sim.step_actions(&[drive, drive]).unwrap();
    assert!(!sim.is_planning(0), "a control action drops the plan");
    assert_eq!(sim.metrics().planner_steps, vec![3, 0]);
    let share = sim
        .metrics()
        .summary()
        .into_iter()
        .find(|(k, _)| *k == "planner_share")
        .unwrap()
        .1;
    assert_eq!(share, 3.0 / 8.0);
}

#[test]
fn a_rejected_step_with_planners_changes_nothing() {
    let mut sim = Simulator::new(Config {
        n_agents: 3,
        ..Config::default()
    })
    .unwrap();
    sim.reset(2).unwrap();
    all_planning(&mut sim, 3);
    let before = sim.to_bytes();
    let bad = AgentAction::Control(Control {
        v: f64::NAN,
        phi: 0.0,
    });
    assert!(sim
        .step_actions(&[AgentAction::Planner, bad, AgentAction::Planner])
        .is_err());
    assert_eq!(sim.to_bytes(), before);
}
