//! The uncertainty a branch would remove on the agent's map: the sum of `eta`
//! over the distinct cells whose centre comes within the sensor radius of one
//! of its states, for every root-to-node branch of a tree at once.

use crate::dynamics::Pose;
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
    // Children in compressed rows: children[start[k]..start[k + 1]].
    let mut start = vec![0usize; n + 1];
    for node in &nodes[1..] {
        start[node.parent + 1] += 1;
    }
    for k in 0..n {
        start[k + 1] += start[k];
    }
    let mut fill = start.clone();
    let mut children = vec![0usize; n.saturating_sub(1)];
    for (k, node) in nodes.iter().enumerate().skip(1) {
        children[fill[node.parent]] = k;
        fill[node.parent] += 1;
    }

    let mut seen = vec![false; grid.len()];
    // The cells first seen on the current path, in order, and where each
    // node's share of them begins: leaving a node unsees exactly its share.
    let mut log: Vec<usize> = Vec::new();
    let mut mark = vec![0usize; n];
    let mut gains = vec![0.0; n];
    let enter = |states: &[Pose], mut gain: f64, seen: &mut [bool], log: &mut Vec<usize>| {
        for s in states {
            grid.for_cells_within(s.position(), radius, |c| {
                if !seen[c] {
                    seen[c] = true;
                    gain += eta.get(c).copied().unwrap_or(0.0);
                    log.push(c);
                }
            });
        }
        gain
    };
    gains[0] = enter(&[tree.root()], 0.0, &mut seen, &mut log);
    // (node, next child cursor)
    let mut stack = vec![(0usize, start[0])];
    while let Some(top) = stack.last_mut() {
        let (node, cursor) = *top;
        if cursor < start[node + 1] {
            top.1 += 1;
            let child = children[cursor];
            mark[child] = log.len();
            gains[child] = enter(tree.edge_states(child), gains[node], &mut seen, &mut log);
            stack.push((child, start[child]));
        } else {
            for c in log.drain(mark[node]..) {
                seen[c] = false;
            }
            stack.pop();
        }
    }
    gains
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
            let alone = states_gain(&states, &grid, &eta, 20.0);
            assert!(
                (gains[k] - alone).abs() < 1e-9,
                "node {k}: {} vs {alone}",
                gains[k]
            );
            // A branch sees at least what its parent's branch sees.
            let parent = tree.nodes()[k].parent;
            assert!(gains[k] >= gains[parent] - 1e-12);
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
