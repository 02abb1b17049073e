//! The uncertainty grid (the paper's cells Xi_ij) and which cells a sensor sees.

use std::ops::Range;

use serde::{Deserialize, Serialize};

use crate::geometry::Vec2;

/// `nx x ny` cells over `[0, width] x [0, height]`; cell `(ix, iy)` has index `iy * nx + ix`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    pub nx: usize,
    pub ny: usize,
    pub cell_w: f64,
    pub cell_h: f64,
}

impl Grid {
    pub fn new(width: f64, height: f64, nx: usize, ny: usize) -> Self {
        Grid {
            nx,
            ny,
            cell_w: width / nx as f64,
            cell_h: height / ny as f64,
        }
    }

    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn centre(&self, cell: usize) -> Vec2 {
        let (ix, iy) = (cell % self.nx, cell / self.nx);
        Vec2::new(
            (ix as f64 + 0.5) * self.cell_w,
            (iy as f64 + 0.5) * self.cell_h,
        )
    }

    /// The cell holding `p` (points on the far walls belong to the last cells).
    pub fn cell_of(&self, p: Vec2) -> usize {
        let ix = ((p.x / self.cell_w).floor().max(0.0) as usize).min(self.nx - 1);
        let iy = ((p.y / self.cell_h).floor().max(0.0) as usize).min(self.ny - 1);
        iy * self.nx + ix
    }

    /// The columns and rows `(x0, x1, y0, y1)` (inclusive) of the cells whose
    /// centres may lie within `radius` of `p`: those within `radius` along
    /// each axis (a first index past the last, or a last one below the
    /// first, where there are none).
    #[inline]
    fn box_within(&self, p: Vec2, radius: f64) -> (i64, i64, i64, i64) {
        let range = |centre: f64, size: f64, count: usize| {
            // Centres are at (i + 0.5) * size; keep those in [centre - r, centre + r].
            let lo = first_index((centre - radius) / size - 0.5, count);
            let hi = last_index((centre + radius) / size - 0.5, count);
            (lo, hi)
        };
        let (x0, x1) = range(p.x, self.cell_w, self.nx);
        let (y0, y1) = range(p.y, self.cell_h, self.ny);
        (x0, x1, y0, y1)
    }

    /// The cells of [`Grid::for_cells_within`], in the same order, as runs of
    /// one row: `visit(start..end)` for each row that has any, bottom row first.
    ///
    /// A row's cells within the disc are one run: along a row `dx` (computed
    /// as `for_cells_within` does) never decreases as the column grows, so
    /// `dx * dx` falls, then rises, and the test `dx * dx + dy * dy <= r^2`
    /// holds on one interval of columns. The run's ends are found by testing
    /// inward from the ends of the disc's box, so only the cells outside the
    /// disc and the two end cells are tested (a test against the cell-by-cell
    /// walk over grids, centres and radii checks the same cells come out).
    pub fn for_rows_within(&self, p: Vec2, radius: f64, mut visit: impl FnMut(Range<usize>)) {
        let (x0, x1, y0, y1) = self.box_within(p, radius);
        if x0 > x1 {
            return;
        }
        let r2 = radius * radius;
        let (first, last) = (x0 as f64, x1 as f64);
        for iy in y0..=y1 {
            let dy = (iy as f64 + 0.5) * self.cell_h - p.y;
            let dy2 = dy * dy;
            // Columns as whole f64 (`ix as f64` exactly) beside their index.
            let inside = |ix: f64| {
                let dx = (ix + 0.5) * self.cell_w - p.x;
                dx * dx + dy2 <= r2
            };
            let (mut lo, mut lo_index) = (first, x0 as usize);
            while !inside(lo) {
                if lo == last {
                    break;
                }
                (lo, lo_index) = (lo + 1.0, lo_index + 1);
            }
            if !inside(lo) {
                continue; // the whole row is outside
            }
            let (mut hi, mut hi_index) = (last, x1 as usize);
            while hi > lo && !inside(hi) {
                (hi, hi_index) = (hi - 1.0, hi_index - 1);
            }
            let row = iy as usize * self.nx;
            visit(row + lo_index..row + hi_index + 1);
        }
    }

    /// Calls `visit` with every cell whose centre is within `radius` of `p`.
    pub fn for_cells_within(&self, p: Vec2, radius: f64, mut visit: impl FnMut(usize)) {
        let (x0, x1, y0, y1) = self.box_within(p, radius);
        let r2 = radius * radius;
        for iy in y0..=y1 {
            let dy = (iy as f64 + 0.5) * self.cell_h - p.y;
            for ix in x0..=x1 {
                let dx = (ix as f64 + 0.5) * self.cell_w - p.x;
                if dx * dx + dy * dy <= r2 {
                    visit(iy as usize * self.nx + ix as usize);
                }
            }
        }
    }
}

/// `ceil(q).max(0) as i64`, the first of `count` indices at or after `q`,
/// where that is below `count`; `count` (past the last) where it is not.
/// Without SSE4.1 `ceil` is a software routine of some 30 instructions and
/// the saturating conversion another five; a scan takes four of these for
/// every agent at every sensing instant.
#[inline]
fn first_index(q: f64, count: usize) -> i64 {
    if q >= count as f64 {
        return count as i64;
    }
    if q > 0.0 {
        // SAFETY: q lies in (0, count), count at most a grid side (4096):
        // finite and far inside the range of i64.
        let t = unsafe { q.to_int_unchecked::<i64>() };
        t + ((t as f64) < q) as i64
    } else {
        0 // at most 0, or NaN: `ceil(q).max(0)` is 0
    }
}

/// `floor(q).min(count - 1) as i64`, the last of `count` indices at or
/// before `q`, where that is 0 or more; -1 (before the first) where it is not.
#[inline]
fn last_index(q: f64, count: usize) -> i64 {
    let last = count as i64 - 1;
    if q < 0.0 {
        return -1;
    }
    if q < last as f64 {
        // SAFETY: q lies in [0, count - 1): finite and far inside the range of i64.
        unsafe { q.to_int_unchecked::<i64>() }
    } else {
        last // at least the last, or NaN: `floor(q).min(last)` is the last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_indices_are_the_clamped_ceil_and_floor() {
        // As indices of a box of `count` cells: the first exactly
        // `ceil(q).max(0)` and the last `floor(q).min(count - 1)` wherever
        // those lie within the cells, and past the last / before the first
        // exactly where they do not (an empty box either way).
        let mut values = vec![0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 2.5, -2.5, 1e-300, -1e-300];
        values.extend([
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN,
        ]);
        values.extend([
            f64::NAN,
            4095.0,
            4095.5,
            4096.0,
            4096.5,
            19.0,
            19.5,
            20.0,
            9.0,
            9.5,
        ]);
        let mut draws = crate::rng::XorShift::new(0x9E37_79B9_7F4A_7C15);
        for _ in 0..100_000 {
            let x = draws.next_u64();
            values.push((x >> 11) as f64 / (1u64 << 53) as f64 * 60.0 - 20.0);
            values.push(((x >> 11) % 100) as f64 * 0.5 - 10.0); // whole and half values
            values.push(f64::from_bits(x)); // any finite or not
        }
        for count in [1usize, 3, 10, 20, 4096] {
            let top = count as i64 - 1;
            for &q in &values {
                let (first, last) = (first_index(q, count), last_index(q, count));
                let ceil = q.ceil().max(0.0);
                if ceil <= top as f64 {
                    assert_eq!(first, ceil as i64, "{q:e} of {count}");
                } else {
                    assert_eq!(first, count as i64, "{q:e} of {count}");
                }
                let floor = q.floor().min(top as f64);
                if floor >= 0.0 {
                    assert_eq!(last, floor as i64, "{q:e} of {count}");
                } else {
                    assert_eq!(last, -1, "{q:e} of {count}");
                }
            }
        }
    }

    fn cells_within(g: &Grid, p: Vec2, r: f64) -> Vec<usize> {
        let mut v = Vec::new();
        g.for_cells_within(p, r, |c| v.push(c));
        v.sort();
        v
    }

    #[test]
    fn scanned_cells_match_hand_computed_sets() {
        // 150 x 100 m in 20 x 10 cells: 7.5 x 10 m, centres at (3.75 + 7.5 i, 5 + 10 j).
        let g = Grid::new(150.0, 100.0, 20, 10);
        // At a corner centre with r = 5: only that cell.
        assert_eq!(cells_within(&g, Vec2::new(3.75, 5.0), 5.0), vec![0]);
        // r = 7.5 reaches the right neighbour (distance 7.5) but not the upper one (10).
        assert_eq!(cells_within(&g, Vec2::new(3.75, 5.0), 7.5), vec![0, 1]);
        // From (7.5, 10), the corner shared by cells 0, 1, 20, 21: each centre is
        // sqrt(3.75^2 + 5^2) = 6.25 m away.
        assert_eq!(
            cells_within(&g, Vec2::new(7.5, 10.0), 6.25),
            vec![0, 1, 20, 21]
        );
        assert!(cells_within(&g, Vec2::new(7.5, 10.0), 6.24).is_empty());
    }

    #[test]
    fn scanned_cells_match_brute_force() {
        let g = Grid::new(150.0, 100.0, 20, 10);
        for (x, y, r) in [
            (0.0, 0.0, 20.0),
            (75.0, 50.0, 20.0),
            (149.0, 99.0, 33.0),
            (-10.0, 50.0, 15.0),
        ] {
            let p = Vec2::new(x, y);
            let brute: Vec<usize> = (0..g.len())
                .filter(|&c| (g.centre(c) - p).norm() <= r)
                .collect();
            assert_eq!(cells_within(&g, p, r), brute, "at {p:?} r {r}");
        }
    }

    #[test]
    fn rows_within_are_the_cells_within_in_order() {
        // Grids with square, wide and tall cells; centres on cell centres,
        // edges and corners, off the area, random; radii from below half a
        // cell to past the area, and the exact distances of centres (ties).
        let mut draws = crate::rng::XorShift::new(0x2545_F491_4F6C_DD1D);
        let mut uniform = |lo: f64, hi: f64| draws.uniform(lo, hi);
        let grids = [
            Grid::new(150.0, 100.0, 20, 10),
            Grid::new(160.0, 80.0, 160, 80),
            Grid::new(100.0, 100.0, 7, 3),
            Grid::new(30.0, 200.0, 3, 41),
            Grid::new(1.0, 1.0, 1, 1),
        ];
        let mut checked = 0;
        for g in &grids {
            let (w, h) = (g.cell_w * g.nx as f64, g.cell_h * g.ny as f64);
            let mut points = vec![
                Vec2::new(0.0, 0.0),
                Vec2::new(w, h),
                Vec2::new(g.cell_w, g.cell_h),
                Vec2::new(0.5 * g.cell_w, 0.5 * g.cell_h),
                Vec2::new(-3.0, 0.5 * h),
                Vec2::new(w + 3.0, -2.0),
            ];
            let mut radii = vec![0.0, 0.1, 0.5 * g.cell_w, g.cell_w, 6.25, 20.0, 55.0, 1e4];
            for _ in 0..300 {
                points.push(Vec2::new(uniform(-5.0, w + 5.0), uniform(-5.0, h + 5.0)));
                radii.push(uniform(0.0, 0.6 * w.max(h)));
            }
            for (k, &p) in points.iter().enumerate() {
                // the distance to some centre, exactly as a radius
                let c = g.centre(k * 7919 % g.len());
                radii.push((c - p).norm());
                for &r in &radii {
                    let mut rows = Vec::new();
                    g.for_rows_within(p, r, |run| rows.extend(run));
                    let mut cells = Vec::new();
                    g.for_cells_within(p, r, |c| cells.push(c));
                    assert_eq!(rows, cells, "{p:?} r {r}");
                    checked += cells.len();
                }
                radii.pop();
            }
        }
        assert!(checked > 1_000_000, "{checked}");
    }

    #[test]
    fn cell_of_points() {
        let g = Grid::new(150.0, 100.0, 20, 10);
        assert_eq!(g.cell_of(Vec2::new(0.0, 0.0)), 0);
        assert_eq!(g.cell_of(Vec2::new(150.0, 100.0)), 199);
        assert_eq!(g.cell_of(Vec2::new(8.0, 12.0)), 21);
    }
}
