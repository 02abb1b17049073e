//! The discrete Frechet distance between two polylines (the paper's cost `J`
//! between a candidate and a guessed neighbour trajectory), by the O(p q)
//! dynamic programme of Eiter and Mannila, iteratively over one row.

use crate::geometry::Vec2;

/// The discrete Frechet distance between the vertex sequences `p` and `q`:
/// the smallest, over monotone couplings of their vertices (both walk forward,
/// one or both one vertex at a time, from the first pair to the last), of the
/// largest distance between coupled vertices. `+inf` when either is empty
/// (no coupling exists).
pub fn discrete_frechet(p: &[Vec2], q: &[Vec2]) -> f64 {
    discrete_frechet_with(p, q, &mut Vec::new())
}

/// [`discrete_frechet`] with a caller-owned buffer, so that many comparisons
/// in one decision allocate once.
pub fn discrete_frechet_with(p: &[Vec2], q: &[Vec2], buffer: &mut Vec<f64>) -> f64 {
    discrete_frechet_below(p, q, f64::INFINITY, buffer)
}

/// The cost of one monotone coupling of `p` and `q`, the greedy one (from
/// the first pair, always to the nearest of the next pairs): an upper bound
/// of [`discrete_frechet`] from the programme's own squared distances, so
/// that `nearest = bound; nearest = nearest.min(discrete_frechet_below(p,
/// q_j, nearest))` over the guesses is their least distance bit for bit,
/// with every programme bounded from the start. `+inf` when either is empty
/// (or a coordinate is NaN: no bound).
pub fn discrete_frechet_upper_bound(p: &[Vec2], q: &[Vec2]) -> f64 {
    let finite = |v: &Vec2| v.x.is_finite() && v.y.is_finite();
    if p.is_empty() || q.is_empty() || !p.iter().chain(q).all(finite) {
        return f64::INFINITY;
    }
    // The programme's own squared distances (row 0 through `norm_squared`).
    let dist = |i: usize, j: usize| {
        if i == 0 {
            (p[0] - q[j]).norm_squared()
        } else {
            let (dx, dy) = (p[i].x - q[j].x, p[i].y - q[j].y);
            dx * dx + dy * dy
        }
    };
    let (n, m) = (p.len(), q.len());
    let (mut i, mut j) = (0, 0);
    let mut worst = dist(0, 0);
    while i + 1 < n || j + 1 < m {
        let (ni, nj, d) = if i + 1 == n {
            (i, j + 1, dist(i, j + 1))
        } else if j + 1 == m {
            (i + 1, j, dist(i + 1, j))
        } else {
            let (diag, down, right) = (dist(i + 1, j + 1), dist(i + 1, j), dist(i, j + 1));
            if diag <= down && diag <= right {
                (i + 1, j + 1, diag)
            } else if down <= right {
                (i + 1, j, down)
            } else {
                (i, j + 1, right)
            }
        };
        worst = greater(worst, d);
        (i, j) = (ni, nj);
    }
    worst.sqrt()
}

/// `min(a, b)` and `max(a, b)` as single compare-selects (`f64::min` also
/// orders NaN, which costs a few instructions on the DP's critical path).
#[inline(always)]
fn lesser(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

#[inline(always)]
fn greater(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// The discrete Frechet distance when it is below `bound`; otherwise some value
/// `>= bound` (a lower bound), found as soon as a whole row of the programme
/// reaches `bound`: every coupling passes through every row, so none can do
/// better. `min_j discrete_frechet_below(p, q_j, best so far)` is therefore
/// exactly `min_j` of the distances, usually at a fraction of the work.
pub fn discrete_frechet_below(p: &[Vec2], q: &[Vec2], bound: f64, buffer: &mut Vec<f64>) -> f64 {
    if p.is_empty() || q.is_empty() {
        return f64::INFINITY;
    }
    let m = q.len();
    let bound_sq = if bound > 0.0 { bound * bound } else { 0.0 };
    // Every coupling ends with the last two vertices: their squared distance
    // (as the programme computes it) bounds the cost below, and once it
    // reaches `bound_sq` the programme is not needed. With `bound_sq` normal
    // its square root is `bound` again, so the value returned is `>= bound`.
    if bound_sq.is_normal() {
        let end = if p.len() == 1 {
            (p[0] - q[m - 1]).norm_squared()
        } else {
            let (a, b) = (p[p.len() - 1], q[m - 1]);
            let (dx, dy) = (a.x - b.x, a.y - b.y);
            dx * dx + dy * dy
        };
        if end >= bound_sq {
            return end.sqrt();
        }
    }
    // buffer = [row | dist]: row[j] is the coupling cost c(i, j) of the
    // current row i, dist[j] the squared distance from p[i] to q[j] (computed
    // first, off the recurrence's dependency chain). Squared distances keep
    // sqrt out of the loop; max and min commute with it.
    buffer.clear();
    buffer.resize(2 * m, 0.0);
    let (row, dist) = buffer.split_at_mut(m);
    let mut reach = 0.0f64;
    for (j, b) in q.iter().enumerate() {
        reach = greater(reach, (p[0] - b).norm_squared());
        row[j] = reach;
    }
    if row[0] >= bound_sq {
        return row[0].sqrt();
    }
    for a in &p[1..] {
        for (d, b) in dist.iter_mut().zip(q) {
            let (dx, dy) = (a.x - b.x, a.y - b.y);
            *d = dx * dx + dy * dy;
        }
        // diagonal = c(i - 1, j - 1); row[j] is still c(i - 1, j) before the update.
        let mut diagonal = row[0];
        let mut left = greater(diagonal, dist[0]);
        row[0] = left;
        let mut row_min = left;
        for j in 1..m {
            let up = row[j];
            left = greater(dist[j], lesser(lesser(diagonal, up), left));
            row[j] = left;
            row_min = lesser(row_min, left);
            diagonal = up;
        }
        if row_min >= bound_sq {
            return row_min.sqrt();
        }
    }
    row[m - 1].sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pts(v: &[(f64, f64)]) -> Vec<Vec2> {
        v.iter().map(|&(x, y)| Vec2::new(x, y)).collect()
    }

    /// Every monotone coupling, enumerated by an explicit stack of partial paths.
    fn brute_force(p: &[Vec2], q: &[Vec2]) -> f64 {
        let d = |i: usize, j: usize| (p[i] - q[j]).norm();
        let mut best = f64::INFINITY;
        let mut stack = vec![(0usize, 0usize, d(0, 0))];
        while let Some((i, j, worst)) = stack.pop() {
            if i + 1 == p.len() && j + 1 == q.len() {
                best = best.min(worst);
                continue;
            }
            for (di, dj) in [(1, 0), (0, 1), (1, 1)] {
                let (ni, nj) = (i + di, j + dj);
                if ni < p.len() && nj < q.len() {
                    stack.push((ni, nj, worst.max(d(ni, nj))));
                }
            }
        }
        best
    }

    #[test]
    fn hand_worked_examples() {
        // Two parallel segments 1 apart: every coupling pairs points 1 apart.
        let a = pts(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]);
        let b = pts(&[(0.0, 1.0), (1.0, 1.0), (2.0, 1.0)]);
        assert_eq!(discrete_frechet(&a, &b), 1.0);
        // A single point against a curve: the farthest vertex.
        let c = pts(&[(0.0, 0.0)]);
        let d = pts(&[(3.0, 4.0), (1.0, 0.0), (0.0, 2.0)]);
        assert_eq!(discrete_frechet(&c, &d), 5.0);
        // A curve and itself reversed: the ends must be coupled, distance 2.
        let e = pts(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]);
        let mut f = e.clone();
        f.reverse();
        assert_eq!(discrete_frechet(&e, &f), 2.0);
        // Identical curves and one with a repeated vertex: 0.
        let g = pts(&[(0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (2.0, 0.0)]);
        assert_eq!(discrete_frechet(&e, &e), 0.0);
        assert_eq!(discrete_frechet(&e, &g), 0.0);
        // p waits at its first vertex while q makes a detour 3 up: 3, not the
        // 3.16 of coupling in lockstep.
        let h = pts(&[(0.0, 0.0), (4.0, 0.0)]);
        let k = pts(&[(0.0, 0.0), (0.0, 3.0), (4.0, 0.0)]);
        assert_eq!(discrete_frechet(&h, &k), 3.0);
        assert_eq!(discrete_frechet(&k, &h), 3.0);
    }

    #[test]
    fn far_ends_are_answered_without_the_programme() {
        // The last vertices are 10 apart: any bound up to 10 is answered with
        // their distance, a lower bound of the distance (here exact).
        let a = pts(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]);
        let b = pts(&[(0.0, 1.0), (1.0, 1.0), (2.0, 10.0)]);
        assert_eq!(discrete_frechet(&a, &b), 10.0);
        for bound in [0.5, 3.0, 10.0] {
            assert_eq!(discrete_frechet_below(&a, &b, bound, &mut Vec::new()), 10.0);
        }
        assert_eq!(discrete_frechet_below(&a, &b, 10.5, &mut Vec::new()), 10.0);
    }

    #[test]
    fn the_greedy_coupling_of_hand_worked_curves() {
        // Lockstep is greedy here: the worst pair is the last, 2 apart.
        let a = pts(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]);
        let b = pts(&[(0.0, 1.0), (1.0, 1.0), (2.0, 2.0)]);
        assert_eq!(discrete_frechet_upper_bound(&a, &b), 2.0);
        assert_eq!(discrete_frechet(&a, &b), 2.0);
        // p waits while q detours: greedy takes the detour's far vertex, 3.
        let h = pts(&[(0.0, 0.0), (4.0, 0.0)]);
        let k = pts(&[(0.0, 0.0), (0.0, 3.0), (4.0, 0.0)]);
        assert_eq!(discrete_frechet_upper_bound(&h, &k), 3.0);
        assert_eq!(discrete_frechet_upper_bound(&[], &h), f64::INFINITY);
        let nan = pts(&[(f64::NAN, 0.0), (1.0, 0.0)]);
        assert_eq!(discrete_frechet_upper_bound(&nan, &h), f64::INFINITY);
    }

    #[test]
    fn empty_curves_have_no_coupling() {
        let a = pts(&[(0.0, 0.0)]);
        assert_eq!(discrete_frechet(&a, &[]), f64::INFINITY);
        assert_eq!(discrete_frechet(&[], &a), f64::INFINITY);
    }

    fn curve() -> impl Strategy<Value = Vec<Vec2>> {
        prop::collection::vec((-10.0..10.0f64, -10.0..10.0f64), 1..7)
            .prop_map(|v| v.into_iter().map(|(x, y)| Vec2::new(x, y)).collect())
    }

    /// Small whole coordinates: many equal distances, ties for every bound.
    fn grid_curve() -> impl Strategy<Value = Vec<Vec2>> {
        prop::collection::vec((-3i32..3, -3i32..3), 1..9).prop_map(|v| {
            v.into_iter()
                .map(|(x, y)| Vec2::new(x as f64, y as f64))
                .collect()
        })
    }

    proptest! {
        #[test]
        fn bounded_is_exact_below_the_bound_and_a_lower_bound_above(
            p in curve(), q in curve(), bound in 0.0..30.0f64
        ) {
            let exact = discrete_frechet(&p, &q);
            let bounded = discrete_frechet_below(&p, &q, bound, &mut Vec::new());
            if exact < bound {
                prop_assert_eq!(bounded, exact);
            } else {
                prop_assert!(bounded >= bound && bounded <= exact + 1e-12, "{bounded} {exact} {bound}");
            }
        }

        #[test]
        fn the_min_over_guesses_is_the_exact_min_bit_for_bit(
            (p, guesses) in prop_oneof![
                (curve(), prop::collection::vec(curve(), 1..5)),
                (grid_curve(), prop::collection::vec(grid_curve(), 1..5)),
            ]
        ) {
            // How the planner uses it: each distance bounded by the nearest so far.
            let mut buffer = Vec::new();
            let mut nearest = f64::INFINITY;
            for g in &guesses {
                nearest = nearest.min(discrete_frechet_below(&p, g, nearest, &mut buffer));
            }
            let exact = guesses.iter().map(|g| discrete_frechet(&p, g)).fold(f64::INFINITY, f64::min);
            prop_assert_eq!(nearest.to_bits(), exact.to_bits());
        }

        #[test]
        fn a_coupling_bounds_above_and_starts_the_min_bit_for_bit(
            (p, guesses) in prop_oneof![
                (curve(), prop::collection::vec(curve(), 1..5)),
                (grid_curve(), prop::collection::vec(grid_curve(), 1..5)),
            ]
        ) {
            let exact: Vec<f64> = guesses.iter().map(|g| discrete_frechet(&p, g)).collect();
            for (g, &e) in guesses.iter().zip(&exact) {
                prop_assert!(discrete_frechet_upper_bound(&p, g) >= e);
            }
            // Started from any guess's bound, the min is the exact one.
            let least = exact.iter().copied().fold(f64::INFINITY, f64::min);
            for start in &guesses {
                let mut buffer = Vec::new();
                let mut nearest = discrete_frechet_upper_bound(&p, start);
                for g in &guesses {
                    nearest = nearest.min(discrete_frechet_below(&p, g, nearest, &mut buffer));
                }
                prop_assert_eq!(nearest.to_bits(), least.to_bits());
            }
        }

        #[test]
        fn matches_the_brute_force_oracle(p in curve(), q in curve()) {
            let fast = discrete_frechet(&p, &q);
            let slow = brute_force(&p, &q);
            prop_assert!((fast - slow).abs() <= 1e-12 * slow.max(1.0), "{fast} vs {slow}");
            // Symmetric, and bounded below by the end-point distances.
            prop_assert!((discrete_frechet(&q, &p) - fast).abs() <= 1e-12 * fast.max(1.0));
            let ends = (p[0] - q[0]).norm().max((p[p.len() - 1] - q[q.len() - 1]).norm());
            prop_assert!(fast >= ends - 1e-12);
        }
    }
}
