//! Start poses and target positions (SPEC sections 2 and 3).

use rand::Rng;
use std::f64::consts::{FRAC_PI_2, PI};

use crate::config::{Config, SpawnMode};
use crate::dynamics::Pose;
use crate::error::{CoreError, Result};
use crate::geometry::Vec2;
use crate::world::World;

/// Random placements keep this far from the walls, m.
pub(crate) const WALL_MARGIN: f64 = 1.0;
/// Random placement tries per agent or target before giving up.
pub(crate) const ATTEMPTS: usize = 10_000;

/// Start poses for every agent.
pub fn start_poses<R: Rng>(config: &Config, world: &World, rng: &mut R) -> Result<Vec<Pose>> {
    let n = config.n_agents;
    let poses = match config.spawn {
        SpawnMode::Explicit => config
            .start_poses
            .iter()
            .map(|p| Pose::new(p[0], p[1], p[2]))
            .collect(),
        SpawnMode::Edge => {
            let gap = config.width / (n + 1) as f64;
            (0..n)
                .map(|i| Pose::new(gap * (i + 1) as f64, WALL_MARGIN, FRAC_PI_2))
                .collect()
        }
        SpawnMode::Random => {
            let mut poses: Vec<Pose> = Vec::with_capacity(n);
            for i in 0..n {
                let spaced = |p: Vec2| {
                    poses
                        .iter()
                        .all(|q| (q.position() - p).norm() >= config.spawn_spacing)
                };
                let room = turning_room(config);
                let found = (0..ATTEMPTS).find_map(|_| {
                    let p = random_point(config, rng);
                    let theta = rng.random_range(-PI..PI);
                    let live = world.is_free(p) && world.clearance(p) >= room;
                    (live && spaced(p)).then(|| Pose::new(p.x, p.y, theta))
                });
                match found {
                    Some(pose) => poses.push(pose),
                    None => {
                        return Err(CoreError::config(
                            "spawn_spacing",
                            config.spawn_spacing,
                            format!("a spacing that leaves room for agent {i} of n_agents = {n} in the free area (lower spawn_spacing or n_agents)"),
                        ))
                    }
                }
            }
            poses
        }
    };
    for (i, pose) in poses.iter().enumerate() {
        if !world.is_free(pose.position()) {
            return Err(CoreError::config(
                format!("start pose of agent {i}"),
                format!("({}, {})", pose.x, pose.y),
                "a point inside the area and outside every obstacle",
            ));
        }
    }
    Ok(poses)
}

/// Clearance a random start needs so that the car can turn around whatever its
/// heading: the diameter of its tightest turning circle (a kinematic car
/// cannot reverse, so a car spawned nose-on to a wall would be stuck for
/// good), at most a quarter of the smaller side of the area.
fn turning_room(config: &Config) -> f64 {
    let radius = config.wheelbase / config.phi_max.tan().max(1e-9);
    (2.0 * radius).min(0.25 * config.width.min(config.height))
}

/// Target positions: uniform over the free area.
pub fn target_positions<R: Rng>(config: &Config, world: &World, rng: &mut R) -> Result<Vec<Vec2>> {
    (0..config.n_targets)
        .map(|k| {
            free_point(config, world, rng).ok_or_else(|| {
                CoreError::config(
                    "obstacles",
                    format!("no free point found for target {k}"),
                    "obstacles that leave part of the area free",
                )
            })
        })
        .collect()
}

/// A uniform free point of the area (away from the walls), or `None` after `ATTEMPTS` draws.
pub(crate) fn free_point<R: Rng>(config: &Config, world: &World, rng: &mut R) -> Option<Vec2> {
    (0..ATTEMPTS)
        .map(|_| random_point(config, rng))
        .find(|&p| world.is_free(p))
}

pub(crate) fn random_point<R: Rng>(config: &Config, rng: &mut R) -> Vec2 {
    let margin_x = WALL_MARGIN.min(0.25 * config.width);
    let margin_y = WALL_MARGIN.min(0.25 * config.height);
    Vec2::new(
        rng.random_range(margin_x..config.width - margin_x),
        rng.random_range(margin_y..config.height - margin_y),
    )
}
