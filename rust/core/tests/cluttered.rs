//! The `cluttered` scenario: obstacle layouts generated per episode
//! (crate::layout), checked over many seeds and configs.

use coopsearch_core::action::ActionMode;
use coopsearch_core::config::SpawnMode;
use coopsearch_core::controllers::{Controller, Greedy, Lawnmower, RandomSearch};
use coopsearch_core::geometry::{Obstacle, Vec2};
use coopsearch_core::layout::{self, episode_obstacles, separation, wall_distance};
use coopsearch_core::rollout::{run_episode, Driver};
use coopsearch_core::world::World;
use coopsearch_core::{Config, Simulator};
use proptest::prelude::*;

fn cluttered() -> Config {
    Config::preset("cluttered").unwrap()
}

/// Points on the boundary of `o`, at most `step` m apart.
fn boundary(o: &Obstacle, step: f64) -> Vec<Vec2> {
    let outline = o.outline(720);
    let n = outline.len();
    let mut points = Vec::new();
    for k in 0..n {
        let (a, b) = (outline[k], outline[(k + 1) % n]);
        let (a, b) = (Vec2::new(a[0], a[1]), Vec2::new(b[0], b[1]));
        let parts = ((b - a).norm() / step).ceil().max(1.0) as usize;
        for j in 0..parts {
            points.push(a + (b - a) * (j as f64 / parts as f64));
        }
    }
    points
}

/// An independent check of connectivity: 1 m cells whose centre has a metre
/// of clearance, 4-connected, form one region.
fn one_region(world: &World) -> bool {
    let (nx, ny) = (world.width as usize, world.height as usize);
    let open: Vec<bool> = (0..nx * ny)
        .map(|c| {
            let p = Vec2::new((c % nx) as f64 + 0.5, (c / nx) as f64 + 0.5);
            world.clearance(p) >= 1.0
        })
        .collect();
    let Some(first) = open.iter().position(|&o| o) else {
        return false;
    };
    let mut seen = vec![false; nx * ny];
    let mut todo = vec![first];
    seen[first] = true;
    while let Some(c) = todo.pop() {
        let (i, j) = (c % nx, c / nx);
        let mut visit = |d: usize| {
            if open[d] && !seen[d] {
                seen[d] = true;
                todo.push(d);
            }
        };
        if i > 0 {
            visit(c - 1);
        }
        if i + 1 < nx {
            visit(c + 1);
        }
        if j > 0 {
            visit(c - nx);
        }
        if j + 1 < ny {
            visit(c + nx);
        }
    }
    open.iter().zip(&seen).all(|(&o, &s)| !o || s)
}

/// Every property of a layout the docs promise, checked independently.
fn check_layout(config: &Config, obstacles: &[Obstacle]) -> Result<(), TestCaseError> {
    let fixed = config.obstacles.len();
    prop_assert_eq!(&obstacles[..fixed], &config.obstacles[..]);
    let generated = &obstacles[fixed..];
    let [low, high] = config.clutter_count;
    prop_assert!(
        (low..=high).contains(&generated.len()),
        "{}",
        generated.len()
    );
    let gap = config.clutter_gap;
    for (k, o) in generated.iter().enumerate() {
        prop_assert!(o.validate().is_ok(), "{o:?}");
        prop_assert!(wall_distance(o, config.width, config.height) >= gap);
        let points = boundary(o, 0.25);
        for p in &points {
            prop_assert!(p.x >= gap - 1e-9 && p.x <= config.width - gap + 1e-9);
            prop_assert!(p.y >= gap - 1e-9 && p.y <= config.height - gap + 1e-9);
        }
        for (j, other) in obstacles.iter().enumerate() {
            if j == fixed + k {
                continue;
            }
            prop_assert!(separation(o, other) >= gap);
            // Sampled boundary points: none closer than the gap (less the sampling).
            let nearest = points
                .iter()
                .map(|&p| other.distance(p))
                .fold(f64::INFINITY, f64::min);
            prop_assert!(nearest >= gap - 1e-9, "{nearest} < {gap}: {o:?} {other:?}");
        }
    }
    let world = World::new(config.width, config.height, obstacles.to_vec());
    prop_assert!(one_region(&world), "the free space is split");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn layouts_are_valid_and_starts_and_targets_free(
        seed in any::<u64>(),
        counts in (0usize..8, 0usize..10),
        sizes in (1.0..8.0f64, 0.0..10.0f64),
        extra_gap in 0.0..4.0f64,
        shapes in prop::array::uniform3(0.0..2.0f64),
        n_agents in 1usize..10,
        spawn in prop_oneof![Just(SpawnMode::Random), Just(SpawnMode::Edge)],
    ) {
        let base = cluttered();
        let config = Config {
            clutter_count: [counts.0, counts.0 + counts.1 + 1],
            clutter_size: [sizes.0, sizes.0 + sizes.1],
            clutter_gap: layout::min_gap(&base) + extra_gap,
            clutter_shapes: [shapes[0], shapes[1], shapes[2] + 0.01],
            n_agents,
            spawn,
            ..base
        };
        let mut sim = Simulator::new(config.clone()).unwrap();
        sim.reset(seed).unwrap();
        let obstacles = &sim.world().obstacles;
        prop_assert_eq!(obstacles, &episode_obstacles(&config, seed).unwrap());
        check_layout(&config, obstacles)?;
        for pose in sim.poses() {
            prop_assert!(sim.world().is_free(pose.position()), "{pose:?}");
            if spawn == SpawnMode::Random {
                // The room random starts need to turn round, as in the open field.
                prop_assert!(sim.world().clearance(pose.position()) >= layout::min_gap(&config) - 1e-9);
            }
        }
        for t in sim.targets() {
            prop_assert!(sim.world().is_free(*t), "{t:?}");
        }
    }

    #[test]
    fn the_seed_alone_gives_the_layout(seed in any::<u64>()) {
        let config = cluttered();
        let mut a = Simulator::new(config.clone()).unwrap();
        let mut b = Simulator::new(config.clone()).unwrap();
        a.reset(seed).unwrap();
        b.reset(seed.wrapping_add(1)).unwrap();
        b.reset(seed).unwrap();
        prop_assert_eq!(a.world(), b.world());
        prop_assert_eq!(a.poses(), b.poses());
        let other = episode_obstacles(&config, seed.wrapping_add(1)).unwrap();
        prop_assert_ne!(&a.world().obstacles, &other);
    }
}

#[test]
fn the_preset_layouts_hold_over_many_seeds() {
    let config = cluttered();
    let mut counts = Vec::new();
    for seed in 0..60 {
        let obstacles = episode_obstacles(&config, seed).unwrap();
        if seed < 12 {
            check_layout(&config, &obstacles).unwrap();
        }
        counts.push(obstacles.len());
    }
    // Every count of the range is drawn, and the shapes are all there.
    assert!(counts.contains(&12) && counts.contains(&20), "{counts:?}");
    let all: Vec<Obstacle> = (0..5)
        .flat_map(|s| episode_obstacles(&config, s).unwrap())
        .collect();
    assert!(all.iter().any(|o| matches!(o, Obstacle::Circle { .. })));
    assert!(all.iter().any(|o| matches!(o, Obstacle::Rect { .. })));
    assert!(all.iter().any(|o| matches!(o, Obstacle::Polygon { .. })));
}

#[test]
fn fixed_obstacles_stay_and_the_clutter_keeps_clear_of_them() {
    let config = Config {
        clutter_count: [6, 10],
        ..Config::preset("obstacles").unwrap()
    };
    for seed in 0..10 {
        let obstacles = episode_obstacles(&config, seed).unwrap();
        check_layout(&config, &obstacles).unwrap();
    }
}

#[test]
fn explicit_starts_keep_the_gap() {
    let config = Config {
        n_agents: 3,
        spawn: SpawnMode::Explicit,
        start_poses: vec![[20.0, 20.0, 0.0], [75.0, 50.0, 1.0], [130.0, 80.0, -2.0]],
        ..cluttered()
    };
    for seed in 0..10 {
        let obstacles = episode_obstacles(&config, seed).unwrap();
        for pose in &config.start_poses {
            let p = Vec2::new(pose[0], pose[1]);
            assert!(obstacles
                .iter()
                .all(|o| o.distance(p) >= config.clutter_gap));
        }
    }
}

#[test]
fn snapshots_carry_the_layout_and_refuse_another() {
    let mut sim = Simulator::new(cluttered()).unwrap();
    sim.reset(21).unwrap();
    let mut rng = coopsearch_core::rng::stream(1, coopsearch_core::rng::Stream::Controls);
    for _ in 0..5 {
        let controls = sim.random_controls(&mut rng);
        sim.step(&controls).unwrap();
    }
    let bytes = sim.to_bytes();
    let copy = Simulator::from_bytes(&bytes).unwrap();
    assert_eq!(copy.world(), sim.world());
    assert_eq!(copy.to_bytes(), bytes);
    // One digit of one obstacle changed (the same length): refused.
    let text = serde_json::to_string(&sim.world().obstacles).unwrap();
    let at = bytes
        .windows(text.len())
        .position(|w| w == text.as_bytes())
        .expect("the layout is stored as JSON");
    let digit = text.find(|c: char| c.is_ascii_digit() && c != '9').unwrap();
    let mut tampered = bytes.clone();
    tampered[at + digit] += 1;
    let err = Simulator::from_bytes(&tampered).unwrap_err().to_string();
    assert!(err.contains("layout"), "{err}");
}

#[test]
fn invalid_clutter_fields_name_the_field_and_range() {
    let cases = [
        (r#"{"clutter_count": [5, 2]}"#, "clutter_count"),
        (r#"{"clutter_count": [0, 65]}"#, "clutter_count"),
        (r#"{"clutter_size": [0, 2]}"#, "clutter_size"),
        (r#"{"clutter_size": [3, 2]}"#, "clutter_size"),
        (r#"{"clutter_gap": -1}"#, "clutter_gap"),
        (r#"{"clutter_shapes": [0, 0, 0]}"#, "clutter_shapes"),
        (r#"{"clutter_shapes": [1, -1, 0]}"#, "clutter_shapes"),
        (r#"{"clutter_version": 2}"#, "clutter_version"),
        // With clutter on: a gap narrower than the turning diameter (7.3 m),
        // and obstacles that cannot fit between the walls.
        (
            r#"{"clutter_count": [1, 2], "clutter_gap": 5}"#,
            "clutter_gap",
        ),
        (
            r#"{"clutter_count": [1, 2], "clutter_size": [4, 90]}"#,
            "clutter_size",
        ),
    ];
    for (text, field) in cases {
        match Config::from_json(text) {
            Err(coopsearch_core::CoreError::InvalidConfig {
                field: f, allowed, ..
            }) => {
                assert_eq!(f, field, "{text}");
                assert!(
                    allowed.contains('[')
                        || allowed.contains("at least")
                        || allowed.contains("at most"),
                    "{allowed}"
                );
            }
            other => panic!("{text}: expected an invalid {field}, got {other:?}"),
        }
    }
    // The same narrow gap is fine while nothing is generated.
    Config::from_json(r#"{"clutter_gap": 5}"#).unwrap();
}

/// Every built-in policy plays a cluttered episode; the scripted controllers
/// check against the episode's obstacles (not the config's empty list) and
/// so keep off them.
#[test]
fn every_policy_plays_a_cluttered_episode_among_its_obstacles() {
    let config = Config {
        max_steps: 120,
        ..cluttered()
    };
    for name in ["idc", "random", "lawnmower", "greedy"] {
        let mut hits = 0;
        for seed in 0..2 {
            let mut sim = Simulator::new(config.clone()).unwrap();
            let mut driver = Driver::named(name, &config, ActionMode::Hybrid).unwrap();
            run_episode(&mut sim, &mut driver, seed).unwrap();
            assert_eq!(sim.step_count(), 120);
            hits += sim.metrics().obstacle_collisions;
        }
        assert!(
            hits <= 2,
            "{name}: {hits} wall or obstacle hits in 2 episodes"
        );
    }
}

#[test]
fn controllers_follow_the_episodes_obstacles() {
    let config = cluttered();
    let mut sim = Simulator::new(config.clone()).unwrap();
    sim.reset(8).unwrap();
    let mut controllers: Vec<Box<dyn Controller>> = vec![
        Box::new(RandomSearch::new(&config, ActionMode::Hybrid, Default::default(), 8).unwrap()),
        Box::new(Lawnmower::new(&config, ActionMode::Hybrid, Default::default()).unwrap()),
        Box::new(Greedy::new(&config, ActionMode::Hybrid, Default::default()).unwrap()),
    ];
    for controller in &mut controllers {
        assert!(controller
            .checker_mut()
            .unwrap()
            .world()
            .obstacles
            .is_empty());
        controller.commands(&sim).unwrap();
        assert_eq!(
            controller.checker_mut().unwrap().world(),
            sim.world(),
            "the checker's world is the episode's"
        );
    }
}
