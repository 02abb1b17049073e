//! Moving targets (SPEC section 11, the `moving` preset): a seeded random walk
//! or random waypoints at `target_speed`, bouncing off the walls and the
//! obstacles, never inside one.
//!
//! The motion is integrated in the core's step, at each sensing instant
//! (`scan_substeps` a step), just before that instant's detections, so that a
//! target is detected where it is at that instant. Each instant's move of
//! `target_speed * dt / scan_substeps` metres is cut into pieces of at most
//! [`MAX_PIECE`] m; a piece is driven straight:
//! - a wall reflects it (the coordinate is mirrored about the wall and the
//!   heading's component across the wall flips);
//! - a piece whose segment would touch an obstacle (an exact segment test) is
//!   not driven: the target stays where it is and its heading is mirrored about
//!   the obstacle's outward normal at the point of the obstacle nearest to it
//!   (reversed when that normal is not defined), and under `"waypoints"` a new
//!   waypoint is drawn.
//!
//! `"random_walk"`: at the start of every step the heading turns by a uniform
//! draw in `[-target_turn, target_turn]`. `"waypoints"`: the heading points at
//! the target's waypoint (a uniform free point); a piece that reaches the
//! waypoint ends on it and the next waypoint is drawn (the rest of the piece is
//! not driven). Every draw comes from the [`Stream::TargetMotion`] stream of
//! the episode seed, so no other stream shifts.
//!
//! Agents know a moving target where they last detected it (the observation's
//! `targets` part), not where it is now; the global state has the true positions.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::config::{Config, MapSharing, TargetMotion};
use crate::dynamics::wrap_angle;
use crate::error::{CoreError, Result};
use crate::geometry::{Obstacle, Vec2};
use crate::prior::admissible;
use crate::rng::{stream, Stream};
use crate::spawn::{random_point, ATTEMPTS};
use crate::world::World;

/// Longest straight piece of a target's move, m.
pub const MAX_PIECE: f64 = 0.5;
/// Step-end positions kept per target for drawing its track (the current one included).
pub const TRAIL_LEN: usize = 21;

/// The motion state of every target of an episode (only with a moving `target_motion`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Heading of each target, rad in `(-pi, pi]`.
    pub headings: Vec<f64>,
    /// Each target's waypoint (`"waypoints"`; empty for a random walk).
    pub waypoints: Vec<Vec2>,
    /// Each target's positions at the last step ends, oldest first, the
    /// current position last (at most [`TRAIL_LEN`]).
    pub trails: Vec<Vec<Vec2>>,
    /// `[i * m + k]`: where agent `i` last detected target `k` (its current
    /// position until then, unused while unknown).
    pub seen_by_agent: Vec<Vec2>,
    /// Where anyone last detected each target.
    pub seen: Vec<Vec2>,
    rng: ChaCha8Rng,
}

impl Motion {
    /// The motion of an episode whose targets start at `targets`, or `None`
    /// for static targets.
    pub fn new(
        config: &Config,
        world: &World,
        targets: &[Vec2],
        seed: u64,
    ) -> Result<Option<Motion>> {
        if config.target_motion == TargetMotion::Static {
            return Ok(None);
        }
        let mut rng = stream(seed, Stream::TargetMotion);
        let headings = targets
            .iter()
            .map(|_| wrap_angle(rng.random_range(-PI..PI)))
            .collect();
        let mut motion = Motion {
            headings,
            waypoints: Vec::new(),
            trails: targets.iter().map(|&p| vec![p]).collect(),
            seen_by_agent: (0..config.n_agents)
                .flat_map(|_| targets.to_vec())
                .collect(),
            seen: targets.to_vec(),
            rng,
        };
        if config.target_motion == TargetMotion::Waypoints {
            for k in 0..targets.len() {
                let w = motion.draw_waypoint(config, world, k)?;
                motion.waypoints.push(w);
            }
        }
        Ok(Some(motion))
    }

    fn draw_waypoint(&mut self, config: &Config, world: &World, k: usize) -> Result<Vec2> {
        (0..ATTEMPTS)
            .map(|_| random_point(config, &mut self.rng))
            .find(|&p| world.is_free(p))
            .ok_or_else(|| {
                CoreError::config(
                    "target_motion",
                    format!("\"waypoints\": no free waypoint found for target {k}"),
                    "obstacles that leave part of the area free",
                )
            })
    }

    /// The start of a step: a random walk turns every heading.
    pub fn begin_step(&mut self, config: &Config) {
        if config.target_motion == TargetMotion::RandomWalk && config.target_turn > 0.0 {
            let turn = config.target_turn;
            for h in &mut self.headings {
                *h = wrap_angle(*h + self.rng.random_range(-turn..=turn));
            }
        }
    }

    /// Moves every target `distance` metres (one sensing instant).
    pub fn advance(&mut self, config: &Config, world: &World, targets: &mut [Vec2], distance: f64) {
        if distance.is_nan() || distance <= 0.0 {
            return;
        }
        let pieces = (distance / MAX_PIECE).ceil().max(1.0) as usize;
        let piece = distance / pieces as f64;
        for k in 0..targets.len() {
            for _ in 0..pieces {
                self.move_piece(config, world, targets, k, piece);
            }
        }
    }

    fn move_piece(
        &mut self,
        config: &Config,
        world: &World,
        targets: &mut [Vec2],
        k: usize,
        length: f64,
    ) {
        let p = targets[k];
        let mut length = length;
        let mut arrives = false;
        if config.target_motion == TargetMotion::Waypoints {
            let to = self.waypoints[k] - p;
            let gap = to.norm();
            if gap > 0.0 {
                self.headings[k] = wrap_angle(to.y.atan2(to.x));
            }
            if gap <= length {
                length = gap;
                arrives = true;
            }
        }
        let (sin, cos) = self.headings[k].sin_cos();
        let d = Vec2::new(cos, sin);
        let straight = if arrives {
            self.waypoints[k]
        } else {
            p + length * d
        };
        // Walls: mirror the end about the wall it crossed (a piece is far
        // shorter than the area's sides, so it crosses at most one per axis).
        let (w, h) = (world.width, world.height);
        let (mut q, mut dir) = (straight, d);
        if q.x < 0.0 {
            (q.x, dir.x) = (-q.x, -dir.x);
        } else if q.x > w {
            (q.x, dir.x) = (2.0 * w - q.x, -dir.x);
        }
        if q.y < 0.0 {
            (q.y, dir.y) = (-q.y, -dir.y);
        } else if q.y > h {
            (q.y, dir.y) = (2.0 * h - q.y, -dir.y);
        }
        q = Vec2::new(q.x.clamp(0.0, w), q.y.clamp(0.0, h));
        let mirrored = dir != d;
        // The driven path: straight to q, or to the wall and back to q.
        let hit = if mirrored {
            let wall = wall_point(p, straight, w, h);
            first_obstacle(world, p, wall).or_else(|| first_obstacle(world, wall, q))
        } else {
            first_obstacle(world, p, q)
        };
        match hit {
            None => {
                targets[k] = q;
                if mirrored {
                    self.headings[k] = wrap_angle(dir.y.atan2(dir.x));
                }
                if arrives {
                    self.next_waypoint(config, world, k);
                }
            }
            Some(obstacle) => {
                let bounced = match outward_normal(obstacle, p) {
                    Some(n) if d.dot(&n) < 0.0 => d - 2.0 * d.dot(&n) * n,
                    _ => -d,
                };
                self.headings[k] = wrap_angle(bounced.y.atan2(bounced.x));
                if config.target_motion == TargetMotion::Waypoints {
                    self.next_waypoint(config, world, k);
                }
            }
        }
    }

    fn next_waypoint(&mut self, config: &Config, world: &World, k: usize) {
        // A free point was found at reset, so the draws find one again; should
        // they not, the target keeps its waypoint.
        if let Ok(w) = self.draw_waypoint(config, world, k) {
            self.waypoints[k] = w;
        }
    }

    /// The end of a step: the trails take the new positions.
    pub fn end_step(&mut self, targets: &[Vec2]) {
        for (trail, &p) in self.trails.iter_mut().zip(targets) {
            if trail.len() == TRAIL_LEN {
                trail.remove(0);
            }
            trail.push(p);
        }
    }

    /// Agent `agent` detected target `k` at `p`.
    pub fn detected(&mut self, agent: usize, k: usize, p: Vec2) {
        let m = self.seen.len();
        self.seen_by_agent[agent * m + k] = p;
        self.seen[k] = p;
    }

    /// Where agent `agent` knows target `k` to be (its last detection).
    pub fn known_position(&self, config: &Config, agent: usize, k: usize) -> Vec2 {
        match config.map_sharing {
            MapSharing::Global => self.seen[k],
            _ => self.seen_by_agent[agent * self.seen.len() + k],
        }
    }

    /// Every invariant of a loaded motion state (sizes, finite headings in
    /// `(-pi, pi]`, free points, trails ending at the targets).
    pub fn check(
        &self,
        config: &Config,
        world: &World,
        targets: &[Vec2],
    ) -> std::result::Result<(), String> {
        let m = targets.len();
        let waypoints = match config.target_motion {
            TargetMotion::Waypoints => m,
            _ => 0,
        };
        if self.headings.len() != m
            || self.trails.len() != m
            || self.seen.len() != m
            || self.waypoints.len() != waypoints
            || self.seen_by_agent.len() != config.n_agents * m
        {
            return Err("the target motion's sizes do not match the config".into());
        }
        if let Some(h) = self.headings.iter().find(|h| !(**h > -PI && **h <= PI)) {
            return Err(format!("a target heading of {h}, not in (-pi, pi]"));
        }
        if let Some(w) = self
            .waypoints
            .iter()
            .find(|w| !admissible(config, world, **w))
        {
            return Err(format!(
                "a target waypoint at ({}, {}) is not a free point of the area",
                w.x, w.y
            ));
        }
        for (k, trail) in self.trails.iter().enumerate() {
            let ok = !trail.is_empty()
                && trail.len() <= TRAIL_LEN
                && trail.last() == Some(&targets[k])
                && trail.iter().all(|p| world.is_free(*p));
            if !ok {
                return Err(format!(
                    "the track of target {k} is empty, too long, not free or does not end at the target"
                ));
            }
        }
        let points = self.seen.iter().chain(&self.seen_by_agent);
        if let Some(p) = points.into_iter().find(|p| !world.is_free(**p)) {
            return Err(format!(
                "a target was last seen at ({}, {}), not a free point of the area",
                p.x, p.y
            ));
        }
        Ok(())
    }
}

/// Where the straight segment from `p` to `q` (inside the area at `p`)
/// first meets the wall of the `w x h` area.
fn wall_point(p: Vec2, q: Vec2, w: f64, h: f64) -> Vec2 {
    let d = q - p;
    let mut s: f64 = 1.0;
    for (from, delta, high) in [(p.x, d.x, w), (p.y, d.y, h)] {
        if from + delta < 0.0 {
            s = s.min(from / -delta);
        } else if from + delta > high {
            s = s.min((high - from) / delta);
        }
    }
    let s = s.clamp(0.0, 1.0);
    let hit = p + s * d;
    Vec2::new(hit.x.clamp(0.0, w), hit.y.clamp(0.0, h))
}

/// The first obstacle (in config order) that the closed segment `[a, b]` touches.
fn first_obstacle(world: &World, a: Vec2, b: Vec2) -> Option<&Obstacle> {
    world.obstacles.iter().find(|o| segment_touches(o, a, b))
}

/// Whether the closed segment `[a, b]` touches the (closed) obstacle.
pub fn segment_touches(obstacle: &Obstacle, a: Vec2, b: Vec2) -> bool {
    if obstacle.contains(a) || obstacle.contains(b) {
        return true;
    }
    match obstacle {
        Obstacle::Circle { center, radius } => {
            let c = Vec2::new(center[0], center[1]);
            (closest_on_segment(c, a, b) - c).norm_squared() <= radius * radius
        }
        _ => {
            let outline = obstacle.outline(0);
            let n = outline.len();
            (0..n).any(|k| {
                let (u, v) = (outline[k], outline[(k + 1) % n]);
                segments_cross(a, b, Vec2::new(u[0], u[1]), Vec2::new(v[0], v[1]))
            })
        }
    }
}

/// The point of the segment `[a, b]` nearest to `p`.
fn closest_on_segment(p: Vec2, a: Vec2, b: Vec2) -> Vec2 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 == 0.0 {
        return a;
    }
    a + ((p - a).dot(&ab) / len2).clamp(0.0, 1.0) * ab
}

/// Whether the closed segments `[a, b]` and `[c, d]` share a point.
fn segments_cross(a: Vec2, b: Vec2, c: Vec2, d: Vec2) -> bool {
    let orient = |p: Vec2, q: Vec2, r: Vec2| {
        let v = (q.x - p.x) * (r.y - p.y) - (q.y - p.y) * (r.x - p.x);
        if v > 0.0 {
            1
        } else if v < 0.0 {
            -1
        } else {
            0
        }
    };
    let on = |p: Vec2, q: Vec2, r: Vec2| {
        r.x >= p.x.min(q.x) && r.x <= p.x.max(q.x) && r.y >= p.y.min(q.y) && r.y <= p.y.max(q.y)
    };
    let (o1, o2, o3, o4) = (
        orient(a, b, c),
        orient(a, b, d),
        orient(c, d, a),
        orient(c, d, b),
    );
    (o1 != o2 && o3 != o4)
        || (o1 == 0 && on(a, b, c))
        || (o2 == 0 && on(a, b, d))
        || (o3 == 0 && on(c, d, a))
        || (o4 == 0 && on(c, d, b))
}

/// The unit normal of the obstacle pointing to `p` (outside it) from the
/// obstacle's point nearest to `p`; `None` when `p` is on it.
fn outward_normal(obstacle: &Obstacle, p: Vec2) -> Option<Vec2> {
    let nearest = match obstacle {
        Obstacle::Circle { center, radius } => {
            let c = Vec2::new(center[0], center[1]);
            let r = p - c;
            let len = r.norm();
            if len == 0.0 {
                return None;
            }
            c + *radius / len * r
        }
        _ => {
            let outline = obstacle.outline(0);
            let n = outline.len();
            (0..n)
                .map(|k| {
                    let (u, v) = (outline[k], outline[(k + 1) % n]);
                    closest_on_segment(p, Vec2::new(u[0], u[1]), Vec2::new(v[0], v[1]))
                })
                .min_by(|x, y| (x - p).norm_squared().total_cmp(&(y - p).norm_squared()))?
        }
    };
    let away = p - nearest;
    let len = away.norm();
    (len > 0.0 && len.is_finite()).then(|| away / len)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_touching_obstacles() {
        let rect = Obstacle::rect([10.0, 10.0], [20.0, 20.0]);
        let v = Vec2::new;
        assert!(segment_touches(&rect, v(5.0, 15.0), v(25.0, 15.0)));
        assert!(segment_touches(&rect, v(5.0, 15.0), v(10.0, 15.0)));
        assert!(!segment_touches(&rect, v(5.0, 15.0), v(9.99, 15.0)));
        assert!(!segment_touches(&rect, v(5.0, 25.0), v(25.0, 21.0)));
        // Across a corner.
        assert!(segment_touches(&rect, v(8.0, 18.0), v(12.0, 22.0)));
        let circle = Obstacle::circle([0.0, 0.0], 1.0);
        assert!(segment_touches(&circle, v(-2.0, 0.5), v(2.0, 0.5)));
        assert!(!segment_touches(&circle, v(-2.0, 1.5), v(2.0, 1.5)));
        let tri = Obstacle::polygon(vec![[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]]);
        assert!(segment_touches(&tri, v(3.0, 3.0), v(1.0, 1.0)));
        assert!(!segment_touches(&tri, v(3.0, 3.0), v(2.5, 2.5)));
    }

    #[test]
    fn normals_point_away_from_the_obstacle() {
        let rect = Obstacle::rect([10.0, 10.0], [20.0, 20.0]);
        let n = outward_normal(&rect, Vec2::new(5.0, 15.0)).unwrap();
        assert_eq!(n, Vec2::new(-1.0, 0.0));
        let circle = Obstacle::circle([0.0, 0.0], 1.0);
        let n = outward_normal(&circle, Vec2::new(0.0, 3.0)).unwrap();
        assert!((n - Vec2::new(0.0, 1.0)).norm() < 1e-12);
    }

    fn moving(motion: TargetMotion) -> Config {
        Config {
            target_motion: motion,
            target_speed: 3.0,
            ..Config::preset("obstacles").unwrap()
        }
    }

    #[test]
    fn a_target_bounces_off_a_wall_and_an_obstacle() {
        let config = moving(TargetMotion::RandomWalk);
        let world = World::new(
            150.0,
            100.0,
            vec![Obstacle::rect([50.0, 0.0], [60.0, 100.0])],
        );
        let mut targets = vec![Vec2::new(0.2, 50.0), Vec2::new(49.8, 30.0)];
        let mut motion = Motion::new(&config, &world, &targets, 1).unwrap().unwrap();
        motion.headings = vec![PI, 0.0];
        motion.advance(&config, &world, &mut targets, 0.5);
        // The wall: 0.2 m out, 0.3 m back.
        assert!(
            (targets[0] - Vec2::new(0.3, 50.0)).norm() < 1e-12,
            "{:?}",
            targets[0]
        );
        assert!(motion.headings[0].abs() < 1e-12);
        // The obstacle: it stays, its heading mirrored.
        assert_eq!(targets[1], Vec2::new(49.8, 30.0));
        assert!((motion.headings[1].abs() - PI).abs() < 1e-12);
    }
}
