//! [`Scripted`]: any of the three scripted controllers behind one type.

use super::controller::{read_state, write_state};
use super::{Checker, Command, Controller, Greedy, Lawnmower, OwnView, RandomSearch};
use crate::error::Result;

/// Any scripted controller (for the bindings and for whole-episode rollouts).
#[derive(Debug, Clone)]
pub enum Scripted {
    RandomSearch(RandomSearch),
    Lawnmower(Lawnmower),
    Greedy(Greedy),
}

impl Scripted {
    /// The policy name: `"random"`, `"lawnmower"` or `"greedy"`.
    pub fn name(&self) -> &'static str {
        match self {
            Scripted::RandomSearch(_) => "random",
            Scripted::Lawnmower(_) => "lawnmower",
            Scripted::Greedy(_) => "greedy",
        }
    }

    fn inner(&self) -> &dyn Controller {
        match self {
            Scripted::RandomSearch(c) => c,
            Scripted::Lawnmower(c) => c,
            Scripted::Greedy(c) => c,
        }
    }

    fn inner_mut(&mut self) -> &mut dyn Controller {
        match self {
            Scripted::RandomSearch(c) => c,
            Scripted::Lawnmower(c) => c,
            Scripted::Greedy(c) => c,
        }
    }

    /// What changes while it drives (random streams, holds, legs), as bytes.
    pub fn state_bytes(&self) -> Vec<u8> {
        match self {
            Scripted::RandomSearch(c) => c.state_bytes(),
            Scripted::Lawnmower(c) => c.state_bytes(),
            Scripted::Greedy(_) => write_state(&()),
        }
    }

    /// Reads back [`Scripted::state_bytes`] of a controller built the same
    /// way; bytes that do not fit are refused and change nothing.
    pub fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        match self {
            Scripted::RandomSearch(c) => c.load_state(bytes),
            Scripted::Lawnmower(c) => c.load_state(bytes),
            Scripted::Greedy(_) => read_state::<()>(bytes),
        }
    }
}

impl Controller for Scripted {
    fn n_agents(&self) -> usize {
        self.inner().n_agents()
    }

    fn uses_map(&self) -> bool {
        self.inner().uses_map()
    }

    fn reset(&mut self, seed: u64) {
        self.inner_mut().reset(seed)
    }

    fn checker_mut(&mut self) -> Option<&mut Checker> {
        self.inner_mut().checker_mut()
    }

    fn set_prior(&mut self, prior: Option<&[f64]>) {
        self.inner_mut().set_prior(prior)
    }

    fn restart(&mut self) {
        self.inner_mut().restart()
    }

    fn command(&mut self, agent: usize, view: &OwnView) -> Result<Command> {
        self.inner_mut().command(agent, view)
    }
}
