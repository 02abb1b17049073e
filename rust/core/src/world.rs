//! The walled area and its obstacles, and driving a car through them: an arc
//! that would enter a wall or an obstacle stops at its last free point.

use serde::{Deserialize, Serialize};

use crate::dynamics::{Arc, Control, NearStart, Pose};
use crate::geometry::{Obstacle, Vec2};

/// Smallest advance in m along an arc that passes close to something; the
/// free-space check after each advance catches features wider than this.
const MIN_ADVANCE: f64 = 0.01;
/// Bisection rounds that locate the last free point within one advance
/// (to `MIN_ADVANCE / 2^16`, about 0.15 micrometre).
const BISECTION_ROUNDS: usize = 16;
/// How far, m, an obstacle may lie inside its computed bounding circle
/// through rounding (far more than the ~1e-9 m of coordinates up to the
/// config's 1e6 m): beyond that an obstacle cannot matter to a point, and its
/// exact test is skipped without changing any answer.
const BOUND_SLACK: f64 = 1e-6;

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct World {
    pub width: f64,
    pub height: f64,
    pub obstacles: Vec<Obstacle>,
    /// Bounding circles of the obstacles, for the quick reject.
    bounds: Vec<(Vec2, f64)>,
}

/// A pose and, where known, the sine and cosine of its heading.
type PoseSinCos = (Pose, Option<(f64, f64)>);

/// Where a drive ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Drive {
    /// Final pose (the last free point when blocked).
    pub end: Pose,
    /// Time actually driven, `<= duration`.
    pub time: f64,
    /// True when a wall or obstacle stopped the car.
    pub blocked: bool,
}

impl World {
    pub fn new(width: f64, height: f64, obstacles: Vec<Obstacle>) -> Self {
        let bounds = obstacles.iter().map(Obstacle::bounding_circle).collect();
        World {
            width,
            height,
            obstacles,
            bounds,
        }
    }

    /// True when `p` lies in the area (walls included as free) and in no obstacle.
    pub fn is_free(&self, p: Vec2) -> bool {
        p.x >= 0.0
            && p.x <= self.width
            && p.y >= 0.0
            && p.y <= self.height
            && !self
                .obstacles
                .iter()
                .zip(&self.bounds)
                .any(|(o, (c, r))| (p - c).norm() <= r + BOUND_SLACK && o.contains(p))
    }

    /// [`World::is_free`] of every point within `bound` of `p` on each axis,
    /// where they all agree and that is cheap to tell: `Some(true)` when the
    /// box lies inside the area and clear of every obstacle's bounding
    /// circle, `Some(false)` when it lies beyond a wall, `None` otherwise
    /// (near a wall or an obstacle, or inside one). Twice the bound is
    /// tested, against the rounding of the tests themselves.
    #[inline(always)]
    fn is_free_within(&self, p: Vec2, bound: f64) -> Option<bool> {
        let b = 2.0 * bound;
        if p.x + b < 0.0 || p.x - b > self.width || p.y + b < 0.0 || p.y - b > self.height {
            return Some(false);
        }
        let inside =
            p.x - b >= 0.0 && p.x + b <= self.width && p.y - b >= 0.0 && p.y + b <= self.height;
        // the box lies within b * sqrt 2 of p
        let reach = BOUND_SLACK + 1.5 * b;
        (inside && self.bounds.iter().all(|(c, r)| (p - c).norm() > r + reach)).then_some(true)
    }

    /// `is_free(arc.at(t).position())`, from the position within a bound
    /// where that settles it, and then `None` for the pose when the point is
    /// free (for the caller to compute if it needs it), else from the exact
    /// pose (with its heading's sine and cosine where `at` had them).
    #[inline(always)]
    fn probe(&self, arc: &Arc, near: Option<&NearStart>, t: f64) -> (bool, Option<PoseSinCos>) {
        if let Some(near) = near {
            if let Some(p) = near.position(t) {
                if let Some(free) = self.is_free_within(p, near.bound) {
                    return (free, None);
                }
            }
        }
        let (pose, sin_cos) = arc.at_with_sin_cos(t);
        (self.is_free(pose.position()), Some((pose, sin_cos)))
    }

    /// True when nothing lies within `reach` of `p`: any motion shorter than
    /// `reach` from there is free.
    fn clear_within(&self, p: Vec2, reach: f64) -> bool {
        p.x - reach >= 0.0
            && p.x + reach <= self.width
            && p.y - reach >= 0.0
            && p.y + reach <= self.height
            && self.bounds.iter().all(|(c, r)| (p - c).norm() > r + reach)
    }

    /// Distance from `p` to the nearest wall or obstacle, 0 when `p` is not free.
    pub fn clearance(&self, p: Vec2) -> f64 {
        let walls =
            p.x.min(self.width - p.x)
                .min(p.y)
                .min(self.height - p.y)
                .max(0.0);
        // The minimum of the distances, less those that the bounding circles
        // prove larger than the nearest so far (the costly polygon distances).
        let mut nearest = walls;
        for (o, (c, r)) in self.obstacles.iter().zip(&self.bounds) {
            if (p - c).norm() - r - BOUND_SLACK > nearest {
                continue;
            }
            nearest = nearest.min(o.distance(p));
        }
        nearest
    }

    /// Distance from `p` along the ray `p + t dir` (`dir` a unit vector) to the
    /// first point of a wall or an obstacle, at most `max`; 0 when `p` is not
    /// free. Exact (no marching): each wall and each obstacle is intersected
    /// once, and an obstacle whose bounding circle lies farther from the ray's
    /// first `nearest` metres than its radius is skipped (it cannot be met
    /// sooner, so the answer is that of every obstacle checked).
    pub fn ray_distance(&self, p: Vec2, dir: Vec2, max: f64) -> f64 {
        if !self.is_free(p) {
            return 0.0;
        }
        self.ray_distance_from_free(p, dir, max)
    }

    /// [`World::ray_distance`] from a point known to be free (so that a fan
    /// of rays from one point tests it once).
    pub(crate) fn ray_distance_from_free(&self, p: Vec2, dir: Vec2, max: f64) -> f64 {
        let mut nearest = max;
        for (position, step, side) in [(p.x, dir.x, self.width), (p.y, dir.y, self.height)] {
            if step > 0.0 {
                nearest = nearest.min((side - position) / step);
            } else if step < 0.0 {
                nearest = nearest.min(-position / step);
            }
        }
        for (o, (c, r)) in self.obstacles.iter().zip(&self.bounds) {
            // The point of the segment [p, p + nearest dir] closest to the centre.
            let along = (c - p).dot(&dir).clamp(0.0, nearest);
            let reach = r + BOUND_SLACK;
            if (p + along * dir - c).norm_squared() > reach * reach {
                continue;
            }
            if let Some(t) = o.ray_distance(p, dir) {
                nearest = nearest.min(t);
            }
        }
        nearest
    }

    /// Drives from `start` for `duration` seconds, stopping at the last free
    /// point of the arc if it would enter a wall or an obstacle.
    ///
    /// The arc is marched in advances a little shorter than the clearance (an
    /// arc of that length cannot leave the free ball around the current
    /// point), and by `MIN_ADVANCE` once close; the first advance that ends
    /// outside free space is bisected.
    pub fn drive(&self, start: Pose, control: Control, duration: f64, wheelbase: f64) -> Drive {
        self.drive_arc(&Arc::new(start, control, wheelbase), duration)
    }

    /// [`World::drive`] along a prepared arc.
    pub fn drive_arc(&self, arc: &Arc, duration: f64) -> Drive {
        self.drive_arc_sin_cos(arc, duration).0
    }

    /// [`World::drive_arc`], with the sine and cosine of the end pose's
    /// heading where they came on the way (`theta.sin_cos()` exactly: those
    /// of [`Arc::at_with_sin_cos`], or the arc's start).
    pub(crate) fn drive_arc_sin_cos(
        &self,
        arc: &Arc,
        duration: f64,
    ) -> (Drive, Option<(f64, f64)>) {
        let (start, speed) = (arc.start(), arc.speed().abs());
        if self.clear_within(start.position(), speed * duration) {
            let (end, sin_cos) = arc.at_with_sin_cos(duration);
            let drive = Drive {
                end,
                time: duration,
                blocked: false,
            };
            return (drive, sin_cos);
        }
        let start_sin_cos = Some(arc.start_sin_cos());
        if !self.is_free(start.position()) {
            let drive = Drive {
                end: start,
                time: 0.0,
                blocked: true,
            };
            return (drive, start_sin_cos);
        }
        // A circle repeats itself after one turn: when the first turn is free,
        // so is the rest, so the march never covers more than one turn (a
        // straight or wide arc meets a wall within the area's size), whatever
        // the duration.
        let horizon = duration.min(arc.turn_period());
        let (mut free_time, mut pose, mut sin_cos) = (0.0, start, start_sin_cos);
        let near = arc.near_start();
        loop {
            // An advance shorter than the clearance cannot leave free space; once
            // close, creep by MIN_ADVANCE and check.
            let clearance = self.clearance(pose.position());
            let advance = if clearance > MIN_ADVANCE {
                clearance - 0.5 * MIN_ADVANCE
            } else {
                MIN_ADVANCE
            };
            let next = (free_time + advance / speed).min(horizon);
            let (free, candidate) = self.probe(arc, near.as_ref(), next);
            if free {
                let candidate = candidate.unwrap_or_else(|| arc.at_with_sin_cos(next));
                if next >= horizon {
                    let (end, end_sin_cos) = if horizon < duration {
                        arc.at_with_sin_cos(duration)
                    } else {
                        candidate
                    };
                    let drive = Drive {
                        end,
                        time: duration,
                        blocked: false,
                    };
                    return (drive, end_sin_cos);
                }
                (free_time, (pose, sin_cos)) = (next, candidate);
                continue;
            }
            // The boundary lies in (free_time, next): bisect, keeping the free side.
            // A free midpoint's pose is computed once, at the end, if it was
            // not on the way (the same pose: `at` is a function of the time).
            let mut blocked_time = next;
            let mut pose_at_free_time = true;
            for _ in 0..BISECTION_ROUNDS {
                let mid = 0.5 * (free_time + blocked_time);
                match self.probe(arc, near.as_ref(), mid) {
                    (true, mid_pose) => {
                        free_time = mid;
                        pose_at_free_time = mid_pose.is_some();
                        (pose, sin_cos) = mid_pose.unwrap_or((pose, sin_cos));
                    }
                    (false, _) => blocked_time = mid,
                }
            }
            if !pose_at_free_time {
                (pose, sin_cos) = arc.at_with_sin_cos(free_time);
            }
            let drive = Drive {
                end: pose,
                time: free_time,
                blocked: true,
            };
            return (drive, sin_cos);
        }
    }

    /// True when the whole arc from `start` is free.
    pub fn arc_is_free(
        &self,
        start: Pose,
        control: Control,
        duration: f64,
        wheelbase: f64,
    ) -> bool {
        !self.drive(start, control, duration, wheelbase).blocked
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The circles, rectangle and polygons of the `obstacles` preset.
    fn preset_obstacles() -> Vec<Obstacle> {
        crate::config::Config::preset("obstacles")
            .unwrap()
            .obstacles
    }

    #[test]
    fn bounding_circles_skip_only_obstacles_that_cannot_matter() {
        // The skipped exact tests change no answer: the clearance and the free
        // test are those of every obstacle checked, bit for bit, near and far
        // from circles, a rectangle and polygons, on their boundaries and inside.
        let obstacles = preset_obstacles();
        let w = World::new(150.0, 100.0, obstacles.clone());
        let mut points = vec![
            Vec2::new(48.0, 65.0),
            Vec2::new(70.0, 60.0),
            Vec2::new(85.0, 80.0),
            Vec2::new(45.0, 20.0),
            Vec2::new(f64::NAN, 3.0),
        ];
        for i in 0..=300 {
            for j in 0..=200 {
                points.push(Vec2::new(i as f64 * 0.5, j as f64 * 0.5));
            }
        }
        for p in points {
            let walls = p.x.min(150.0 - p.x).min(p.y).min(100.0 - p.y).max(0.0);
            let all = obstacles
                .iter()
                .map(|o| o.distance(p))
                .fold(walls, f64::min);
            assert_eq!(w.clearance(p).to_bits(), all.to_bits(), "{p:?}");
            let inside = obstacles.iter().any(|o| o.contains(p));
            let in_area = p.x >= 0.0 && p.x <= 150.0 && p.y >= 0.0 && p.y <= 100.0;
            assert_eq!(w.is_free(p), in_area && !inside, "{p:?}");
        }
    }

    #[test]
    fn rays_stop_at_the_walls_straight_and_diagonal_within_the_range() {
        let w = World::new(100.0, 50.0, vec![]);
        let p = Vec2::new(30.0, 20.0);
        assert_eq!(w.ray_distance(p, Vec2::new(1.0, 0.0), 1e3), 70.0);
        assert_eq!(w.ray_distance(p, Vec2::new(-1.0, 0.0), 1e3), 30.0);
        assert_eq!(w.ray_distance(p, Vec2::new(0.0, 1.0), 1e3), 30.0);
        assert_eq!(w.ray_distance(p, Vec2::new(0.0, -1.0), 1e3), 20.0);
        // 45 degrees: the top wall at (60, 50), 30 sqrt 2 away
        let diagonal = Vec2::new(1.0, 1.0).normalize();
        assert!((w.ray_distance(p, diagonal, 1e3) - 30.0 * 2f64.sqrt()).abs() < 1e-12);
        // 30 degrees below the leftward horizontal: from (30, 20) the left
        // wall, 30 / cos 30 away; from (60, 20) the bottom wall, 20 / sin 30 = 40
        let down_left = Vec2::new(-(3f64.sqrt()) / 2.0, -0.5);
        let left_wall = 60.0 / 3f64.sqrt();
        assert!((w.ray_distance(p, down_left, 1e3) - left_wall).abs() < 1e-12);
        let q = Vec2::new(60.0, 20.0);
        assert!((w.ray_distance(q, down_left, 1e3) - 40.0).abs() < 1e-12);
        assert_eq!(w.ray_distance(p, Vec2::new(1.0, 0.0), 10.0), 10.0);
        assert_eq!(
            w.ray_distance(Vec2::new(0.0, 20.0), Vec2::new(-1.0, 0.0), 10.0),
            0.0
        );
        assert_eq!(
            w.ray_distance(Vec2::new(-1.0, 20.0), Vec2::new(1.0, 0.0), 10.0),
            0.0
        );
    }

    #[test]
    fn rays_stop_at_the_nearest_obstacle_and_give_0_inside_one() {
        let w = World::new(
            100.0,
            50.0,
            vec![
                Obstacle::circle([60.0, 20.0], 5.0),
                Obstacle::rect([40.0, 15.0], [45.0, 25.0]),
            ],
        );
        let p = Vec2::new(30.0, 20.0);
        assert_eq!(w.ray_distance(p, Vec2::new(1.0, 0.0), 1e3), 10.0);
        assert_eq!(
            w.ray_distance(Vec2::new(50.0, 20.0), Vec2::new(1.0, 0.0), 1e3),
            5.0
        );
        assert_eq!(
            w.ray_distance(Vec2::new(50.0, 20.0), Vec2::new(1.0, 0.0), 3.0),
            3.0
        );
        assert_eq!(
            w.ray_distance(Vec2::new(60.0, 21.0), Vec2::new(0.0, 1.0), 1e3),
            0.0
        );
        assert_eq!(
            w.ray_distance(Vec2::new(42.0, 20.0), Vec2::new(0.0, 1.0), 1e3),
            0.0
        );
    }

    #[test]
    fn bounding_circles_skip_no_obstacle_a_ray_meets() {
        // Every skipped exact test changes no answer: the ray distance is that
        // of all walls and obstacles, bit for bit, from points in and around them.
        let obstacles = preset_obstacles();
        let w = World::new(150.0, 100.0, obstacles.clone());
        for i in 0..=75 {
            for j in 0..=50 {
                let p = Vec2::new(i as f64 * 2.0, j as f64 * 2.0);
                for k in 0..16 {
                    let (sin, cos) = (std::f64::consts::TAU * k as f64 / 16.0 + 0.1).sin_cos();
                    let dir = Vec2::new(cos, sin);
                    let want = if w.is_free(p) {
                        let walls = [(p.x, cos, 150.0), (p.y, sin, 100.0)]
                            .iter()
                            .map(|&(at, step, side)| {
                                if step > 0.0 {
                                    (side - at) / step
                                } else if step < 0.0 {
                                    -at / step
                                } else {
                                    f64::INFINITY
                                }
                            })
                            .fold(60.0, f64::min);
                        obstacles
                            .iter()
                            .filter_map(|o| o.ray_distance(p, dir))
                            .fold(walls, f64::min)
                    } else {
                        0.0
                    };
                    assert_eq!(
                        w.ray_distance(p, dir, 60.0).to_bits(),
                        want.to_bits(),
                        "{p:?} {k}"
                    );
                }
            }
        }
    }

    /// The march and bisection of `drive_arc` with the exact pose at every
    /// probe (as it was before the bounded positions).
    fn exact_drive(w: &World, arc: &Arc, duration: f64) -> Drive {
        let (start, speed) = (arc.start(), arc.speed().abs());
        if w.clear_within(start.position(), speed * duration) {
            return Drive {
                end: arc.at(duration),
                time: duration,
                blocked: false,
            };
        }
        if !w.is_free(start.position()) {
            return Drive {
                end: start,
                time: 0.0,
                blocked: true,
            };
        }
        let horizon = duration.min(arc.turn_period());
        let (mut free_time, mut pose) = (0.0, start);
        loop {
            let clearance = w.clearance(pose.position());
            let advance = if clearance > MIN_ADVANCE {
                clearance - 0.5 * MIN_ADVANCE
            } else {
                MIN_ADVANCE
            };
            let next = (free_time + advance / speed).min(horizon);
            let candidate = arc.at(next);
            if w.is_free(candidate.position()) {
                if next >= horizon {
                    let end = if horizon < duration {
                        arc.at(duration)
                    } else {
                        candidate
                    };
                    return Drive {
                        end,
                        time: duration,
                        blocked: false,
                    };
                }
                (free_time, pose) = (next, candidate);
                continue;
            }
            let mut blocked_time = next;
            for _ in 0..BISECTION_ROUNDS {
                let mid = 0.5 * (free_time + blocked_time);
                let mid_pose = arc.at(mid);
                if w.is_free(mid_pose.position()) {
                    (free_time, pose) = (mid, mid_pose);
                } else {
                    blocked_time = mid;
                }
            }
            return Drive {
                end: pose,
                time: free_time,
                blocked: true,
            };
        }
    }

    #[test]
    fn drives_are_those_of_the_exact_march() {
        // Random controls from random poses, then again from where each drive
        // stopped (against a wall or an obstacle, as cars pushing into them
        // do), in the open and among the preset's obstacles, forwards and in
        // reverse, down to tiny steering angles: every drive bit for bit the
        // exact march's.
        let mut draws = crate::rng::XorShift::new(0x2545_F491_4F6C_DD1Du64);
        let mut uniform = move || draws.unit();
        let (mut blocked, mut drives) = (0, 0);
        for obstacles in [vec![], preset_obstacles()] {
            let w = World::new(150.0, 100.0, obstacles);
            for _ in 0..3000 {
                let mut pose = Pose::new(
                    150.0 * uniform(),
                    100.0 * uniform(),
                    std::f64::consts::TAU * uniform(),
                );
                for _ in 0..6 {
                    let phi = match (uniform() * 4.0) as u32 {
                        0 => 1e-9 * (uniform() - 0.5),
                        1 => 1e-4 * (uniform() - 0.5),
                        _ => 1.2 * (uniform() - 0.5),
                    };
                    let control = Control {
                        v: 7.5 * uniform() - 2.5,
                        phi,
                    };
                    let arc = Arc::new(pose, control, 2.5);
                    let (fast, exact) = (w.drive_arc(&arc, 0.5), exact_drive(&w, &arc, 0.5));
                    assert_eq!(
                        fast.time.to_bits(),
                        exact.time.to_bits(),
                        "{pose:?} {control:?}"
                    );
                    assert_eq!(fast, exact, "{pose:?} {control:?}");
                    let bits = |p: Pose| [p.x, p.y, p.theta].map(f64::to_bits);
                    assert_eq!(bits(fast.end), bits(exact.end));
                    blocked += usize::from(fast.blocked);
                    drives += 1;
                    pose = fast.end;
                }
            }
        }
        assert!(blocked > drives / 20, "{blocked} of {drives} blocked");
    }

    #[test]
    fn near_start_positions_are_within_their_bound() {
        let mut draws = crate::rng::XorShift::new(0x9E37_79B9_7F4A_7C15u64);
        let mut uniform = move || draws.unit();
        let mut answered = 0;
        for k in 0..20_000 {
            let scale = [1.0, 150.0, 1e6][k % 3];
            let start = Pose::new(scale * uniform(), scale * uniform(), 7.0 * uniform() - 3.5);
            let phi = [1.4, 1e-3, 1e-8][k % 5 % 3] * (uniform() - 0.5);
            let arc = Arc::new(
                start,
                Control {
                    v: 10.0 * uniform() - 3.0,
                    phi,
                },
                2.5,
            );
            let Some(near) = arc.near_start() else {
                continue;
            };
            let t = [0.5, 1e-3, 1e-7][k % 7 % 3] * uniform();
            if let Some(p) = near.position(t) {
                let exact = arc.at(t).position();
                // a thousandth of the bound: the bound has that much to spare
                assert!(
                    (p - exact).abs().max() <= near.bound * 1e-3,
                    "{start:?} {phi} {t}"
                );
                answered += 1;
            }
        }
        assert!(answered > 10_000, "{answered}");
    }

    #[test]
    fn open_drive_reaches_the_end() {
        let w = World::new(100.0, 100.0, vec![]);
        let d = w.drive(
            Pose::new(50.0, 50.0, 0.0),
            Control { v: 5.0, phi: 0.0 },
            1.0,
            2.5,
        );
        assert!(!d.blocked);
        assert_eq!(d.end.x, 55.0);
    }

    #[test]
    fn wall_stops_the_car_at_the_last_free_point() {
        let w = World::new(100.0, 100.0, vec![]);
        let d = w.drive(
            Pose::new(98.0, 50.0, 0.0),
            Control { v: 5.0, phi: 0.0 },
            1.0,
            2.5,
        );
        assert!(d.blocked);
        assert!(d.end.x <= 100.0 && d.end.x > 100.0 - 1e-6, "{:?}", d.end);
        assert!((d.time - 0.4).abs() < 1e-6);
        assert!(w.is_free(d.end.position()));
    }

    #[test]
    fn obstacle_stops_the_car_at_its_boundary() {
        let w = World::new(100.0, 100.0, vec![Obstacle::circle([60.0, 50.0], 5.0)]);
        let d = w.drive(
            Pose::new(50.0, 50.0, 0.0),
            Control { v: 10.0, phi: 0.0 },
            1.0,
            2.5,
        );
        assert!(d.blocked);
        assert!((d.end.x - 55.0).abs() < 1e-6, "{:?}", d.end);
        assert!(w.is_free(d.end.position()));
    }

    #[test]
    fn a_car_against_the_wall_can_turn_away() {
        let w = World::new(100.0, 100.0, vec![]);
        let d = w.drive(
            Pose::new(99.0, 50.0, 0.0),
            Control { v: 5.0, phi: 0.0 },
            1.0,
            2.5,
        );
        let away = w.drive(d.end, Control { v: 5.0, phi: 0.0 }, 1.0, 2.5);
        assert!(away.blocked && away.time < 1e-6);
        let back = w.drive(
            Pose::new(d.end.x, d.end.y, std::f64::consts::PI),
            Control { v: 5.0, phi: 0.0 },
            1.0,
            2.5,
        );
        assert!(!back.blocked);
    }

    #[test]
    fn a_free_circle_driven_for_ages_ends_where_the_closed_form_says() {
        // Radius 2.5 / tan(0.6) = 3.65 m round (50, 53.65): free, one turn is 4.6 s.
        let w = World::new(100.0, 100.0, vec![]);
        let (start, control) = (Pose::new(50.0, 50.0, 0.0), Control { v: 5.0, phi: 0.6 });
        for duration in [3.0, 4.6, 50.0, 1e8] {
            let d = w.drive(start, control, duration, 2.5);
            assert!(!d.blocked, "{duration}");
            assert_eq!(d.time, duration);
            assert_eq!(d.end, Arc::new(start, control, 2.5).at(duration));
        }
    }

    #[test]
    fn a_circle_that_meets_a_wall_stops_there_whatever_the_duration() {
        // The same circle 2 m from the top wall: it meets the wall within its first turn.
        let w = World::new(100.0, 55.0, vec![Obstacle::circle([20.0, 20.0], 2.0)]);
        let (start, control) = (Pose::new(50.0, 50.0, 0.0), Control { v: 5.0, phi: 0.6 });
        let short = w.drive(start, control, 4.0, 2.5);
        assert!(short.blocked && short.time < 4.0);
        for duration in [10.0, 1e6, 1e9] {
            assert_eq!(w.drive(start, control, duration, 2.5), short, "{duration}");
        }
    }
}
