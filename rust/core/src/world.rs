//! The walled area and its obstacles, and driving a car through them: an arc
//! that would enter a wall or an obstacle stops at its last free point.

use serde::{Deserialize, Serialize};

use crate::dynamics::{integrate, Control, Pose};
use crate::geometry::{Obstacle, Vec2};

/// Spacing in m of the free-space checks along an arc that may touch something.
const CHECK_SPACING: f64 = 0.05;
/// Bisection rounds that locate the last free point between two checks.
const BISECTION_ROUNDS: usize = 30;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct World {
    pub width: f64,
    pub height: f64,
    pub obstacles: Vec<Obstacle>,
    /// Bounding circles of the obstacles, for the quick reject.
    bounds: Vec<(Vec2, f64)>,
}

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
            && !self.obstacles.iter().any(|o| o.contains(p))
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

    /// Drives from `start` for `duration` seconds, stopping at the last free
    /// point of the arc if it would enter a wall or an obstacle.
    pub fn drive(&self, start: Pose, control: Control, duration: f64, wheelbase: f64) -> Drive {
        let length = control.v.abs() * duration;
        let at = |t: f64| integrate(start, control, t, wheelbase);
        if self.clear_within(start.position(), length) {
            return Drive {
                end: at(duration),
                time: duration,
                blocked: false,
            };
        }
        if !self.is_free(start.position()) {
            return Drive {
                end: start,
                time: 0.0,
                blocked: true,
            };
        }
        let checks = (length / CHECK_SPACING).ceil().max(1.0) as usize;
        let mut free_time = 0.0;
        for k in 1..=checks {
            let t = duration * k as f64 / checks as f64;
            if self.is_free(at(t).position()) {
                free_time = t;
                continue;
            }
            // The boundary lies in (free_time, t): bisect, keeping the free side.
            let mut blocked_time = t;
            for _ in 0..BISECTION_ROUNDS {
                let mid = 0.5 * (free_time + blocked_time);
                if self.is_free(at(mid).position()) {
                    free_time = mid;
                } else {
                    blocked_time = mid;
                }
            }
            return Drive {
                end: at(free_time),
                time: free_time,
                blocked: true,
            };
        }
        Drive {
            end: at(duration),
            time: duration,
            blocked: false,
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
}
