//! Convex hull (Andrew's monotone chain) and its area: the paper's alternative
//! cost, the area covered by a candidate and the guessed neighbour trajectories.

use crate::geometry::Vec2;

/// `(b - a) x (c - a)`: positive when `a, b, c` turn left.
fn cross(a: Vec2, b: Vec2, c: Vec2) -> f64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

/// The convex hull of `points`, counter-clockwise from the lowest-leftmost
/// point, without collinear or repeated vertices (fewer than 3 vertices when
/// the points are collinear or fewer than 3 distinct).
pub fn convex_hull(points: &[Vec2]) -> Vec<Vec2> {
    let mut sorted = points.to_vec();
    let mut hull = Vec::new();
    convex_hull_into(&mut sorted, &mut hull);
    hull
}

/// [`convex_hull`] that sorts `points` in place and writes the hull to `hull`
/// (both caller-owned, so repeated hulls allocate once).
pub fn convex_hull_into(points: &mut [Vec2], hull: &mut Vec<Vec2>) {
    hull.clear();
    points.sort_unstable_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    if points.len() < 3 {
        hull.extend_from_slice(points);
        if hull.len() == 2 && hull[0] == hull[1] {
            hull.pop();
        }
        return;
    }
    // Lower chain left to right, then upper chain right to left; `cross <= 0`
    // pops collinear and repeated points too.
    for &p in points.iter() {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    let lower = hull.len() + 1;
    for &p in points.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    // The last point pushed is the first one again.
    hull.pop();
}

/// Area of a simple polygon by the shoelace formula (either orientation).
pub fn polygon_area(vertices: &[Vec2]) -> f64 {
    if vertices.len() < 3 {
        return 0.0;
    }
    let origin = vertices[0];
    let twice: f64 = vertices
        .windows(2)
        .skip(1)
        .map(|w| cross(origin, w[0], w[1]))
        .sum();
    0.5 * twice.abs()
}

/// Area of the convex hull of `points` (0 for fewer than 3 non-collinear points).
pub fn hull_area(points: &[Vec2]) -> f64 {
    polygon_area(&convex_hull(points))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pts(v: &[(f64, f64)]) -> Vec<Vec2> {
        v.iter().map(|&(x, y)| Vec2::new(x, y)).collect()
    }

    #[test]
    fn square_with_inner_edge_and_repeated_points() {
        let square = pts(&[
            (0.0, 0.0),
            (2.0, 0.0),
            (2.0, 2.0),
            (0.0, 2.0),
            (1.0, 1.0),
            (1.0, 0.0),
            (2.0, 2.0),
            (0.0, 0.0),
        ]);
        let hull = convex_hull(&square);
        assert_eq!(hull, pts(&[(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]));
        assert_eq!(hull_area(&square), 4.0);
    }

    #[test]
    fn triangle() {
        let t = pts(&[(0.0, 0.0), (4.0, 0.0), (1.0, 3.0), (1.0, 1.0)]);
        assert_eq!(convex_hull(&t).len(), 3);
        assert_eq!(hull_area(&t), 6.0);
    }

    #[test]
    fn degenerate_inputs_have_zero_area() {
        assert_eq!(hull_area(&[]), 0.0);
        assert_eq!(hull_area(&pts(&[(1.0, 1.0)])), 0.0);
        assert_eq!(hull_area(&pts(&[(1.0, 1.0), (1.0, 1.0), (1.0, 1.0)])), 0.0);
        assert_eq!(convex_hull(&pts(&[(1.0, 1.0), (1.0, 1.0)])).len(), 1);
        let line = pts(&[(0.0, 0.0), (3.0, 3.0), (1.0, 1.0), (2.0, 2.0), (3.0, 3.0)]);
        assert_eq!(hull_area(&line), 0.0);
        assert_eq!(convex_hull(&line), pts(&[(0.0, 0.0), (3.0, 3.0)]));
    }

    #[test]
    fn shoelace_of_known_polygons() {
        // Clockwise rectangle 3 x 2 and a regular hexagon of side 1.
        let rect = pts(&[(0.0, 0.0), (0.0, 2.0), (3.0, 2.0), (3.0, 0.0)]);
        assert_eq!(polygon_area(&rect), 6.0);
        let hexagon: Vec<Vec2> = (0..6)
            .map(|k| {
                let a = std::f64::consts::PI / 3.0 * k as f64;
                Vec2::new(a.cos(), a.sin())
            })
            .collect();
        assert!((hull_area(&hexagon) - 1.5 * 3f64.sqrt()).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn hull_is_convex_and_contains_every_point(
            raw in prop::collection::vec((-5i32..5, -5i32..5), 0..20)
        ) {
            // Integer coordinates: exact arithmetic, many collinear and repeated points.
            let points: Vec<Vec2> = raw.iter().map(|&(x, y)| Vec2::new(x as f64, y as f64)).collect();
            let hull = convex_hull(&points);
            let n = hull.len();
            if n >= 3 {
                for k in 0..n {
                    let (a, b) = (hull[k], hull[(k + 1) % n]);
                    prop_assert!(cross(a, b, hull[(k + 2) % n]) > 0.0, "not strictly convex");
                    for &p in &points {
                        prop_assert!(cross(a, b, p) >= 0.0, "{p:?} outside");
                    }
                }
            } else {
                prop_assert_eq!(hull_area(&points), 0.0);
            }
            for v in &hull {
                prop_assert!(points.contains(v));
            }
        }
    }
}
