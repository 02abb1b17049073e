//! Properties over random layouts, configs and actions.

use coopsearch_core::config::SpawnMode;
use coopsearch_core::{Config, Control, Simulator};
use proptest::prelude::*;

mod common;
use common::obstacle;

/// Control pairs in `[0, 1]^2`, mapped onto the limits.
fn unit_controls(n: usize) -> impl Strategy<Value = Vec<Vec<(f64, f64)>>> {
    prop::collection::vec(
        prop::collection::vec((0.0..=1.0f64, -1.0..=1.0f64), n),
        1..60,
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn no_agent_ever_ends_a_step_inside_a_wall_or_obstacle(
        obstacles in prop::collection::vec(obstacle(), 0..6),
        seed in 0u64..1000,
        plan in unit_controls(4),
        dt in 0.1..3.0f64,
    ) {
        let config = Config { n_agents: 4, obstacles, dt, max_steps: 100, ..Config::default() };
        let Ok(mut sim) = Simulator::new(config.clone()) else { return Ok(()) };
        sim.reset(seed).unwrap();
        for pairs in plan {
            let controls: Vec<Control> = pairs
                .iter()
                .map(|&(a, b)| Control { v: a * config.v_max, phi: b * config.phi_max })
                .collect();
            sim.step(&controls).unwrap();
            for pose in sim.poses() {
                prop_assert!(sim.world().is_free(pose.position()), "{pose:?} is not free");
            }
        }
    }

    #[test]
    fn no_config_or_action_makes_the_core_panic(
        n_agents in 0usize..12,
        n_targets in 0usize..12,
        width in prop_oneof![Just(f64::NAN), -10.0..400.0f64],
        sensor_radius in prop_oneof![Just(f64::INFINITY), -1.0..100.0f64],
        sigma in -1.0..10.0f64,
        substeps in 0usize..40,
        grid in (0usize..50, 0usize..50),
        spawn in prop_oneof![Just(SpawnMode::Random), Just(SpawnMode::Edge), Just(SpawnMode::Explicit)],
        poses in prop::collection::vec(prop::array::uniform3(-50.0..200.0f64), 0..12),
        raw in prop::collection::vec((prop_oneof![Just(f64::NAN), -10.0..10.0f64], -2.0..2.0f64), 0..12),
        steps in 0usize..5,
    ) {
        let config = Config {
            n_agents, n_targets, width, sensor_radius, sigma,
            scan_substeps: substeps, grid: [grid.0, grid.1], spawn, start_poses: poses,
            ..Config::default()
        };
        let Ok(mut sim) = Simulator::new(config) else { return Ok(()) };
        let controls: Vec<Control> = raw.iter().map(|&(v, phi)| Control { v, phi }).collect();
        let _ = sim.step(&controls);
        if sim.reset(1).is_ok() {
            for _ in 0..steps {
                let _ = sim.step(&controls);
            }
        }
        let _ = coopsearch_core::observation::observations(&sim);
        let _ = coopsearch_core::render::render(&sim);
    }
}
