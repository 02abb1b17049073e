//! Reverse driving (`v_min < 0`): exact arcs backwards, reverse edges in the
//! planner only when allowed, and every policy backing a car out of a wall
//! it faces.

use coopsearch_core::action::ActionMode;
use coopsearch_core::config::{PlannerSampling, SpawnMode};
use coopsearch_core::dynamics::Arc;
use coopsearch_core::grid::Grid;
use coopsearch_core::planner::{Car, Growth, Rrt, RrtSettings, Sampler};
use coopsearch_core::rng::{stream_at, Stream};
use coopsearch_core::rollout::{run_episode, Driver};
use coopsearch_core::world::World;
use coopsearch_core::{Config, Control, Pose, Simulator};
use proptest::prelude::*;

/// The car's equations integrated numerically (classic Runge-Kutta, small steps).
fn integrate(start: Pose, control: Control, wheelbase: f64, t: f64, steps: usize) -> Pose {
    let f = |s: [f64; 3]| {
        [
            control.v * s[2].cos(),
            control.v * s[2].sin(),
            control.v * control.phi.tan() / wheelbase,
        ]
    };
    let h = t / steps as f64;
    let mut s = [start.x, start.y, start.theta];
    let add =
        |a: [f64; 3], b: [f64; 3], k: f64| [a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2]];
    for _ in 0..steps {
        let k1 = f(s);
        let k2 = f(add(s, k1, 0.5 * h));
        let k3 = f(add(s, k2, 0.5 * h));
        let k4 = f(add(s, k3, h));
        for i in 0..3 {
            s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    Pose::new(s[0], s[1], s[2])
}

fn angle_gap(a: f64, b: f64) -> f64 {
    coopsearch_core::dynamics::wrap_angle(a - b).abs()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn backward_arcs_are_exact(
        v in -5.0..5.0f64,
        phi in -0.6..0.6f64,
        theta in -std::f64::consts::PI..std::f64::consts::PI,
        t in 0.01..4.0f64,
    ) {
        let start = Pose::new(50.0, 40.0, theta);
        let control = Control { v, phi };
        let closed = Arc::new(start, control, 2.5).at(t);
        let numeric = integrate(start, control, 2.5, t, 4000);
        prop_assert!((closed.x - numeric.x).abs() < 1e-9, "{closed:?} {numeric:?}");
        prop_assert!((closed.y - numeric.y).abs() < 1e-9, "{closed:?} {numeric:?}");
        prop_assert!(angle_gap(closed.theta, numeric.theta) < 1e-9, "{closed:?} {numeric:?}");
        // Backwards retraces forwards: reversing from the end comes back to the start.
        let back = Arc::new(closed, Control { v: -v, phi }, 2.5).at(t);
        prop_assert!((back.x - start.x).abs() < 1e-9 && (back.y - start.y).abs() < 1e-9);
        prop_assert!(angle_gap(back.theta, start.theta) < 1e-9);
    }
}

#[test]
fn sampled_backward_positions_are_those_of_the_closed_form() {
    for (v, phi) in [(-5.0, 0.6), (-2.0, -0.3), (-4.0, 0.0)] {
        let arc = Arc::new(Pose::new(30.0, 30.0, 1.0), Control { v, phi }, 2.5);
        for (k, p) in arc.positions_every(0.125, 8).enumerate() {
            let at = arc.at(0.125 * (k + 1) as f64);
            assert!((p - at.position()).norm() < 1e-12, "{v} {phi} {k}");
        }
        // A reversing car stops at the wall behind it.
        let world = World::new(100.0, 100.0, vec![]);
        let drive = world.drive(
            Pose::new(1.0, 50.0, 0.0),
            Control { v: -4.0, phi: 0.0 },
            1.0,
            2.5,
        );
        assert!(
            drive.blocked && drive.end.x >= 0.0 && drive.end.x < 1e-6,
            "{drive:?}"
        );
        assert!((drive.time - 0.25).abs() < 1e-6);
    }
}

/// The controls of every edge of trees grown for `car` from a few poses.
fn tree_speeds(car: Car) -> Vec<f64> {
    let world = World::new(150.0, 100.0, vec![]);
    let settings = RrtSettings {
        control_samples: 2,
        duration_steps: [2, 4],
        heading_weight: car.heading_weight(),
    };
    let grid = Grid::new(150.0, 100.0, 20, 10);
    let sampler = Sampler::new(&grid, 150.0, 100.0, &[], PlannerSampling::Uniform);
    let mut rrt = Rrt::new(&world, car, settings);
    let mut speeds = Vec::new();
    for seed in 0..4 {
        let mut rng = stream_at(seed, Stream::Planner as u64);
        let mut tree = coopsearch_core::planner::Tree::new(Pose::new(75.0, 50.0, 0.3));
        rrt.add_extremes(&mut tree);
        rrt.grow(&mut tree, &sampler, 30, Growth::Tree, &mut rng);
        speeds.extend(tree.nodes()[1..].iter().map(|n| n.control.v));
    }
    speeds
}

#[test]
fn the_planner_grows_reverse_edges_only_when_allowed() {
    let forward = Car::from_config(&Config::default());
    assert!(tree_speeds(forward).iter().all(|&v| v >= 0.0));
    let both = Car {
        v_min: -forward.v_max,
        ..forward
    };
    let speeds = tree_speeds(both);
    let backwards = speeds.iter().filter(|&&v| v < 0.0).count();
    // Uniform speeds over [-5, 5] m/s and three reverse extremes per tree.
    assert!(
        backwards >= 12 && backwards < speeds.len(),
        "{backwards} of {}",
        speeds.len()
    );
    // A car nose-on to a wall is live only when it can back away.
    let pinned = Pose::new(149.5, 50.0, 0.0);
    let world = World::new(150.0, 100.0, vec![]);
    let settings = RrtSettings {
        control_samples: 1,
        duration_steps: [2, 4],
        heading_weight: forward.heading_weight(),
    };
    assert!(!Rrt::new(&world, forward, settings).is_live(pinned));
    assert!(Rrt::new(&world, both, settings).is_live(pinned));
}

/// One agent nose-on to the right wall, 0.5 m from it (it cannot turn away
/// forwards: its tightest circle has a radius of 3.65 m).
fn pinned(v_min: f64) -> Config {
    Config {
        n_agents: 1,
        n_targets: 2,
        v_min,
        max_steps: 30,
        spawn: SpawnMode::Explicit,
        start_poses: vec![[149.5, 50.0, 0.0]],
        ..Config::default()
    }
}

#[test]
fn every_policy_backs_a_pinned_car_out_when_it_can_reverse() {
    for name in ["idc", "random", "lawnmower", "greedy"] {
        for (v_min, escapes) in [(-5.0, true), (0.0, false)] {
            let config = pinned(v_min);
            let mut sim = Simulator::new(config.clone()).unwrap();
            let mut driver = Driver::named(name, &config, ActionMode::Hybrid).unwrap();
            run_episode(&mut sim, &mut driver, 4).unwrap();
            let pose = sim.poses()[0];
            let moved = sim.metrics().distance[0];
            if escapes {
                assert!(
                    pose.x < 144.0 && moved > 5.0,
                    "{name}: {pose:?} after {moved} m"
                );
                assert!(
                    sim.metrics().obstacle_collisions <= 1,
                    "{name}: {} wall hits",
                    sim.metrics().obstacle_collisions
                );
            } else {
                // Without reverse it cannot leave the wall.
                assert!(pose.x > 145.0, "{name} without reverse: {pose:?}");
            }
        }
    }
}

#[test]
fn reverse_episodes_are_deterministic_and_keep_the_limits() {
    let config = Config {
        v_min: -5.0,
        max_steps: 60,
        ..Config::default()
    };
    for name in ["idc", "random", "lawnmower", "greedy"] {
        let mut a = Simulator::new(config.clone()).unwrap();
        let mut b = Simulator::new(config.clone()).unwrap();
        run_episode(
            &mut a,
            &mut Driver::named(name, &config, ActionMode::Hybrid).unwrap(),
            2,
        )
        .unwrap();
        run_episode(
            &mut b,
            &mut Driver::named(name, &config, ActionMode::Hybrid).unwrap(),
            2,
        )
        .unwrap();
        assert_eq!(a.to_bytes(), b.to_bytes(), "{name}");
        // The state of a reversing episode reads back (controls below 0 are in range).
        Simulator::from_bytes(&a.to_bytes()).unwrap();
        for pose in a.poses() {
            assert!(a.world().is_free(pose.position()));
        }
    }
    let err = Config::from_json(r#"{"v_min": -6}"#)
        .unwrap_err()
        .to_string();
    assert!(err.contains("v_min") && err.contains("-v_max"), "{err}");
}
