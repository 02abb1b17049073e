//! The [`Controller`] trait and what every scripted controller shares: the
//! agent-index check and the (de)serialisation of its state.

use serde::{Deserialize, Serialize};

use super::{observed_eta, observed_pose, Checker, Command, OwnView};
use crate::dynamics::Control;
use crate::error::{CoreError, Result};
use crate::sim::Simulator;

/// A seeded, deterministic scripted controller of every agent of one config.
pub trait Controller {
    /// Agents it controls (the config's `n_agents`).
    fn n_agents(&self) -> usize;

    /// Whether [`Controller::command`] reads the view's map.
    fn uses_map(&self) -> bool {
        false
    }

    /// Starts a new episode with the random streams of `seed`.
    fn reset(&mut self, seed: u64);

    /// The collision checker, when the controller has one.
    fn checker_mut(&mut self) -> Option<&mut Checker> {
        None
    }

    /// Makes the collision checks use `obstacles`, the episode's own (they
    /// differ from the config's with `clutter_count`). [`Controller::commands`]
    /// does it from the simulator; drivers that see only observations call it
    /// after each reset.
    fn set_obstacles(&mut self, obstacles: &[crate::geometry::Obstacle]) {
        if let Some(checker) = self.checker_mut() {
            checker.set_obstacles(obstacles);
        }
    }

    /// Starts a new episode, the random streams going on where they are.
    fn restart(&mut self);

    /// The episode's prior map (probability of a target per cell, see
    /// `Simulator::prior`), or `None` without hotspot clusters. Only the
    /// greedy controller uses it; [`Controller::commands`] sets it from the
    /// simulator, drivers that see only observations set it after each reset.
    fn set_prior(&mut self, _prior: Option<&[f64]>) {}

    /// The command of agent `agent`, seeing `view`. Call once per agent and step.
    fn command(&mut self, agent: usize, view: &OwnView) -> Result<Command>;

    /// The command of every agent of `sim`, each from its own view.
    fn commands(&mut self, sim: &Simulator) -> Result<Vec<Command>> {
        let n = sim.config().n_agents;
        if n != self.n_agents() {
            return Err(CoreError::InvalidAction(format!(
                "the controller drives {} agents, the simulator has {n}",
                self.n_agents()
            )));
        }
        self.set_obstacles(&sim.world().obstacles);
        self.set_prior(sim.has_prior().then(|| sim.prior()));
        let mut eta = Vec::new();
        (0..n)
            .map(|agent| {
                if self.uses_map() {
                    observed_eta(sim, agent, &mut eta);
                }
                let view = OwnView {
                    pose: observed_pose(sim, agent),
                    eta: &eta,
                };
                self.command(agent, &view)
            })
            .collect()
    }

    /// The controls of every agent of `sim`, for `Simulator::step`.
    fn controls(&mut self, sim: &Simulator) -> Result<Vec<Control>> {
        Ok(self.commands(sim)?.iter().map(|c| c.control).collect())
    }
}

/// Checks an agent index against the number of agents.
pub(crate) fn check_agent(agent: usize, n: usize) -> Result<()> {
    if agent < n {
        Ok(())
    } else {
        Err(CoreError::InvalidAction(format!(
            "agent index {agent} outside [0, {n})"
        )))
    }
}

/// Reads a controller's state back from bytes (postcard), refusing garbage.
pub(crate) fn read_state<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T> {
    postcard::from_bytes(bytes).map_err(|e| CoreError::Serialization(e.to_string()))
}

pub(crate) fn write_state<T: Serialize>(state: &T) -> Vec<u8> {
    postcard::to_allocvec(state).expect("controller states always serialise")
}
