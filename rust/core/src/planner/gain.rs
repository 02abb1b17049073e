//! The uncertainty a branch would remove on the agent's map: the sum of `eta`
//! over the distinct cells whose centre comes within the sensor radius of one
//! of its states, for every root-to-node branch of a tree at once.

use crate::dynamics::Pose;
use crate::geometry::Vec2;
use crate::grid::Grid;

use super::rrt::Tree;

/// `gains[k]`: the summed `eta` (not normalised) of the distinct cells seen
/// from the states of the branch root..k, root state included.
///
/// One depth-first walk: entering a node counts the cells its edge's states
/// see first, leaving it uncounts them, so each state is visited once however
/// many branches share it. Cells outside `eta` count 0.
pub fn branch_gains(tree: &Tree, grid: &Grid, eta: &[f64], radius: f64) -> Vec<f64> {
    let n = tree.len();
    let nodes = tree.nodes();
    // One allocation for [end | children | mark]: the children of k are
    // children[end[k - 1]..end[k]] (from 0 for the root), in index order.
    let mut scratch = vec![0usize; 3 * n - 1];
    let (end, rest) = scratch.split_at_mut(n);
    let (children, mark) = rest.split_at_mut(n - 1);
    for node in &nodes[1..] {
        end[node.parent] += 1;
    }
    // Block starts, then each block filled from its start up to its end.
    let mut total = 0;
    for e in end.iter_mut() {
        (*e, total) = (total, total + *e);
    }
    for (k, node) in nodes.iter().enumerate().skip(1) {
        children[end[node.parent]] = k;
        end[node.parent] += 1;
    }
    let first_child = |k: usize, end: &[usize]| if k == 0 { 0 } else { end[k - 1] };

    let mut seen = SeenCells::new(grid);
    // The bits of the cells first seen on the current path, in order, and
    // where each node's share of them begins: leaving a node unsees exactly
    // its share.
    let mut log: Vec<usize> = Vec::with_capacity(64);
    let mut gains = vec![0.0; n];
    let enter = |states: &[Pose], mut gain: f64, seen: &mut SeenCells, log: &mut Vec<usize>| {
        for s in states {
            see_new_cells(grid, s.position(), radius, seen, |cell, bit| {
                gain += eta.get(cell).copied().unwrap_or(0.0);
                log.push(bit);
            });
        }
        gain
    };
    gains[0] = enter(&[tree.root()], 0.0, &mut seen, &mut log);
    // (node, next child cursor)
    let mut stack = Vec::with_capacity(16);
    stack.push((0usize, first_child(0, end)));
    while let Some(top) = stack.last_mut() {
        let (node, cursor) = *top;
        if cursor < end[node] {
            top.1 += 1;
            let child = children[cursor];
            mark[child] = log.len();
            gains[child] = enter(tree.edge_states(child), gains[node], &mut seen, &mut log);
            stack.push((child, first_child(child, end)));
        } else {
            for bit in log.drain(mark[node]..) {
                seen.remove(bit);
            }
            stack.pop();
        }
    }
    gains
}

/// A set of cells of a grid, as a bitset of whole words per row: bit `ix %
/// 64` of word `iy * row_words + ix / 64` is cell `(ix, iy)`, so that a
/// state's box, the same columns in every row, is one mask per word of a row.
struct SeenCells {
    words: Vec<u64>,
    row_words: usize,
}

impl SeenCells {
    fn new(grid: &Grid) -> SeenCells {
        let row_words = grid.nx.div_ceil(64);
        SeenCells {
            words: vec![0; row_words * grid.ny],
            row_words,
        }
    }

    /// Removes the cell at bit `bit` of the set (`64 * word + bit in word`).
    fn remove(&mut self, bit: usize) {
        self.words[bit / 64] &= !(1u64 << (bit % 64));
    }
}

/// Below this magnitude a float converts to `i64` exactly once truncated; at
/// and above it every float is a whole number.
const EXACT_TRUNCATION: f64 = 4_503_599_627_370_496.0;

/// `x.ceil().max(0.0) as i64` without a libm call (the baseline x86-64
/// target has no rounding instruction), by truncation.
#[inline]
fn ceil_at_least_zero(x: f64) -> i64 {
    if x.abs() < EXACT_TRUNCATION {
        let t = x as i64;
        (t + i64::from((t as f64) < x)).max(0)
    } else {
        x.ceil().max(0.0) as i64
    }
}

/// `x.floor().min(top) as i64` the same way.
#[inline]
fn floor_at_most(x: f64, top: f64) -> i64 {
    if x.abs() < EXACT_TRUNCATION && top.abs() < EXACT_TRUNCATION {
        let t = x as i64;
        (t - i64::from((t as f64) > x)).min(top as i64)
    } else {
        x.floor().min(top) as i64
    }
}

/// Adds to `seen` the cells whose centre is within `radius` of `p` and calls
/// `new` with each one it did not hold (its index and its bit in `seen`): the cells [`Grid::for_cells_within`]
/// visits (its bounding box and its test `dx * dx + dy * dy <= r * r`), in
/// its order, less those already seen. A branch's next state sees nearly
/// the same cells as the one before, so the test is evaluated only on the
/// unseen cells of the box, found a bitset word at a time.
#[inline]
fn see_new_cells(
    grid: &Grid,
    p: Vec2,
    radius: f64,
    seen: &mut SeenCells,
    mut new: impl FnMut(usize, usize),
) {
    let (px, py, cell_w, cell_h, nx) = (p.x, p.y, grid.cell_w, grid.cell_h, grid.nx);
    // The box of `Grid::for_cells_within`: centres (i + 0.5) * size within
    // [centre - r, centre + r], clamped to the grid.
    let x0 = ceil_at_least_zero((px - radius) / cell_w - 0.5);
    let x1 = floor_at_most((px + radius) / cell_w - 0.5, nx as f64 - 1.0);
    let mut iy = ceil_at_least_zero((py - radius) / cell_h - 0.5);
    let y1 = floor_at_most((py + radius) / cell_h - 0.5, grid.ny as f64 - 1.0);
    if x0 > x1 {
        return;
    }
    let (x0, x1) = (x0 as usize, x1 as usize);
    let (low_word, high_word) = (x0 / 64, x1 / 64);
    let (low_mask, high_mask) = (u64::MAX << (x0 % 64), u64::MAX >> (63 - x1 % 64));
    let r2 = radius * radius;
    // The unseen cells of the box in one word of row `iy`, tested in order.
    let mut test = |iy: i64, w: usize, mask: u64, seen: &mut SeenCells| {
        let at = iy as usize * seen.row_words + w;
        let mut unseen = mask & !seen.words[at];
        if unseen == 0 {
            return;
        }
        let dy = (iy as f64 + 0.5) * cell_h - py;
        let dy2 = dy * dy;
        while unseen != 0 {
            let bit = unseen.trailing_zeros() as usize;
            unseen &= unseen - 1;
            let ix = w * 64 + bit;
            let dx = (ix as f64 + 0.5) * cell_w - px;
            if dx * dx + dy2 <= r2 {
                seen.words[at] |= 1u64 << bit;
                new(iy as usize * nx + ix, at * 64 + bit);
            }
        }
    };
    if low_word == high_word {
        let mask = low_mask & high_mask;
        while iy <= y1 {
            test(iy, low_word, mask, seen);
            iy += 1;
        }
    } else {
        while iy <= y1 {
            test(iy, low_word, low_mask, seen);
            for w in low_word + 1..high_word {
                test(iy, w, u64::MAX, seen);
            }
            test(iy, high_word, high_mask, seen);
            iy += 1;
        }
    }
}

/// The same sum for one explicit list of states (the reference the tree walk
/// is tested against).
pub fn states_gain(states: &[Pose], grid: &Grid, eta: &[f64], radius: f64) -> f64 {
    let mut seen = vec![false; grid.len()];
    let mut gain = 0.0;
    for s in states {
        grid.for_cells_within(s.position(), radius, |c| {
            if !seen[c] {
                seen[c] = true;
                gain += eta.get(c).copied().unwrap_or(0.0);
            }
        });
    }
    gain
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, PlannerSampling};
    use crate::planner::rrt::{Car, Growth, Rrt, RrtSettings};
    use crate::planner::sampling::Sampler;
    use crate::rng::{stream_at, Stream};
    use crate::world::World;
    use rand::Rng;

    #[test]
    fn tree_walk_matches_each_branch_counted_alone() {
        let config = Config::default();
        let world = World::new(150.0, 100.0, vec![]);
        let grid = Grid::new(150.0, 100.0, 20, 10);
        let car = Car::from_config(&config);
        let eta: Vec<f64> = (0..grid.len()).map(|c| (c % 7) as f64 / 7.0).collect();
        let sampler = Sampler::new(&grid, 150.0, 100.0, &eta, PlannerSampling::Importance);
        let mut rrt = Rrt::new(
            &world,
            car,
            RrtSettings {
                control_samples: 3,
                duration_steps: [2, 6],
                heading_weight: car.heading_weight(),
            },
        );
        let mut rng = stream_at(9, Stream::Planner as u64);
        let tree = rrt.build(
            &sampler,
            Pose::new(30.0, 40.0, 1.0),
            40,
            Growth::Tree,
            &mut rng,
        );
        let gains = branch_gains(&tree, &grid, &eta, 20.0);
        for k in 0..tree.len() {
            let (states, _) = tree.branch(k);
            // The same cells added in the same order: the same sum, bit for bit.
            let alone = states_gain(&states, &grid, &eta, 20.0);
            assert_eq!(gains[k].to_bits(), alone.to_bits(), "node {k}");
            // A branch sees at least what its parent's branch sees.
            let parent = tree.nodes()[k].parent;
            assert!(gains[k] >= gains[parent] - 1e-12);
        }
    }

    /// The cells `see_new_cells` reports from `p`, given the cells already seen.
    fn new_cells(grid: &Grid, p: Vec2, radius: f64, seen: &[usize]) -> Vec<usize> {
        let mut set = SeenCells::new(grid);
        for &c in seen {
            let (iy, ix) = (c / grid.nx, c % grid.nx);
            set.words[iy * set.row_words + ix / 64] |= 1 << (ix % 64);
        }
        let mut cells = Vec::new();
        see_new_cells(grid, p, radius, &mut set, |c, _| cells.push(c));
        cells
    }

    fn grid_cells(grid: &Grid, p: Vec2, radius: f64) -> Vec<usize> {
        let mut cells = Vec::new();
        grid.for_cells_within(p, radius, |c| cells.push(c));
        cells
    }

    #[test]
    fn new_cells_are_the_grids_in_its_order_less_the_seen() {
        // Rows of 20 cells (runs inside one bitset word or across two) and
        // of 70 (across words), points inside, on cell edges and centres,
        // outside the area; radii below a cell, between, and beyond the area.
        let grids = [
            Grid::new(150.0, 100.0, 20, 10),
            Grid::new(70.0, 30.0, 70, 3),
            Grid::new(10.0, 10.0, 1, 1),
        ];
        let mut rng = stream_at(4, Stream::Planner as u64);
        for grid in grids {
            for k in 0..3000 {
                let p = match k % 4 {
                    0 => Vec2::new(
                        (rng.random::<f64>() * 1.4 - 0.2) * grid.cell_w * grid.nx as f64,
                        (rng.random::<f64>() * 1.4 - 0.2) * grid.cell_h * grid.ny as f64,
                    ),
                    // Cell corners and centres: ties of the bounding box and the test.
                    1 => Vec2::new(
                        (k % 23) as f64 * grid.cell_w * 0.5,
                        (k % 7) as f64 * grid.cell_h * 0.5,
                    ),
                    _ => Vec2::new(
                        rng.random::<f64>() * grid.cell_w * grid.nx as f64,
                        rng.random::<f64>() * grid.cell_h * grid.ny as f64,
                    ),
                };
                let radius =
                    [0.4, 5.0, 6.25, 20.0, 33.3, 500.0][k % 6] * grid.cell_w.min(10.0) / 7.5;
                let all = grid_cells(&grid, p, radius);
                assert_eq!(new_cells(&grid, p, radius, &[]), all, "{p:?} r {radius}");
                // Every other cell of the grid already seen.
                let seen: Vec<usize> = (0..grid.len()).filter(|c| (c + k) % 2 == 0).collect();
                let unseen: Vec<usize> = all.iter().copied().filter(|c| (c + k) % 2 == 1).collect();
                assert_eq!(
                    new_cells(&grid, p, radius, &seen),
                    unseen,
                    "{p:?} r {radius}"
                );
            }
        }
        let grid = grids[0];
        for p in [Vec2::new(f64::NAN, 5.0), Vec2::new(f64::INFINITY, 5.0)] {
            assert_eq!(new_cells(&grid, p, 20.0, &[]), grid_cells(&grid, p, 20.0));
        }
        assert_eq!(
            new_cells(&grid, Vec2::new(75.0, 50.0), f64::NAN, &[]),
            grid_cells(&grid, Vec2::new(75.0, 50.0), f64::NAN)
        );
    }

    #[test]
    fn rounding_without_libm_matches_ceil_and_floor() {
        let values = [
            -3.5,
            -1.0,
            -0.5,
            -0.0,
            0.0,
            1e-300,
            0.5,
            1.0,
            2.0 - 1e-16,
            7.25,
            1e15 + 0.5,
            4.6e15,
            1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for x in values {
            for v in [x, -x] {
                assert_eq!(ceil_at_least_zero(v), v.ceil().max(0.0) as i64, "{v}");
                for top in [-1.0, 0.0, 19.0, 1e18] {
                    assert_eq!(
                        floor_at_most(v, top),
                        v.floor().min(top) as i64,
                        "{v} {top}"
                    );
                }
            }
        }
    }

    #[test]
    fn hand_counted_cells() {
        // 4 x 1 cells of 10 m, centres at x = 5, 15, 25, 35; radius 6 from
        // x = 10 sees cells 0 and 1 (5 m away), from x = 20 cells 1 and 2.
        let grid = Grid::new(40.0, 10.0, 4, 1);
        let eta = [0.5, 0.25, 1.0, 0.125];
        let states = [Pose::new(10.0, 5.0, 0.0), Pose::new(20.0, 5.0, 0.0)];
        assert_eq!(states_gain(&states, &grid, &eta, 6.0), 1.75);
        assert_eq!(states_gain(&states[..1], &grid, &eta, 6.0), 0.75);
    }
}
