//! The stepping core against hand-computed outcomes.

use coopsearch_core::config::{MapSharing, SpawnMode};
use coopsearch_core::grid::Grid;
use coopsearch_core::observation;
use coopsearch_core::{Config, Control, Simulator};

fn explicit(poses: &[[f64; 3]], base: Config) -> Config {
    Config {
        n_agents: poses.len(),
        spawn: SpawnMode::Explicit,
        start_poses: poses.to_vec(),
        ..base
    }
}

fn started(config: Config, seed: u64) -> Simulator {
    let mut sim = Simulator::new(config).unwrap();
    sim.reset(seed).unwrap();
    sim
}

fn controls(pairs: &[(f64, f64)]) -> Vec<Control> {
    pairs.iter().map(|&(v, phi)| Control { v, phi }).collect()
}

fn summary(sim: &Simulator) -> std::collections::HashMap<&'static str, f64> {
    sim.metrics().summary().into_iter().collect()
}

#[test]
fn wall_stops_the_agent_and_counts_one_obstacle_collision() {
    let config = explicit(
        &[[148.0, 50.0, 0.0]],
        Config {
            n_targets: 0,
            ..Config::default()
        },
    );
    let mut sim = started(config, 0);
    let out = sim.step(&controls(&[(5.0, 0.0)])).unwrap();
    let pose = sim.poses()[0];
    assert!(pose.x <= 150.0 && pose.x > 150.0 - 1e-6, "{pose:?}");
    assert_eq!(out.obstacle_collisions, vec![1]);
    assert_eq!(out.terms[0].obstacle_collision, -0.1);
    assert_eq!(summary(&sim)["obstacle_collisions"], 1.0);
    // Driving on into the wall is another collision; turning back is free.
    let out = sim.step(&controls(&[(5.0, 0.0)])).unwrap();
    assert_eq!(out.obstacle_collisions, vec![1]);
    assert!((sim.metrics().distance[0] - 2.0).abs() < 1e-6);
}

#[test]
fn obstacle_preset_stops_agents_outside_obstacles() {
    let base = Config {
        n_targets: 0,
        ..Config::preset("obstacles").unwrap()
    };
    // Heading east into the circle of radius 8 centred at (40, 65).
    let config = explicit(&[[30.0, 65.0, 0.0]], base);
    let mut sim = started(config, 0);
    let out = sim.step(&controls(&[(5.0, 0.0)])).unwrap();
    assert_eq!(out.obstacle_collisions, vec![1]);
    assert!(
        (sim.poses()[0].x - 32.0).abs() < 1e-6,
        "{:?}",
        sim.poses()[0]
    );
}

#[test]
fn scanned_cells_are_the_union_along_the_arc() {
    // 1 m cells, r = 1: from (x.5, 5) a sensor sees cells (x, 4) and (x, 5) only.
    let base = Config {
        width: 20.0,
        height: 10.0,
        grid: [20, 10],
        sensor_radius: 1.0,
        dt: 1.0,
        n_targets: 0,
        ..Config::default()
    };
    let mut sim = started(explicit(&[[2.5, 5.0, 0.0]], base), 0);
    sim.step(&controls(&[(4.0, 0.0)])).unwrap();
    let last = &sim.global_map().last_scan;
    let scanned: Vec<(usize, usize)> = (0..200)
        .filter(|&c| last[c].is_finite())
        .map(|c| (c % 20, c / 20))
        .collect();
    let mut expected: Vec<(usize, usize)> = (2..=6).flat_map(|x| [(x, 4), (x, 5)]).collect();
    expected.sort_by_key(|&(x, y)| (y, x));
    assert_eq!(scanned, expected);
    // Sampled at t = 0 (reset), 0.25, 0.5, 0.75 and 1.0 at x = 2.5 ... 6.5.
    for (x, t) in [(2, 0.0), (3, 0.25), (4, 0.5), (5, 0.75), (6, 1.0)] {
        assert_eq!(last[5 * 20 + x], t, "cell ({x}, 5)");
    }
    assert_eq!(summary(&sim)["coverage"], 10.0 / 200.0);
}

#[test]
fn contacts_count_once_per_approach() {
    // Two cars in a row heading west, 4 m apart: approach, stay, separate, approach.
    let base = Config {
        n_targets: 0,
        dt: 1.0,
        ..Config::default()
    };
    let mut sim = started(
        explicit(
            &[
                [50.0, 50.0, std::f64::consts::PI],
                [54.0, 50.0, std::f64::consts::PI],
            ],
            base,
        ),
        0,
    );
    let steps = [
        [(0.0, 0.0), (3.0, 0.0)], // gap 1 m: contact
        [(1.0, 0.0), (1.0, 0.0)], // stays 1 m: same contact
        [(4.0, 0.0), (0.0, 0.0)], // gap 5 m: separated
        [(0.0, 0.0), (4.5, 0.0)], // gap 0.5 m: a second contact
    ];
    let mut counts = Vec::new();
    for pairs in steps {
        let out = sim.step(&controls(&pairs)).unwrap();
        counts.push(out.agent_collisions.clone());
    }
    assert_eq!(counts, vec![vec![1, 1], vec![0, 0], vec![0, 0], vec![1, 1]]);
    assert_eq!(summary(&sim)["agent_collisions"], 2.0);
}

#[test]
fn uncertainty_reward_is_shared_between_agents_scanning_the_same_cell() {
    let base = Config {
        n_targets: 0,
        tau: 10.0,
        ..Config::default()
    };
    let grid = Grid::new(150.0, 100.0, 20, 10);
    let mut footprint = 0usize;
    grid.for_cells_within(
        coopsearch_core::geometry::Vec2::new(75.0, 50.0),
        20.0,
        |_| footprint += 1,
    );
    // Standing still: each of the 4 instants rescans the footprint after
    // h = 0.125 s, removing 1 - exp(-h / tau) per cell.
    let per_instant = footprint as f64 * (1.0 - (-0.125f64 / 10.0).exp()) / 200.0;

    let mut alone = started(explicit(&[[75.0, 50.0, 0.0]], base.clone()), 0);
    let solo = alone.step(&controls(&[(0.0, 0.0)])).unwrap();
    assert!((solo.terms[0].uncertainty - 4.0 * per_instant).abs() < 1e-14);

    let mut pair = started(
        explicit(&[[75.0, 50.0, 0.0], [75.0, 50.0, 1.0]], base.clone()),
        0,
    );
    let shared = pair.step(&controls(&[(0.0, 0.0), (0.0, 0.0)])).unwrap();
    for i in 0..2 {
        assert!((shared.terms[i].uncertainty - 2.0 * per_instant).abs() < 1e-14);
    }

    // Partly overlapping footprints: the team total is what the global map lost.
    let mut apart = started(
        explicit(&[[60.0, 50.0, 0.0], [80.0, 50.0, 0.0]], base.clone()),
        0,
    );
    let before = apart.global_map().clone();
    let out = apart.step(&controls(&[(5.0, 0.0), (0.0, 0.0)])).unwrap();
    let team: f64 = out.terms.iter().map(|t| t.uncertainty).sum();
    assert!(team > 0.0);
    let team_mode = Config {
        reward_mode: coopsearch_core::RewardMode::Team,
        ..base
    };
    let mut apart_team = started(
        explicit(&[[60.0, 50.0, 0.0], [80.0, 50.0, 0.0]], team_mode),
        0,
    );
    let out_team = apart_team
        .step(&controls(&[(5.0, 0.0), (0.0, 0.0)]))
        .unwrap();
    assert_eq!(out_team.rewards, vec![team, team]);
    assert_eq!(out_team.terms, out.terms);
    assert!(before.last_scan.iter().filter(|t| t.is_finite()).count() > 0);
}

#[test]
fn metrics_of_a_standing_agent_match_closed_form() {
    // Cells outside the footprint stay at eta = 1; cells inside are rescanned
    // every h = dt / 4, so over each gap int eta = h - tau (1 - exp(-h / tau)).
    let tau = 2.0;
    let base = Config {
        n_targets: 0,
        tau,
        max_steps: 10,
        ..Config::default()
    };
    let mut sim = started(explicit(&[[75.0, 50.0, 0.0]], base), 0);
    for _ in 0..10 {
        sim.step(&controls(&[(0.0, 0.0)])).unwrap();
    }
    let inside = sim
        .global_map()
        .last_scan
        .iter()
        .filter(|t| t.is_finite())
        .count() as f64;
    let h: f64 = 0.125;
    let decay = (-h / tau).exp();
    let i1 = h - tau * (1.0 - decay);
    let i2 = h - 2.0 * tau * (1.0 - decay) + 0.5 * tau * (1.0 - decay * decay);
    let (m_in, var_in) = (i1 / h, i2 / h - (i1 / h).powi(2));
    let s = summary(&sim);
    let expected_mean = (inside * m_in + (200.0 - inside)) / 200.0;
    assert!(
        (s["mean_uncertainty"] - expected_mean).abs() < 1e-12,
        "{} {expected_mean}",
        s["mean_uncertainty"]
    );
    assert!((s["uncertainty_variance"] - inside * var_in / 200.0).abs() < 1e-12);
    // The footprint was just rescanned at the step's last instant: eta = 0 there.
    let expected_final = (200.0 - inside) / 200.0;
    assert!((s["final_mean_uncertainty"] - expected_final).abs() < 1e-12);
    assert_eq!(s["time"], 5.0);
    assert!(sim.is_truncated());
    assert!(sim.step(&controls(&[(0.0, 0.0)])).is_err());
}

#[test]
fn target_detection_rewards_strength_and_streams_are_independent() {
    let base = Config {
        n_targets: 1,
        tau_target: 4.0,
        ..Config::default()
    };
    let target = started(base.clone(), 9).targets()[0];
    // Same seed, other spawn mode: the target does not move.
    let mut sim = started(explicit(&[[target.x, target.y, 0.0]], base), 9);
    assert_eq!(sim.targets()[0], target);
    assert_eq!(summary(&sim)["targets_detected"], 1.0);
    let out = sim.step(&controls(&[(0.0, 0.0)])).unwrap();
    assert_eq!(out.detections, vec![(0, 0)]);
    let per_instant = 1.0 - (-0.125f64 / 4.0).exp();
    assert!((out.terms[0].target - 4.0 * per_instant).abs() < 1e-14);
    assert_eq!(summary(&sim)["mean_time_to_first_detection"], 0.0);
}

#[test]
fn perceived_map_sharing_marks_neighbour_footprints() {
    let poses = [[30.0, 50.0, 0.0], [45.0, 50.0, 0.0]];
    let mut maps = Vec::new();
    for sharing in [MapSharing::None, MapSharing::Perceived, MapSharing::Global] {
        let config = explicit(
            &poses,
            Config {
                n_targets: 0,
                map_sharing: sharing,
                ..Config::default()
            },
        );
        let mut sim = started(config, 0);
        sim.step(&controls(&[(0.0, 0.0), (0.0, 0.0)])).unwrap();
        let known = |i: usize| {
            sim.agent_map(i)
                .last_scan
                .iter()
                .filter(|t| t.is_finite())
                .count()
        };
        maps.push((
            known(0),
            sim.global_map()
                .last_scan
                .iter()
                .filter(|t| t.is_finite())
                .count(),
        ));
    }
    let (own_only, global) = maps[0];
    assert!(own_only < global, "agent 0 alone knows less than the union");
    assert_eq!(
        maps[1].0, global,
        "perceiving the neighbour marks its footprint"
    );
    assert_eq!(maps[2].0, global);
}

#[test]
fn observation_holds_own_map_eta_and_neighbours() {
    let poses = [[30.0, 50.0, 0.0], [40.0, 50.0, 0.5]];
    let mut sim = started(
        explicit(
            &poses,
            Config {
                n_targets: 0,
                ..Config::default()
            },
        ),
        0,
    );
    sim.step(&controls(&[(2.0, 0.1), (0.0, 0.0)])).unwrap();
    let layout = observation::obs_layout(&sim);
    let obs = observation::observations(&sim);
    let dim = observation::obs_dim(&sim);
    assert_eq!(obs.len(), 2 * dim);
    let part = |name: &str| layout.iter().find(|p| p.name == name).unwrap().clone();
    let map = part("own_map");
    let t = sim.time();
    for c in 0..200 {
        let expected =
            coopsearch_core::uncertainty::eta(t, sim.agent_map(0).last_scan[c], 10.0) as f32;
        assert_eq!(obs[map.start + c], expected);
    }
    let nb = part("neighbors");
    let me = sim.poses()[0];
    let other = sim.poses()[1];
    assert_eq!(obs[nb.start], 1.0);
    assert_eq!(obs[nb.start + 1], ((other.x - me.x) / 20.0) as f32);
    assert_eq!(obs[nb.start + 6], 0.0, "only one neighbour slot filled");
    let (low, high) = observation::obs_bounds(&sim);
    assert!(obs
        .iter()
        .enumerate()
        .all(|(k, &v)| v >= low[k % dim] && v <= high[k % dim]));
}

#[test]
fn same_seed_same_episode_bit_for_bit() {
    use coopsearch_core::rng::{stream, Stream};
    let config = Config {
        n_agents: 10,
        sigma: 4.0,
        sigma_heading: 0.1,
        ..Config::default()
    };
    let run = |seed: u64| {
        let mut sim = started(config.clone(), seed);
        let mut rng = stream(5, Stream::Controls);
        let mut rewards = Vec::new();
        while !sim.is_done() {
            let c = sim.random_controls(&mut rng);
            rewards.push(sim.step(&c).unwrap().rewards);
        }
        (sim.to_bytes(), rewards, observation::observations(&sim))
    };
    let (a, b) = (run(3), run(3));
    assert_eq!(a, b);
    assert_ne!(a.0, run(4).0);
}

#[test]
fn rejected_steps_change_nothing() {
    let mut sim = started(Config::default(), 1);
    sim.step(&controls(&[(1.0, 0.0); 6])).unwrap();
    let before = sim.to_bytes();
    for bad in [
        controls(&[(1.0, 0.0); 5]),
        controls(&[(6.0, 0.0); 6]),
        controls(&[(1.0, 0.7); 6]),
        controls(&[(f64::NAN, 0.0); 6]),
        controls(&[(-0.5, 0.0); 6]),
    ] {
        assert!(sim.step(&bad).is_err());
        assert_eq!(sim.to_bytes(), before);
    }
    let mut fresh = Simulator::new(Config::default()).unwrap();
    let err = fresh.step(&controls(&[(1.0, 0.0); 6])).unwrap_err();
    assert!(err.to_string().contains("before reset"));
}

#[test]
fn state_round_trips_through_bytes() {
    let mut sim = started(
        Config {
            sigma: 2.0,
            ..Config::default()
        },
        2,
    );
    let c = controls(&[(3.0, 0.2); 6]);
    sim.step(&c).unwrap();
    let mut copy = Simulator::from_bytes(&sim.to_bytes()).unwrap();
    for _ in 0..20 {
        assert_eq!(sim.step(&c).unwrap(), copy.step(&c).unwrap());
    }
    assert_eq!(sim.to_bytes(), copy.to_bytes());
    assert!(Simulator::from_bytes(&[1, 2, 3]).is_err());
    // With obstacles (a tagged enum in the config) and mid-episode.
    let mut with_obstacles = started(Config::preset("obstacles").unwrap(), 3);
    with_obstacles.step(&c).unwrap();
    let mut copy = Simulator::from_bytes(&with_obstacles.to_bytes()).unwrap();
    assert_eq!(copy.world(), with_obstacles.world());
    assert_eq!(with_obstacles.step(&c).unwrap(), copy.step(&c).unwrap());
    // A truncated state is an error, not a panic.
    let bytes = with_obstacles.to_bytes();
    assert!(Simulator::from_bytes(&bytes[..bytes.len() / 2]).is_err());
}

#[test]
fn termination_when_all_targets_are_in_sight_at_the_start_comes_with_the_first_step() {
    let base = Config {
        n_targets: 1,
        terminate_on_all_detected: true,
        ..Config::default()
    };
    let target = started(base.clone(), 4).targets()[0];
    let mut sim = started(explicit(&[[target.x, target.y, 0.0]], base), 4);
    assert!(!sim.is_terminated(), "reset never ends the episode");
    sim.step(&controls(&[(0.0, 0.0)])).unwrap();
    assert!(sim.is_terminated() && sim.is_done());
    assert!(sim.step(&controls(&[(0.0, 0.0)])).is_err());
}

#[test]
fn impossible_spawn_is_a_config_error() {
    let config = Config {
        n_agents: 200,
        spawn_spacing: 50.0,
        ..Config::default()
    };
    let err = Simulator::new(config).unwrap_err();
    assert!(err.to_string().contains("spawn_spacing"), "{err}");
    let inside = explicit(&[[40.0, 65.0, 0.0]], Config::preset("obstacles").unwrap());
    assert!(Simulator::new(inside).is_err());
}

#[test]
fn sub_environments_share_one_eta_table() {
    use coopsearch_core::vector::{Autoreset, VectorSim};
    let config = Config {
        clip_actions: true,
        ..Config::default()
    };
    let venv = VectorSim::new(config, 3, Autoreset::NextStep, Some(1), 0).unwrap();
    let first = venv.env(0).unwrap().eta_table();
    for i in 1..3 {
        assert!(venv.env(i).unwrap().eta_table().shares_entries_with(first));
    }
    // a loaded state builds its own, equal table
    let loaded = Simulator::from_bytes(&venv.env(1).unwrap().to_bytes()).unwrap();
    assert!(loaded.eta_table() == first && !loaded.eta_table().shares_entries_with(first));
}
