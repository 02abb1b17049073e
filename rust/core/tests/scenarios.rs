//! The `hotspots` and `moving` scenarios over many seeds: clusters where they
//! are declared, the prior map, moving targets never inside an obstacle or
//! outside the area, determinism by seed, snapshots that carry the motion.

use coopsearch_core::action::ActionMode;
use coopsearch_core::config::TargetMotion;
use coopsearch_core::controllers::{
    observed_eta, observed_pose, Controller, Greedy, GreedySettings, OwnView,
};
use coopsearch_core::observation::{self, obs_dim, state};
use coopsearch_core::rng::{stream, Stream};
use coopsearch_core::sim::AgentAction;
use coopsearch_core::targets::TRAIL_LEN;
use coopsearch_core::{Config, Simulator};

fn started(config: Config, seed: u64) -> Simulator {
    let mut sim = Simulator::new(config).unwrap();
    sim.reset(seed).unwrap();
    sim
}

fn hotspots() -> Config {
    Config::preset("hotspots").unwrap()
}

fn moving(motion: TargetMotion) -> Config {
    Config {
        target_motion: motion,
        target_speed: 2.0,
        ..Config::preset("obstacles").unwrap()
    }
}

#[test]
fn hotspot_targets_lie_near_the_centres_and_the_prior_peaks_there() {
    let config = Config {
        hotspot_weight: 1.0,
        n_targets: 30,
        ..hotspots()
    };
    let spread = config.hotspot_spread;
    let (mut near, mut total) = (0, 0);
    for seed in 0..40 {
        let sim = started(config.clone(), seed);
        let centres = sim.hotspots();
        assert_eq!(centres.len(), 3);
        assert!(sim.has_prior());
        for t in sim.targets() {
            assert!(sim.world().is_free(*t));
            total += 1;
            let d = centres
                .iter()
                .map(|c| (t - c).norm())
                .fold(f64::INFINITY, f64::min);
            near += usize::from(d <= 3.0 * spread);
        }
        let prior = sim.prior();
        assert!((prior.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // The cells holding the centres carry far more than a flat share.
        for c in centres {
            let cell = sim.grid().cell_of(*c);
            assert!(prior[cell] > 3.0 / prior.len() as f64, "seed {seed}");
        }
    }
    assert!(near as f64 >= 0.97 * total as f64, "{near} of {total}");
}

#[test]
fn the_default_world_has_a_flat_prior_and_no_prior_part() {
    let sim = started(Config::default(), 3);
    assert!(!sim.has_prior());
    assert!(sim.hotspots().is_empty());
    assert!(sim.prior().iter().all(|&p| p == 1.0 / 200.0));
    let names: Vec<_> = observation::obs_layout(&sim)
        .iter()
        .map(|p| p.name)
        .collect();
    assert_eq!(
        names,
        ["own_pose", "own_map", "neighbors", "targets", "time_left"]
    );
    assert_eq!(obs_dim(&sim), 6 + 200 + 30 + 32 + 1);
    assert!(sim.target_motion().is_none());
}

#[test]
fn obs_prior_appends_the_prior_to_observations_and_state() {
    for config in [hotspots(), Config::default()] {
        let config = Config {
            obs_prior: true,
            ..config
        };
        let sim = started(config.clone(), 5);
        let layout = observation::obs_layout(&sim);
        let prior_part = layout.last().unwrap();
        assert_eq!((prior_part.name, prior_part.len), ("prior", 200));
        assert_eq!(obs_dim(&sim), 6 + 200 + 30 + 32 + 1 + 200);
        assert_eq!(
            coopsearch_core::controllers::obs_dim(&config),
            obs_dim(&sim)
        );
        let want: Vec<f32> = sim.prior().iter().map(|&p| p as f32).collect();
        let obs = observation::observations(&sim);
        let dim = obs_dim(&sim);
        for row in obs.chunks(dim) {
            assert_eq!(&row[prior_part.start..], &want[..]);
        }
        let s = state(&sim);
        assert_eq!(&s[s.len() - 200..], &want[..]);
        let (low, high) = observation::obs_bounds(&sim);
        assert_eq!((low.len(), high.len()), (dim, dim));
        assert_eq!(
            observation::state_bounds(&sim).0.len(),
            observation::state_dim(&sim)
        );
    }
}

#[test]
fn hotspot_episodes_are_determined_by_the_seed() {
    let a = started(hotspots(), 11);
    let b = started(hotspots(), 11);
    let c = started(hotspots(), 12);
    assert_eq!(a.hotspots(), b.hotspots());
    assert_eq!(a.targets(), b.targets());
    assert_eq!(a.prior(), b.prior());
    assert_ne!(a.hotspots(), c.hotspots());
    // The start poses come from their own stream: the clusters leave them as they are.
    let plain = started(Config::default(), 11);
    assert_eq!(a.poses(), plain.poses());
}

#[test]
fn the_planner_follows_the_prior() {
    // Agents on the planner spend more of their time near the clusters than
    // the share of the area near them.
    let (mut near, mut total) = (0usize, 0usize);
    for seed in 0..6 {
        let mut sim = started(
            Config {
                n_agents: 3,
                max_steps: 120,
                ..hotspots()
            },
            seed,
        );
        let centres = sim.hotspots().to_vec();
        let planner = vec![AgentAction::Planner; 3];
        while !sim.is_done() {
            sim.step_actions(&planner).unwrap();
            for p in sim.poses() {
                total += 1;
                let d = centres
                    .iter()
                    .map(|c| (p.position() - c).norm())
                    .fold(f64::INFINITY, f64::min);
                near += usize::from(d <= 25.0);
            }
        }
    }
    let share = near as f64 / total as f64;
    // At most 3 discs of 25 m over 150 x 100 m (less where they overlap or
    // meet the walls).
    let area_share = 3.0 * std::f64::consts::PI * 25.0 * 25.0 / 15_000.0;
    assert!(share > 1.3 * area_share, "{share} against {area_share}");
}

#[test]
fn greedy_weights_its_gain_by_the_prior() {
    let config = hotspots();
    let mut differs = 0;
    for seed in 0..10 {
        let sim = started(config.clone(), seed);
        let mut g = Greedy::new(&config, ActionMode::Control, GreedySettings::default()).unwrap();
        // `commands` takes the prior from the simulator.
        let with_prior = g.commands(&sim).unwrap();
        let mut explicit =
            Greedy::new(&config, ActionMode::Control, GreedySettings::default()).unwrap();
        explicit.set_prior(Some(sim.prior()));
        let mut eta = Vec::new();
        let mut without = Vec::new();
        for (agent, want) in with_prior.iter().enumerate() {
            observed_eta(&sim, agent, &mut eta);
            let view = OwnView {
                pose: observed_pose(&sim, agent),
                eta: &eta,
            };
            assert_eq!(explicit.command(agent, &view).unwrap(), *want);
            let mut plain =
                Greedy::new(&config, ActionMode::Control, GreedySettings::default()).unwrap();
            without.push(plain.command(agent, &view).unwrap());
        }
        differs += usize::from(with_prior != without);
    }
    assert!(
        differs >= 3,
        "the prior changed the commands of {differs} of 10 episodes"
    );
}

/// Random controls for a whole episode, from the test stream.
fn random_episode(sim: &mut Simulator, seed: u64, mut each: impl FnMut(&Simulator)) {
    let mut rng = stream(seed, Stream::Controls);
    while !sim.is_done() {
        let controls = sim.random_controls(&mut rng);
        sim.step(&controls).unwrap();
        each(sim);
    }
}

#[test]
fn moving_targets_stay_free_and_inside_the_area_over_long_runs() {
    for motion in [TargetMotion::RandomWalk, TargetMotion::Waypoints] {
        for seed in 0..8 {
            let config = Config {
                max_steps: 600,
                target_speed: 4.0,
                ..moving(motion)
            };
            let mut sim = started(config, seed);
            let start = sim.targets().to_vec();
            random_episode(&mut sim, seed, |sim| {
                for t in sim.targets() {
                    assert!(
                        sim.world().is_free(*t) && t.x.is_finite() && t.y.is_finite(),
                        "{motion:?} seed {seed}: target at {t:?}"
                    );
                }
                let motion_state = sim.target_motion().unwrap();
                for (trail, t) in motion_state.trails.iter().zip(sim.targets()) {
                    assert!(trail.len() <= TRAIL_LEN && trail.last() == Some(t));
                }
            });
            let moved = sim
                .targets()
                .iter()
                .zip(&start)
                .map(|(a, b)| (a - b).norm())
                .fold(0.0, f64::max);
            assert!(moved > 5.0, "{motion:?} seed {seed}: moved {moved}");
        }
    }
}

#[test]
fn a_target_moves_at_its_speed_in_the_open() {
    // Away from everything a random walk covers speed * dt per step.
    let config = Config {
        n_targets: 1,
        target_motion: TargetMotion::RandomWalk,
        target_speed: 1.0,
        target_turn: 0.0,
        ..Config::default()
    };
    let mut sim = started(config, 4);
    let mut last = sim.targets()[0];
    let mut rng = stream(0, Stream::Controls);
    for _ in 0..10 {
        let clear = last.x > 5.0 && last.x < 145.0 && last.y > 5.0 && last.y < 95.0;
        let controls = sim.random_controls(&mut rng);
        sim.step(&controls).unwrap();
        let now = sim.targets()[0];
        if clear {
            assert!(
                ((now - last).norm() - 0.5).abs() < 1e-9,
                "{}",
                (now - last).norm()
            );
        }
        last = now;
    }
}

#[test]
fn moving_episodes_are_determined_by_the_seed_and_survive_snapshots() {
    for motion in [TargetMotion::RandomWalk, TargetMotion::Waypoints] {
        let config = Config {
            max_steps: 200,
            ..moving(motion)
        };
        let mut a = started(config.clone(), 9);
        let mut b = started(config.clone(), 9);
        let mut rng = stream(1, Stream::Controls);
        for step in 0..150 {
            let controls = a.random_controls(&mut rng);
            a.step(&controls).unwrap();
            b.step(&controls).unwrap();
            if step == 70 {
                // A snapshot mid-episode goes on exactly as the original.
                b = Simulator::from_bytes(&b.to_bytes()).unwrap();
            }
            assert_eq!(a.targets(), b.targets(), "{motion:?} step {step}");
        }
        assert_eq!(a.target_motion(), b.target_motion());
        assert_eq!(a.metrics(), b.metrics());
        let c = started(config, 10);
        assert_ne!(a.targets(), c.targets());
    }
}

#[test]
fn known_targets_are_where_they_were_last_detected() {
    let config = Config {
        n_targets: 12,
        target_speed: 3.0,
        ..moving(TargetMotion::RandomWalk)
    };
    let mut sim = started(config, 1);
    let mut checked = 0;
    let mut apart = 0;
    random_episode(&mut sim, 1, |sim| {
        for i in 0..sim.config().n_agents {
            for k in 0..sim.targets().len() {
                if sim.known_target(i, k).is_none() {
                    continue;
                }
                let seen = sim.known_target_position(i, k);
                // Detected within the sensor radius of some point of the agent's past.
                assert!(sim.world().is_free(seen));
                checked += 1;
                apart += usize::from((seen - sim.targets()[k]).norm() > 1.0);
            }
        }
    });
    assert!(checked > 0 && apart > 0, "{checked} {apart}");
    // Every target detected has a first detection time; T(t) has a value per step.
    let m = sim.metrics();
    assert_eq!(m.series.total_target_strength.len(), sim.step_count());
    assert!(m.first_detection.iter().any(Option::is_some));
}

#[test]
fn a_snapshot_whose_motion_does_not_match_its_config_is_refused() {
    let sim = started(moving(TargetMotion::Waypoints), 3);
    let bytes = sim.to_bytes();
    // The config inside the bytes is JSON: "static" padded with spaces
    // keeps every length, so only the meaning changes.
    let from: &[u8] = b"\"target_motion\":\"waypoints\"";
    let to: &[u8] = b"\"target_motion\":\"static\"   ";
    let at = bytes
        .windows(from.len())
        .position(|w| w == from)
        .expect("the config in the snapshot");
    let mut tampered = bytes.clone();
    tampered[at..at + from.len()].copy_from_slice(to);
    let err = Simulator::from_bytes(&tampered).unwrap_err().to_string();
    assert!(err.contains("target motion"), "{err}");
    Simulator::from_bytes(&bytes).unwrap();
}
