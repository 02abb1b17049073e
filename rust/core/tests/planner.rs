//! The IDC planner against the car, the world and the simulator.

use coopsearch_core::config::{NeighborGuess, PlannerCost, PlannerSampling, SpawnMode};
use coopsearch_core::dynamics::{integrate, wrap_angle, Arc};
use coopsearch_core::geometry::{Obstacle, Vec2};
use coopsearch_core::grid::Grid;
use coopsearch_core::perception::Perceived;
use coopsearch_core::planner::gain::states_gain;
use coopsearch_core::planner::{
    discrete_frechet, hull_area, plan, Car, Growth, Plan, PlanInput, PlannerSettings, Rrt,
    RrtSettings, Sampler, Tree,
};
use coopsearch_core::rng::{stream_at, Stream};
use coopsearch_core::uncertainty::ScanMap;
use coopsearch_core::world::World;
use coopsearch_core::{Config, Control, Pose, Simulator};
use proptest::prelude::*;

mod common;
use common::obstacle;
use std::f64::consts::PI;

/// Agent 0 at `centre` with `neighbours` agents on a ring of 12 m around it,
/// all perceived (R = 40 m), after `warmup` standing steps.
fn scene(config: Config, neighbours: usize, centre: [f64; 2], warmup: usize) -> Simulator {
    let mut start_poses = vec![[centre[0], centre[1], 0.3]];
    for k in 0..neighbours {
        let a = 2.0 * PI * k as f64 / neighbours as f64;
        start_poses.push([centre[0] + 12.0 * a.cos(), centre[1] + 12.0 * a.sin(), a]);
    }
    let config = Config {
        n_agents: neighbours + 1,
        spawn: SpawnMode::Explicit,
        start_poses,
        neighbor_radius: Some(40.0),
        ..config
    };
    let mut sim = Simulator::new(config).unwrap();
    sim.reset(3).unwrap();
    let stand = vec![Control::default(); neighbours + 1];
    for _ in 0..warmup {
        sim.step(&stand).unwrap();
    }
    assert_eq!(sim.perceived(0).len(), neighbours);
    sim
}

fn plan_for(sim: &Simulator, agent: usize, seed: u64) -> Plan {
    let input = sim.plan_input(agent).unwrap();
    let settings = PlannerSettings::from_config(sim.config());
    plan(
        &input,
        &settings,
        &mut stream_at(seed, Stream::Planner as u64 + agent as u64),
    )
}

/// Every node is the parent's pose driven by the edge's control for the
/// edge's steps, within the car's limits, and every edge is free.
fn check_tree(tree: &Tree, world: &World, car: &Car, steps: [usize; 2]) -> Result<(), String> {
    for (k, node) in tree.nodes().iter().enumerate().skip(1) {
        let parent = tree.nodes()[node.parent].pose;
        let c = node.control;
        if !(c.v >= car.v_min && c.v <= car.v_max && c.phi.abs() <= car.phi_max) {
            return Err(format!("node {k}: control {c:?} outside the limits"));
        }
        if !(steps[0]..=steps[1]).contains(&node.steps) {
            return Err(format!("node {k}: {} steps", node.steps));
        }
        let direct = integrate(parent, c, car.dt * node.steps as f64, car.wheelbase);
        let far = (direct.x - node.pose.x)
            .abs()
            .max((direct.y - node.pose.y).abs())
            .max(wrap_angle(direct.theta - node.pose.theta).abs());
        if far > 1e-9 {
            return Err(format!(
                "node {k}: re-integrated {direct:?} vs {:?}",
                node.pose
            ));
        }
        // As the environment drives it, step by step: never stopped, same states.
        let mut from = parent;
        for (s, &state) in tree.edge_states(k).iter().enumerate() {
            let drive = world.drive(from, c, car.dt, car.wheelbase);
            if drive.blocked || drive.end != state {
                return Err(format!("node {k} step {s}: {drive:?} vs {state:?}"));
            }
            // And densely sampled, independently of the environment's checker.
            let arc = Arc::new(from, c, car.wheelbase);
            for i in 0..=50 {
                let p = arc.at(car.dt * i as f64 / 50.0).position();
                if !world.is_free(p) {
                    return Err(format!("node {k} step {s}: {p:?} is not free"));
                }
            }
            from = state;
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn tree_edges_are_car_motions_through_free_space(
        obstacles in prop::collection::vec(obstacle(), 0..8),
        root in (0.0..150.0f64, 0.0..100.0f64, -PI..PI),
        seed in 0u64..1000,
        samples in 1usize..5,
        min_steps in 1usize..4,
        extra_steps in 0usize..4,
        branch in any::<bool>(),
    ) {
        let config = Config { obstacles, ..Config::default() };
        let world = World::new(config.width, config.height, config.obstacles.clone());
        let root = Pose::new(root.0, root.1, root.2);
        prop_assume!(world.is_free(root.position()));
        let grid = Grid::new(150.0, 100.0, 20, 10);
        let sampler = Sampler::new(&grid, 150.0, 100.0, &[], PlannerSampling::Uniform);
        let car = Car::from_config(&config);
        let steps = [min_steps, min_steps + extra_steps];
        let settings = RrtSettings {
            control_samples: samples,
            duration_steps: steps,
            heading_weight: car.heading_weight(),
        };
        let mut rrt = Rrt::new(&world, car, settings);
        let mut tree = Tree::new(root);
        let growth = if branch { Growth::Branch } else { Growth::Tree };
        if !branch {
            rrt.add_extremes(&mut tree);
        }
        rrt.grow(&mut tree, &sampler, 25, growth, &mut stream_at(seed, Stream::Planner as u64));
        prop_assert!(tree.len() <= 26);
        if branch {
            for (k, n) in tree.nodes().iter().enumerate().skip(1) {
                prop_assert_eq!(n.parent, k - 1);
            }
        }
        if let Err(why) = check_tree(&tree, &world, &car, steps) {
            return Err(TestCaseError::fail(why));
        }
    }

    #[test]
    fn plans_execute_exactly_and_never_collide(
        obstacles in prop::collection::vec(obstacle(), 0..8),
        seed in 0u64..1000,
        cost in prop_oneof![Just(PlannerCost::Frechet), Just(PlannerCost::Hull), Just(PlannerCost::Uncertainty)],
        guess in prop_oneof![Just(NeighborGuess::Rrt), Just(NeighborGuess::ConstantVelocity)],
        warmup in 0usize..30,
    ) {
        let config = Config {
            obstacles,
            n_agents: 4,
            planner_cost: cost,
            neighbor_guess: guess,
            ..Config::default()
        };
        let Ok(mut sim) = Simulator::new(config) else { return Ok(()) };
        if sim.reset(seed).is_err() {
            return Ok(());
        }
        let mut rng = stream_at(seed, Stream::Controls as u64);
        for _ in 0..warmup {
            let controls = sim.random_controls(&mut rng);
            sim.step(&controls).unwrap();
        }
        for agent in 0..4 {
            let p = plan_for(&sim, agent, seed);
            prop_assert!(!p.controls.is_empty());
            prop_assert_eq!(p.chosen.len(), p.controls.len() + 1);
            prop_assert_eq!(p.chosen[0], sim.poses()[agent]);
            let (world, cfg) = (sim.world(), sim.config());
            let mut pose = p.chosen[0];
            for (k, c) in p.controls.iter().enumerate() {
                let drive = world.drive(pose, *c, cfg.dt, cfg.wheelbase);
                prop_assert!(p.chosen_index.is_none() || !drive.blocked, "step {} blocked", k);
                let want = p.chosen[k + 1];
                prop_assert!(
                    (drive.end.x - want.x).abs() <= 1e-9
                        && (drive.end.y - want.y).abs() <= 1e-9
                        && wrap_angle(drive.end.theta - want.theta).abs() <= 1e-9,
                    "step {}: {:?} vs {:?}", k, drive.end, want
                );
                pose = drive.end;
            }
        }
    }
}

#[test]
fn the_simulator_executes_a_plan_state_for_state() {
    let mut sim = scene(Config::preset("obstacles").unwrap(), 3, [100.0, 55.0], 10);
    let p = plan_for(&sim, 0, 9);
    assert!(p.chosen_index.is_some() && p.controls.len() >= 2);
    let n = sim.config().n_agents;
    for (k, c) in p.controls.iter().enumerate() {
        let mut controls = vec![Control::default(); n];
        controls[0] = *c;
        let out = sim.step(&controls).unwrap();
        assert_eq!(out.obstacle_collisions[0], 0);
        assert_eq!(sim.poses()[0], p.chosen[k + 1], "step {k}");
    }
}

#[test]
fn evaluations_are_one_per_candidate_and_guess() {
    for neighbours in [0usize, 3, 9] {
        let sim = scene(Config::default(), neighbours, [75.0, 50.0], 5);
        let p = plan_for(&sim, 0, 1);
        let d = sim.config().planner_branches;
        assert_eq!(p.candidates.len(), d, "{neighbours} neighbours");
        assert_eq!(p.guesses.len(), neighbours);
        assert_eq!(p.evaluations, d * neighbours, "{neighbours} neighbours");
        assert_eq!(p.scores.len(), d);
        // Each guess starts at the neighbour's perceived pose.
        for (g, seen) in p.guesses.iter().zip(sim.perceived(0)) {
            assert_eq!(g[0], seen.pose);
        }
        // The hull cost: one hull per candidate (and pairs for the separation term).
        let hull = Config {
            planner_cost: PlannerCost::Hull,
            planner_weight_separation: 0.0,
            ..Config::default()
        };
        let sim = scene(hull, neighbours, [75.0, 50.0], 5);
        let p = plan_for(&sim, 0, 1);
        let expected = if neighbours == 0 { 0 } else { d };
        assert_eq!(p.evaluations, expected, "hull, {neighbours} neighbours");
    }
}

#[test]
fn the_same_seed_gives_the_same_plan_in_any_order_or_thread() {
    let sim = scene(Config::preset("obstacles").unwrap(), 5, [100.0, 55.0], 8);
    let n = sim.config().n_agents;
    let forward: Vec<Plan> = (0..n).map(|i| plan_for(&sim, i, 42)).collect();
    let backward: Vec<Plan> = (0..n).rev().map(|i| plan_for(&sim, i, 42)).collect();
    let threaded: Vec<Plan> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..n)
            .map(|i| {
                let sim = &sim;
                s.spawn(move || plan_for(sim, i, 42))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for i in 0..n {
        assert_eq!(forward[i], backward[n - 1 - i]);
        assert_eq!(forward[i], threaded[i]);
    }
    assert_ne!(
        forward[0],
        plan_for(&sim, 0, 43),
        "another seed, another plan"
    );
}

#[test]
fn alone_the_chosen_branch_removes_the_most_uncertainty_per_second() {
    for (seed, warmup) in [(1u64, 0usize), (2, 12), (3, 40)] {
        let sim = scene(Config::default(), 0, [40.0, 30.0], warmup);
        let p = plan_for(&sim, 0, seed);
        let (cfg, grid) = (sim.config(), sim.grid());
        let map = sim.agent_map(0);
        let eta: Vec<f64> = (0..grid.len())
            .map(|c| map.eta(c, sim.time(), cfg.tau))
            .collect();
        // Recomputed independently from the candidates' states.
        let rates: Vec<f64> = p
            .candidates
            .iter()
            .map(|states| {
                let seconds = (states.len() - 1) as f64 * cfg.dt;
                states_gain(states, grid, &eta, cfg.sensor_radius) / grid.len() as f64 / seconds
            })
            .collect();
        for (a, b) in rates.iter().zip(&p.removal_rates) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        let chosen = rates[p.chosen_index.unwrap()];
        assert!(chosen > 0.0);
        for r in &rates {
            assert!(chosen >= *r, "chosen {chosen} < {r} (seed {seed})");
        }
        assert_eq!(p.chosen, p.candidates[p.chosen_index.unwrap()]);
    }
}

#[test]
fn neighbours_push_the_choice_away_from_their_guesses() {
    // The separation and Frechet terms only: the chosen candidate is the one
    // whose guessed neighbour is farthest.
    let config = Config {
        planner_weight_uncertainty: 0.0,
        ..Config::default()
    };
    let sim = scene(config, 3, [75.0, 50.0], 5);
    let p = plan_for(&sim, 0, 5);
    let best = p.chosen_index.unwrap();
    let points = |s: &Vec<Pose>| -> Vec<Vec2> { s.iter().map(Pose::position).collect() };
    let score = |k: usize| -> f64 {
        let c = points(&p.candidates[k]);
        let frechet = p
            .guesses
            .iter()
            .map(|g| discrete_frechet(&c, &points(g)))
            .fold(f64::INFINITY, f64::min);
        let closest = p
            .guesses
            .iter()
            .map(|g| {
                c.iter()
                    .zip(points(g))
                    .map(|(a, b)| (a - b).norm())
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(f64::INFINITY, f64::min);
        frechet / 40.0 + 10.0 * closest.min(40.0) / 40.0
    };
    for k in 0..p.candidates.len() {
        assert!((score(k) - p.scores[k]).abs() < 1e-9, "candidate {k}");
        assert!(score(best) >= score(k));
    }
}

#[test]
fn constant_velocity_guesses_go_straight_at_the_perceived_speed() {
    let config = Config {
        neighbor_guess: NeighborGuess::ConstantVelocity,
        ..Config::default()
    };
    let mut sim = scene(config, 3, [75.0, 50.0], 0);
    // Neighbours drive straight at 2 m/s for a step, so their perceived speed is 2.
    let mut controls = vec![Control { v: 2.0, phi: 0.0 }; 4];
    controls[0] = Control::default();
    sim.step(&controls).unwrap();
    let p = plan_for(&sim, 0, 1);
    let horizon = p.candidates.iter().map(|c| c.len()).max().unwrap();
    for (g, seen) in p.guesses.iter().zip(sim.perceived(0)) {
        assert_eq!(g.len(), horizon);
        let (s, c) = seen.pose.theta.sin_cos();
        for (k, pose) in g.iter().enumerate() {
            let d = 2.0 * 0.5 * k as f64;
            assert!((pose.x - (seen.pose.x + d * c)).abs() < 1e-9);
            assert!((pose.y - (seen.pose.y + d * s)).abs() < 1e-9);
        }
    }
}

#[test]
fn a_boxed_in_agent_gets_a_stop_plan() {
    // A 1 m pocket: no edge of 2 steps fits, so the plan is one standing step.
    let walls = vec![
        Obstacle::rect([8.0, 8.0], [12.0, 9.5]),
        Obstacle::rect([8.0, 10.5], [12.0, 12.0]),
        Obstacle::rect([8.0, 8.0], [9.5, 12.0]),
        Obstacle::rect([10.5, 8.0], [12.0, 12.0]),
    ];
    let config = Config {
        obstacles: walls,
        n_agents: 1,
        spawn: SpawnMode::Explicit,
        start_poses: vec![[10.0, 10.0, 0.0]],
        v_min: 1.0,
        ..Config::default()
    };
    let sim = Simulator::new(config.clone()).unwrap();
    let p = plan_for(&sim, 0, 1);
    assert_eq!(p.chosen_index, None);
    assert_eq!(p.controls.len(), 1);
    assert!(p.candidates.is_empty() && p.evaluations == 0);
    // v_min = 1: the slowest control; the plan still says where it ends.
    assert_eq!(p.controls[0].v, 1.0);
    let drive = sim
        .world()
        .drive(p.chosen[0], p.controls[0], config.dt, config.wheelbase);
    assert_eq!(drive.end, p.chosen[1]);
    // A start inside an obstacle (as a hand-made input may have) grows
    // nothing either; with v_min = 0 the plan stands still.
    let sim = Simulator::new(Config {
        v_min: 0.0,
        ..config
    })
    .unwrap();
    let input = PlanInput {
        pose: Pose::new(10.0, 8.5, 0.0),
        ..sim.plan_input(0).unwrap()
    };
    let settings = PlannerSettings::from_config(sim.config());
    let p = plan(&input, &settings, &mut stream_at(1, Stream::Planner as u64));
    assert_eq!(p.chosen_index, None);
    assert_eq!(p.controls, vec![Control { v: 0.0, phi: 0.0 }]);
    assert_eq!(p.chosen, vec![input.pose, input.pose]);
}

#[test]
fn an_agent_index_out_of_range_is_an_error() {
    let sim = Simulator::new(Config::default()).unwrap();
    let err = sim.plan_input(6).unwrap_err().to_string();
    assert!(
        err.contains("agent index 6 out of range (n_agents = 6)"),
        "{err}"
    );
    assert!(sim.plan_input(5).is_ok());
}

#[test]
fn the_planner_does_not_know_the_simulator() {
    // The simulator builds the planner's input (`Simulator::plan_input`) and
    // calls the planner; no planner source names the simulator back.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src/planner");
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let code = text.lines().enumerate();
        for (k, line) in code.filter(|(_, l)| !l.trim_start().starts_with("//")) {
            for word in ["crate::sim", "Simulator", "super::super::sim"] {
                let at = path.display();
                assert!(!line.contains(word), "{at}:{}, names {word}: {line}", k + 1);
            }
        }
        files += 1;
    }
    assert!(files >= 8, "read {files} files of {}", dir.display());
}

/// The plans of agent `agent` at step 30 of `config`'s seed-3 episode.
fn plan_at_step_30(config: &Config, agent: usize) -> Plan {
    let mut sim = Simulator::new(config.clone()).unwrap();
    sim.reset(3).unwrap();
    let controls = vec![Control { v: 3.0, phi: 0.2 }; config.n_agents];
    for _ in 0..30 {
        sim.step(&controls).unwrap();
    }
    let input = sim.plan_input(agent).unwrap();
    let settings = PlannerSettings::from_config(config);
    let mut rng = stream_at(9, Stream::Planner as u64);
    plan(&input, &settings, &mut rng)
}

#[test]
fn a_threads_reused_buffers_change_no_plan() {
    // Each plan made on a fresh thread equals the same plan made after
    // other decisions on one thread (bigger and smaller grids, obstacles,
    // neighbours, another tau), whose buffers it then reuses.
    let small = Config {
        grid: [6, 4],
        n_agents: 3,
        tau: 7.0,
        ..Config::default()
    };
    let big = Config {
        grid: [40, 30],
        n_agents: 10,
        ..Config::preset("obstacles").unwrap()
    };
    let near = Config {
        neighbor_radius: Some(200.0),
        ..Config::default()
    };
    let cases = [(Config::default(), 0), (small, 1), (big, 2), (near, 4)];
    let fresh: Vec<Plan> = cases
        .iter()
        .map(|(c, a)| {
            let (c, a) = (c.clone(), *a);
            std::thread::spawn(move || plan_at_step_30(&c, a))
                .join()
                .unwrap()
        })
        .collect();
    let reused = std::thread::spawn(move || {
        cases
            .iter()
            .rev()
            .chain(cases.iter())
            .map(|(c, a)| plan_at_step_30(c, *a))
            .collect::<Vec<_>>()
    })
    .join()
    .unwrap();
    let n = fresh.len();
    for k in 0..n {
        assert_eq!(reused[n + k], fresh[k], "case {k}");
        assert_eq!(reused[n - 1 - k], fresh[k], "case {k}");
    }
    assert!(fresh.iter().any(|p| !p.guesses.is_empty()));
}

#[test]
fn importance_sampling_follows_the_agents_map() {
    // A 4 x 2 grid whose cells were last scanned at distinct times.
    let grid = Grid::new(40.0, 20.0, 4, 2);
    let mut map = ScanMap::new(8);
    let (t, tau) = (20.0, 10.0);
    for (c, last) in [
        (0, 19.0),
        (1, 5.0),
        (2, 15.0),
        (3, 10.0),
        (5, 18.0),
        (6, 12.0),
        (7, 17.0),
    ] {
        map.mark(c, last);
    }
    let eta: Vec<f64> = (0..8).map(|c| map.eta(c, t, tau)).collect();
    let sampler = Sampler::new(&grid, 40.0, 20.0, &eta, PlannerSampling::Importance);
    let mut rng = stream_at(17, Stream::Planner as u64);
    let n = 20_000;
    let mut counts = [0usize; 8];
    for _ in 0..n {
        let pose = sampler.sample(&mut rng);
        counts[grid.cell_of(pose.position())] += 1;
    }
    let total: f64 = eta.iter().sum();
    let chi2: f64 = counts
        .iter()
        .zip(&eta)
        .map(|(&o, w)| {
            let e = n as f64 * w / total;
            (o as f64 - e).powi(2) / e
        })
        .sum();
    // 7 degrees of freedom, 0.999 quantile.
    assert!(chi2 < 24.322, "chi-square {chi2}, counts {counts:?}");
}

#[test]
fn frechet_and_hull_by_hand() {
    let p = |v: &[(f64, f64)]| -> Vec<Vec2> { v.iter().map(|&(x, y)| Vec2::new(x, y)).collect() };
    // Parallel lines 3 apart, one twice as finely sampled.
    let a = p(&[(0.0, 0.0), (2.0, 0.0), (4.0, 0.0)]);
    let b = p(&[(0.0, 3.0), (1.0, 3.0), (2.0, 3.0), (3.0, 3.0), (4.0, 3.0)]);
    assert!((discrete_frechet(&a, &b) - 10f64.sqrt()).abs() < 1e-12);
    assert_eq!(hull_area(&[a, b].concat()), 12.0);
    assert_eq!(hull_area(&p(&[(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)])), 0.0);
}

#[test]
fn odd_inputs_never_panic() {
    let base = Simulator::new(Config::default()).unwrap();
    let config = base.config().clone();
    let weird_poses = [
        Pose::new(f64::NAN, 50.0, 0.0),
        Pose::new(-5.0, 50.0, 0.0),
        Pose::new(150.0, 100.0, PI),
        Pose::new(75.0, 50.0, f64::INFINITY),
    ];
    let perceived = [
        Perceived {
            agent: 1,
            pose: Pose::new(f64::NAN, 1.0, 0.0),
            speed: f64::NAN,
            distance: 1.0,
        },
        Perceived {
            agent: 2,
            pose: Pose::new(-30.0, 400.0, 2.0),
            speed: -4.0,
            distance: 1.0,
        },
    ];
    let empty_map = ScanMap::new(0);
    let odd_settings = [
        PlannerSettings::from_config(&config),
        PlannerSettings {
            nodes: 0,
            branches: 0,
            control_samples: 0,
            duration_steps: [0, 0],
            guess_nodes: 0,
            ..PlannerSettings::from_config(&config)
        },
        PlannerSettings {
            duration_steps: [5, 1],
            cost: PlannerCost::Hull,
            neighbor_guess: NeighborGuess::ConstantVelocity,
            weight_frechet: f64::NAN,
            ..PlannerSettings::from_config(&config)
        },
    ];
    let odd_config = Config {
        phi_max: 0.0,
        v_min: 2.0,
        v_max: 2.0,
        ..config.clone()
    };
    for cfg in [&config, &odd_config] {
        for pose in weird_poses {
            for map in [base.agent_map(0), &empty_map] {
                for settings in &odd_settings {
                    let input = PlanInput {
                        config: cfg,
                        world: base.world(),
                        grid: base.grid(),
                        pose,
                        last_control: Control {
                            v: f64::NAN,
                            phi: f64::NAN,
                        },
                        map,
                        perceived: &perceived,
                        time: f64::NAN,
                        // A prior that matches no grid and holds NaN and infinities.
                        prior: Some(&[f64::NAN, f64::INFINITY, -1.0]),
                    };
                    let p = plan(&input, settings, &mut stream_at(1, Stream::Planner as u64));
                    assert!(!p.controls.is_empty());
                    assert_eq!(p.chosen.len(), p.controls.len() + 1);
                }
            }
        }
    }
}

// --- The paper variant (`planner_variant = "paper"`): one test per departure it turns off. ---

fn paper(config: Config) -> Config {
    Config {
        planner_variant: coopsearch_core::PlannerVariant::Paper,
        ..config
    }
}

#[test]
fn the_paper_scores_by_the_nearest_guess_frechet_distance_alone() {
    let sim = scene(paper(Config::default()), 3, [75.0, 50.0], 0);
    for seed in 0..10 {
        let p = plan_for(&sim, 0, seed);
        assert_eq!(p.guesses.len(), 3);
        // J_k = min_j Frechet(P_k, Q_j) in metres: no rate, no separation, no weight.
        for (k, candidate) in p.candidates.iter().enumerate() {
            let points: Vec<Vec2> = candidate.iter().map(Pose::position).collect();
            let nearest = p
                .guesses
                .iter()
                .map(|g| {
                    discrete_frechet(&points, &g.iter().map(Pose::position).collect::<Vec<_>>())
                })
                .fold(f64::INFINITY, f64::min);
            assert_eq!(p.scores[k], nearest, "seed {seed}, candidate {k}");
        }
        let best = p.scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let first_best = p.scores.iter().position(|&s| s == best);
        assert_eq!(
            p.chosen_index, first_best,
            "seed {seed}: argmax, first on ties"
        );
        // Weights do not enter the paper's rule.
        let heavy = Config {
            planner_weight_uncertainty: 1000.0,
            planner_weight_separation: 1000.0,
            planner_weight_frechet: 0.001,
            ..sim.config().clone()
        };
        let input = sim.plan_input(0).unwrap();
        let weighted = plan(
            &input,
            &PlannerSettings::from_config(&heavy),
            &mut stream_at(seed, Stream::Planner as u64),
        );
        assert_eq!(weighted, p);
    }
}

#[test]
fn the_paper_hull_cost_is_the_area_of_the_candidate_and_all_guesses() {
    let config = paper(Config {
        planner_cost: PlannerCost::Hull,
        ..Config::default()
    });
    let sim = scene(config, 2, [75.0, 50.0], 0);
    let p = plan_for(&sim, 0, 4);
    let guessed: Vec<Vec2> = p.guesses.iter().flatten().map(Pose::position).collect();
    for (k, candidate) in p.candidates.iter().enumerate() {
        let mut points: Vec<Vec2> = candidate.iter().map(Pose::position).collect();
        points.extend(&guessed);
        let area = hull_area(&points);
        assert!(
            (p.scores[k] - area).abs() <= 1e-9 * area.max(1.0),
            "candidate {k}"
        );
    }
}

#[test]
fn alone_the_paper_drives_its_first_randomly_selected_branch() {
    // Nobody perceived: the paper has no rule; every J_k ties at 0 and the first
    // of the randomly selected branches is driven (the tuned planner ranks by rate).
    let sim = scene(paper(Config::default()), 0, [75.0, 50.0], 0);
    let mut chosen_ends = std::collections::BTreeSet::new();
    for seed in 0..20 {
        let p = plan_for(&sim, 0, seed);
        assert!(p.scores.iter().all(|&s| s == 0.0));
        assert_eq!(p.chosen_index, Some(0));
        assert_eq!(p.chosen, p.candidates[0]);
        assert_eq!(p.evaluations, 0);
        let end = p.chosen.last().unwrap();
        chosen_ends.insert(((end.x * 1e6) as i64, (end.y * 1e6) as i64));
    }
    assert!(
        chosen_ends.len() >= 15,
        "random branches: {} distinct",
        chosen_ends.len()
    );
    // The tuned planner picks the best rate instead.
    let tuned = plan_for(&scene(Config::default(), 0, [75.0, 50.0], 0), 0, 0);
    let best = tuned
        .removal_rates
        .iter()
        .cloned()
        .fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(tuned.removal_rates[tuned.chosen_index.unwrap()], best);
}

#[test]
fn the_paper_has_no_extreme_root_edges() {
    // One node: the tuned tree starts with the three extreme edges (full left,
    // straight, full right at v_max); the paper's grows one random edge.
    let one = |c: Config| Config {
        planner_nodes: 1,
        ..c
    };
    let sim = scene(one(Config::default()), 0, [75.0, 50.0], 0);
    let cfg = sim.config().clone();
    for seed in 0..10 {
        let tuned = plan_for(&sim, 0, seed);
        assert_eq!(tuned.candidates.len(), 3);
        let u = tuned.controls[0];
        assert!(
            u.v == cfg.v_max && (u.phi.abs() == cfg.phi_max || u.phi == 0.0),
            "{u:?}"
        );
    }
    let sim = scene(paper(one(Config::default())), 0, [75.0, 50.0], 0);
    for seed in 0..10 {
        let p = plan_for(&sim, 0, seed);
        assert_eq!(p.candidates.len(), 1);
        let u = p.controls[0];
        assert!(
            u.v < cfg.v_max && u.phi.abs() < cfg.phi_max,
            "seed {seed}: {u:?}"
        );
    }
}

#[test]
fn the_paper_keeps_dead_end_candidates() {
    // Nose-on to the east wall, 9 m away: many branches end where no arc can
    // turn away in time. The tuned planner never offers them while a live end
    // exists; the paper's random selection does.
    let config = Config {
        n_agents: 1,
        spawn: SpawnMode::Explicit,
        start_poses: vec![[141.0, 50.0, 0.0]],
        ..Config::default()
    };
    let dead_ends = |config: Config| -> usize {
        let sim = Simulator::new(config).unwrap();
        let car = Car::from_config(sim.config());
        let mut rrt = Rrt::new(
            sim.world(),
            car,
            RrtSettings {
                control_samples: 1,
                duration_steps: sim.config().planner_duration_steps,
                heading_weight: car.heading_weight(),
            },
        );
        (0..30)
            .map(|seed| {
                let p = plan_for(&sim, 0, seed);
                p.candidates
                    .iter()
                    .filter(|c| !rrt.is_live(*c.last().unwrap()))
                    .count()
            })
            .sum()
    };
    assert_eq!(dead_ends(config.clone()), 0);
    assert!(dead_ends(paper(config)) > 0);
}

#[test]
fn the_paper_grows_guesses_of_l_nodes() {
    // One step per edge: a guess of k nodes has k + 1 states (open field).
    let config = Config {
        planner_duration_steps: [1, 1],
        planner_nodes: 9,
        guess_nodes: 3,
        ..Config::default()
    };
    let tuned = plan_for(&scene(config.clone(), 2, [75.0, 50.0], 0), 0, 1);
    assert!(tuned.guesses.iter().all(|g| g.len() == 4));
    let p = plan_for(&scene(paper(config), 2, [75.0, 50.0], 0), 0, 1);
    assert!(p.guesses.iter().all(|g| g.len() == 10));
}

#[test]
fn the_paper_variant_needs_one_of_the_papers_costs() {
    let err = Config::from_json(r#"{"planner_variant": "paper", "planner_cost": "uncertainty"}"#)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("planner_cost") && err.contains("frechet"),
        "{err}"
    );
    let err = Config::from_json(r#"{"planner_variant": "literal"}"#)
        .unwrap_err()
        .to_string();
    assert!(err.contains("planner_variant"), "{err}");
}
