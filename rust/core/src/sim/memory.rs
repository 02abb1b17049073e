//! What a simulator holds in memory, part by part: the vector env's figures
//! per sub-environment (`examples/vector_memory`) and its memory estimate.

use std::mem::{size_of, size_of_val};

use super::{Shared, Simulator};
use crate::action::ActionDecoder;
use crate::geometry::Obstacle;
use crate::planner::Plan;
use crate::targets::Motion;

/// Heap bytes of a list's capacity.
fn cap<T>(v: &Vec<T>) -> usize {
    v.capacity() * size_of::<T>()
}

fn obstacles(list: &Vec<Obstacle>) -> usize {
    let vertices = |o: &Obstacle| match o {
        Obstacle::Polygon { vertices } => cap(vertices),
        _ => 0,
    };
    cap(list) + list.iter().map(vertices).sum::<usize>()
}

/// One part of a simulator's memory ([`Simulator::memory_parts`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryPart {
    pub name: &'static str,
    /// Bytes of heap the part holds (capacities, not lengths).
    pub heap: usize,
    /// The simulators that hold this same heap (behind an `Arc`; 1 for a
    /// part of its own): each one's share is `heap / holders`.
    pub holders: usize,
}

impl Simulator {
    /// The heap each part of the state holds, field by field, after the
    /// bytes of the struct itself (`"struct"`, held wherever the simulator
    /// is). Allocator overhead is not counted.
    pub fn memory_parts(&self) -> Vec<MemoryPart> {
        let own = |name, heap| MemoryPart {
            name,
            heap,
            holders: 1,
        };
        let m = &self.metrics;
        let series = &m.series;
        let motion = self.motion.as_ref().map_or(0, |mo| {
            size_of::<Motion>()
                + cap(&mo.headings)
                + cap(&mo.waypoints)
                + cap(&mo.trails)
                + mo.trails.iter().map(cap).sum::<usize>()
                + cap(&mo.seen_by_agent)
                + cap(&mo.seen)
        });
        let plans = self
            .active_plans
            .iter()
            .flatten()
            .map(|p| cap(&p.controls))
            .sum::<usize>();
        let last_plans = self
            .last_plans
            .iter()
            .flatten()
            .map(|p| {
                size_of::<Plan>()
                    + cap(&p.controls)
                    + cap(&p.chosen)
                    + cap(&p.candidates)
                    + p.candidates.iter().map(cap).sum::<usize>()
                    + cap(&p.scores)
                    + cap(&p.removal_rates)
                    + cap(&p.guesses)
                    + p.guesses.iter().map(cap).sum::<usize>()
            })
            .sum::<usize>();
        let s = &self.scratch;
        let (cells, k) = (self.grid.len(), self.config.scan_substeps);
        let mut parts = vec![
            own("struct", size_of::<Simulator>()),
            own(
                "config",
                obstacles(&self.config.obstacles) + cap(&self.config.start_poses),
            ),
            MemoryPart {
                name: "action decoder",
                heap: size_of::<ActionDecoder>(),
                holders: Shared::strong_count(&self.decoder),
            },
            // with the world's bounding circle of each obstacle (collected exactly)
            own(
                "world",
                obstacles(&self.world.obstacles)
                    + self.world.obstacles.len() * size_of::<(crate::geometry::Vec2, f64)>(),
            ),
            own(
                "poses, controls, targets, hotspots",
                cap(&self.poses) + cap(&self.controls) + cap(&self.targets) + cap(&self.hotspots),
            ),
            MemoryPart {
                name: "prior",
                heap: size_of_val(&*self.prior),
                holders: Shared::strong_count(&self.prior),
            },
            own("target motion", motion),
            own("global map", cap(&self.global.last_scan)),
            own(
                "agent maps",
                cap(&self.agent_maps)
                    + self
                        .agent_maps
                        .iter()
                        .map(|map| cap(&map.last_scan))
                        .sum::<usize>(),
            ),
            own(
                "detection times, contacts",
                cap(&self.target_last) + cap(&self.agent_target_last) + cap(&self.contacts),
            ),
            own(
                "perceived",
                cap(&self.perceived) + self.perceived.iter().map(cap).sum::<usize>(),
            ),
            // The cell arrays of `Metrics::new` (two integrals, the instant
            // integrated to and the decay there, 8 bytes each, and a flag per
            // cell) and its decay table of `scan_substeps + 1` gaps.
            own("metrics by cell", cells * (4 * 8 + 1) + (k + 1) * 8),
            own(
                "metrics by agent and target",
                cap(&m.first_detection) + cap(&m.distance) + cap(&m.planner_steps),
            ),
            own(
                "metrics series",
                cap(&series.time)
                    + cap(&series.mean_uncertainty)
                    + cap(&series.total_target_strength)
                    + cap(&series.coverage)
                    + cap(&series.agent_collisions),
            ),
            own("planner streams", cap(&self.planner_rngs)),
            own(
                "plans",
                cap(&self.active_plans) + plans + cap(&self.last_plans) + last_plans,
            ),
            own(
                "step scratch by cell",
                cap(&s.scanners_of_cell) + cap(&s.removed_of_cell),
            ),
            own(
                "step scratch by agent",
                cap(&s.scan_runs)
                    + cap(&s.hits)
                    + cap(&s.detectors_of_target)
                    + cap(&s.detected_this_step)
                    + cap(&s.samples)
                    + cap(&s.arcs)
                    + cap(&s.drives)
                    + cap(&s.removed)
                    + cap(&s.strength),
            ),
        ];
        // The eta tables: one set of entries when tau_target = tau.
        let (cells_table, targets_table) = (&self.eta_table, &self.target_table);
        let one = cells_table.shares_entries_with(targets_table);
        let (heap, holders) = if one {
            (cells_table.heap_bytes(), cells_table.holders() / 2)
        } else {
            let both = cells_table.heap_bytes() + targets_table.heap_bytes();
            (both, cells_table.holders().min(targets_table.holders()))
        };
        parts.push(MemoryPart {
            name: "eta tables",
            heap,
            holders: holders.max(1),
        });
        parts
    }
}

/// A step's reused lists held outside any simulator. Between steps they
/// carry nothing (the per-cell counts are left zero, every other list is
/// cleared or overwritten before it is read), so one set can serve every
/// simulator a thread steps: the vector env keeps one per thread instead of
/// one per sub-environment.
#[derive(Debug, Default)]
pub struct StepScratch(super::Scratch);

impl Simulator {
    /// Exchanges this simulator's step scratch with `scratch`: lend it one
    /// before stepping or resetting, take it back after (a simulator left
    /// with the empty one builds its lists again on its next step).
    pub fn swap_scratch(&mut self, scratch: &mut StepScratch) {
        std::mem::swap(&mut self.scratch, &mut scratch.0);
    }
}
