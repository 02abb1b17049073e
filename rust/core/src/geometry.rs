//! Obstacles: circles and convex polygons (axis-aligned rectangles are polygons).

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

pub type Vec2 = Vector2<f64>;

/// One obstacle, as written in the config: `{"type": "circle", "center": [x, y], "radius": r}`,
/// `{"type": "polygon", "vertices": [[x, y], ...]}` (convex, either orientation) or
/// `{"type": "rect", "min": [x0, y0], "max": [x1, y1]}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum Obstacle {
    Circle { center: [f64; 2], radius: f64 },
    Polygon { vertices: Vec<[f64; 2]> },
    Rect { min: [f64; 2], max: [f64; 2] },
}

impl Obstacle {
    pub fn circle(center: [f64; 2], radius: f64) -> Self {
        Obstacle::Circle { center, radius }
    }

    pub fn polygon(vertices: Vec<[f64; 2]>) -> Self {
        Obstacle::Polygon { vertices }
    }

    pub fn rect(min: [f64; 2], max: [f64; 2]) -> Self {
        Obstacle::Rect { min, max }
    }

    /// `Err` with the reason when the shape is degenerate, non-finite or not convex.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            Obstacle::Circle { center, radius } => {
                if !(center.iter().all(|v| v.is_finite()) && radius.is_finite() && *radius > 0.0) {
                    return Err(format!("circle centre {center:?} radius {radius}"));
                }
            }
            Obstacle::Rect { min, max } => {
                let finite = min.iter().chain(max.iter()).all(|v| v.is_finite());
                if !(finite && min[0] < max[0] && min[1] < max[1]) {
                    return Err(format!("rect min {min:?} max {max:?}"));
                }
            }
            Obstacle::Polygon { vertices } => {
                if vertices.len() < 3 || !vertices.iter().flatten().all(|v| v.is_finite()) {
                    return Err(format!("polygon {vertices:?}"));
                }
                let signs: Vec<f64> = edge_turns(vertices).collect();
                let all_left = signs.iter().all(|&s| s >= 0.0);
                let all_right = signs.iter().all(|&s| s <= 0.0);
                if !(all_left || all_right) || polygon_area(vertices) <= 0.0 {
                    return Err(format!("polygon {vertices:?} is not convex"));
                }
            }
        }
        Ok(())
    }

    /// True when `p` is inside or on the boundary.
    pub fn contains(&self, p: Vec2) -> bool {
        match self {
            Obstacle::Circle { center, radius } => {
                (p - Vec2::new(center[0], center[1])).norm_squared() <= radius * radius
            }
            Obstacle::Rect { min, max } => {
                p.x >= min[0] && p.x <= max[0] && p.y >= min[1] && p.y <= max[1]
            }
            Obstacle::Polygon { vertices } => {
                let n = vertices.len();
                let mut sign = 0.0;
                for k in 0..n {
                    let a = vertices[k];
                    let b = vertices[(k + 1) % n];
                    let cross = (b[0] - a[0]) * (p.y - a[1]) - (b[1] - a[1]) * (p.x - a[0]);
                    if cross != 0.0 {
                        if sign == 0.0 {
                            sign = cross.signum();
                        } else if cross.signum() != sign {
                            return false;
                        }
                    }
                }
                true
            }
        }
    }

    /// Distance from `p` to the obstacle, 0 inside or on the boundary.
    pub fn distance(&self, p: Vec2) -> f64 {
        if self.contains(p) {
            return 0.0;
        }
        match self {
            Obstacle::Circle { center, radius } => {
                (p - Vec2::new(center[0], center[1])).norm() - radius
            }
            Obstacle::Rect { min, max } => {
                let dx = (min[0] - p.x).max(p.x - max[0]).max(0.0);
                let dy = (min[1] - p.y).max(p.y - max[1]).max(0.0);
                dx.hypot(dy)
            }
            Obstacle::Polygon { vertices } => {
                let n = vertices.len();
                (0..n)
                    .map(|k| segment_distance(p, vertices[k], vertices[(k + 1) % n]))
                    .fold(f64::INFINITY, f64::min)
            }
        }
    }

    /// Distance from `origin` along the ray `origin + t dir` (`t >= 0`, `dir` a
    /// unit vector) to the first point of the obstacle: `Some(0.0)` when
    /// `origin` is inside or on the boundary, `None` when the ray misses it.
    /// Exact: a quadratic for circles, edge intersections for polygons and
    /// rectangles (which touching a vertex or sliding along an edge counts as
    /// meeting).
    pub fn ray_distance(&self, origin: Vec2, dir: Vec2) -> Option<f64> {
        if self.contains(origin) {
            return Some(0.0);
        }
        match self {
            Obstacle::Circle { center, radius } => {
                // |f + t dir|^2 = r^2 with f = origin - centre, outside (c > 0):
                // both roots share a sign, negative unless the ray heads inwards.
                let f = origin - Vec2::new(center[0], center[1]);
                let (a, b, c) = (
                    dir.norm_squared(),
                    f.dot(&dir),
                    f.norm_squared() - radius * radius,
                );
                let disc = b * b - a * c;
                if b >= 0.0 || disc < 0.0 {
                    return None;
                }
                // The near root c / (a t_far), free of the cancellation in -b - sqrt(disc).
                Some(c / (disc.sqrt() - b))
            }
            Obstacle::Rect { min, max } => ray_polygon_distance(
                origin,
                dir,
                &[
                    [min[0], min[1]],
                    [max[0], min[1]],
                    [max[0], max[1]],
                    [min[0], max[1]],
                ],
            ),
            Obstacle::Polygon { vertices } => ray_polygon_distance(origin, dir, vertices),
        }
    }

    /// A circle `(centre, radius)` that holds the whole obstacle, used to skip
    /// exact checks for arcs that cannot reach it.
    pub fn bounding_circle(&self) -> (Vec2, f64) {
        match self {
            Obstacle::Circle { center, radius } => (Vec2::new(center[0], center[1]), *radius),
            Obstacle::Rect { min, max } => {
                let c = Vec2::new(0.5 * (min[0] + max[0]), 0.5 * (min[1] + max[1]));
                (c, (Vec2::new(max[0], max[1]) - c).norm())
            }
            Obstacle::Polygon { vertices } => {
                let n = vertices.len() as f64;
                let c = vertices
                    .iter()
                    .fold(Vec2::zeros(), |acc, v| acc + Vec2::new(v[0], v[1]))
                    / n;
                let r = vertices
                    .iter()
                    .map(|v| (Vec2::new(v[0], v[1]) - c).norm())
                    .fold(0.0, f64::max);
                (c, r)
            }
        }
    }

    /// The outline as a polygon (circles as `segments`-gons), for drawing.
    pub fn outline(&self, segments: usize) -> Vec<[f64; 2]> {
        match self {
            Obstacle::Circle { center, radius } => (0..segments)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / segments as f64;
                    [center[0] + radius * a.cos(), center[1] + radius * a.sin()]
                })
                .collect(),
            Obstacle::Rect { min, max } => {
                vec![
                    [min[0], min[1]],
                    [max[0], min[1]],
                    [max[0], max[1]],
                    [min[0], max[1]],
                ]
            }
            Obstacle::Polygon { vertices } => vertices.clone(),
        }
    }
}

/// Distance from `p` to the segment `[a, b]`.
fn segment_distance(p: Vec2, a: [f64; 2], b: [f64; 2]) -> f64 {
    let (a, b) = (Vec2::new(a[0], a[1]), Vec2::new(b[0], b[1]));
    let ab = b - a;
    let s = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
    (p - (a + s * ab)).norm()
}

/// The smallest `t >= 0` at which the ray `origin + t dir` meets an edge of
/// the polygon, `None` when it meets none.
fn ray_polygon_distance(origin: Vec2, dir: Vec2, vertices: &[[f64; 2]]) -> Option<f64> {
    let cross = |u: Vec2, v: Vec2| u.x * v.y - u.y * v.x;
    let n = vertices.len();
    let mut nearest: Option<f64> = None;
    for k in 0..n {
        let a = Vec2::new(vertices[k][0], vertices[k][1]);
        let b = vertices[(k + 1) % n];
        let edge = Vec2::new(b[0], b[1]) - a;
        // origin + t dir = a + s edge: Cramer's rule on the 2 x 2 system.
        let denom = cross(dir, edge);
        if denom == 0.0 {
            // Parallel: a ray along the edge meets the neighbouring edges at its ends.
            continue;
        }
        let w = a - origin;
        let t = cross(w, edge) / denom;
        let s = cross(w, dir) / denom;
        if t >= 0.0 && (0.0..=1.0).contains(&s) && nearest.is_none_or(|best| t < best) {
            nearest = Some(t);
        }
    }
    nearest
}

/// Cross product of consecutive edges at each vertex.
fn edge_turns(vertices: &[[f64; 2]]) -> impl Iterator<Item = f64> + '_ {
    let n = vertices.len();
    (0..n).map(move |k| {
        let a = vertices[k];
        let b = vertices[(k + 1) % n];
        let c = vertices[(k + 2) % n];
        (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
    })
}

/// Unsigned area of a simple polygon (shoelace formula).
pub fn polygon_area(vertices: &[[f64; 2]]) -> f64 {
    let n = vertices.len();
    let twice: f64 = (0..n)
        .map(|k| {
            let a = vertices[k];
            let b = vertices[(k + 1) % n];
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    0.5 * twice.abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn circle_contains_boundary_and_not_outside() {
        let c = Obstacle::circle([0.0, 0.0], 2.0);
        assert!(c.contains(Vec2::new(2.0, 0.0)));
        assert!(c.contains(Vec2::new(1.0, 1.0)));
        assert!(!c.contains(Vec2::new(1.5, 1.5)));
    }

    #[test]
    fn polygon_contains_either_orientation() {
        let ccw = vec![[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]];
        let cw: Vec<[f64; 2]> = ccw.iter().rev().copied().collect();
        for vertices in [ccw, cw] {
            let p = Obstacle::polygon(vertices);
            p.validate().unwrap();
            assert!(p.contains(Vec2::new(1.0, 1.0)));
            assert!(p.contains(Vec2::new(2.0, 2.0))); // on the hypotenuse
            assert!(!p.contains(Vec2::new(2.1, 2.1)));
            assert!(!p.contains(Vec2::new(-0.1, 1.0)));
        }
    }

    #[test]
    fn non_convex_and_degenerate_shapes_are_rejected() {
        let dart = Obstacle::polygon(vec![[0.0, 0.0], [4.0, 2.0], [0.0, 4.0], [1.0, 2.0]]);
        assert!(dart.validate().is_err());
        let line = Obstacle::polygon(vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]);
        assert!(line.validate().is_err());
        assert!(Obstacle::circle([0.0, 0.0], 0.0).validate().is_err());
        assert!(Obstacle::rect([1.0, 0.0], [0.0, 1.0]).validate().is_err());
    }

    #[test]
    fn distances_to_shapes() {
        let p = Vec2::new(5.0, 0.0);
        assert_eq!(Obstacle::circle([0.0, 0.0], 2.0).distance(p), 3.0);
        assert_eq!(
            Obstacle::rect([0.0, 1.0], [1.0, 2.0]).distance(p),
            17f64.sqrt()
        );
        let tri = Obstacle::polygon(vec![[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]);
        assert_eq!(tri.distance(p), 3.0);
        assert!((tri.distance(Vec2::new(2.0, 2.0)) - 2f64.sqrt()).abs() < 1e-15);
        assert_eq!(tri.distance(Vec2::new(0.5, 0.5)), 0.0);
    }

    fn unit(x: f64, y: f64) -> Vec2 {
        Vec2::new(x, y).normalize()
    }

    fn close(got: Option<f64>, want: f64) {
        let got = got.expect("the ray should meet the obstacle");
        assert!((got - want).abs() < 1e-12, "{got} against {want}");
    }

    #[test]
    fn rays_meet_circles_at_the_near_root() {
        let o = Vec2::new(0.0, 0.0);
        let c = Obstacle::circle([10.0, 0.0], 2.0);
        assert_eq!(c.ray_distance(o, unit(1.0, 0.0)), Some(8.0));
        assert_eq!(c.ray_distance(o, unit(-1.0, 0.0)), None); // behind
        assert_eq!(c.ray_distance(o, unit(0.0, 1.0)), None); // beside
        assert_eq!(
            c.ray_distance(Vec2::new(10.5, 0.5), unit(1.0, 0.0)),
            Some(0.0)
        );
        assert_eq!(
            c.ray_distance(Vec2::new(12.0, 0.0), unit(1.0, 0.0)),
            Some(0.0)
        );
        // diagonal: 10 sqrt 2 to the centre, less the radius
        let d = Obstacle::circle([10.0, 10.0], 2f64.sqrt());
        close(d.ray_distance(o, unit(1.0, 1.0)), 9.0 * 2f64.sqrt());
        // tangent at (5, 0)
        close(
            Obstacle::circle([5.0, 2.0], 2.0).ray_distance(o, unit(1.0, 0.0)),
            5.0,
        );
        // off-centre chord: y = 1.2 meets x^2 + y^2 = 4 at x = -1.6
        close(
            Obstacle::circle([0.0, 0.0], 2.0).ray_distance(Vec2::new(-7.0, 1.2), unit(1.0, 0.0)),
            5.4,
        );
    }

    #[test]
    fn rays_meet_rects_and_polygons_at_their_first_edge() {
        let o = Vec2::new(0.0, 0.0);
        let r = Obstacle::rect([4.0, -1.0], [6.0, 1.0]);
        assert_eq!(r.ray_distance(o, unit(1.0, 0.0)), Some(4.0));
        assert_eq!(
            r.ray_distance(Vec2::new(5.0, 5.0), unit(0.0, -1.0)),
            Some(4.0)
        );
        assert_eq!(r.ray_distance(o, unit(-1.0, 0.0)), None);
        assert_eq!(r.ray_distance(o, unit(0.0, 1.0)), None);
        assert_eq!(
            r.ray_distance(Vec2::new(5.0, 0.0), unit(1.0, 0.0)),
            Some(0.0)
        );
        // through a corner, and along an edge (met at the near edge's end)
        close(
            Obstacle::rect([2.0, 2.0], [3.0, 3.0]).ray_distance(o, unit(1.0, 1.0)),
            2.0 * 2f64.sqrt(),
        );
        assert_eq!(
            Obstacle::rect([2.0, 0.0], [4.0, 1.0]).ray_distance(o, unit(1.0, 0.0)),
            Some(2.0)
        );
        // a slanted edge x + y = 4, met at (2, 2); either orientation
        let ccw = vec![[0.0, 4.0], [4.0, 0.0], [4.0, 4.0]];
        let cw: Vec<[f64; 2]> = ccw.iter().rev().copied().collect();
        for vertices in [ccw, cw] {
            let tri = Obstacle::polygon(vertices);
            close(tri.ray_distance(o, unit(1.0, 1.0)), 2.0 * 2f64.sqrt());
            // from the right, the vertical edge x = 4 at y = 3
            assert_eq!(
                tri.ray_distance(Vec2::new(10.0, 3.0), unit(-1.0, 0.0)),
                Some(6.0)
            );
            assert_eq!(tri.ray_distance(o, unit(-1.0, -1.0)), None);
            assert_eq!(
                tri.ray_distance(Vec2::new(3.0, 3.0), unit(1.0, 0.0)),
                Some(0.0)
            );
        }
    }

    #[test]
    fn shoelace_area_of_known_polygons() {
        assert_eq!(polygon_area(&[[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]]), 6.0);
        assert_eq!(
            polygon_area(&[[0.0, 0.0], [0.0, 2.0], [5.0, 2.0], [5.0, 0.0]]),
            10.0
        );
    }

    #[test]
    fn serde_tagged_form() {
        let o: Obstacle =
            serde_json::from_str(r#"{"type":"rect","min":[0,0],"max":[1,2]}"#).unwrap();
        assert_eq!(o, Obstacle::rect([0.0, 0.0], [1.0, 2.0]));
        assert!(serde_json::from_str::<Obstacle>(
            r#"{"type":"circle","center":[0,0],"radius":1,"x":2}"#
        )
        .is_err());
    }
}
