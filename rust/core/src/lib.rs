//! coopsearch-core: the stepping core of coopsearch-env, a multi-agent
//! environment for cooperative target search without communication, after
//! Bera, Bardhan and Suresh, "An Integrated Decision and Control Theoretic
//! Solution to Multi-Agent Co-Operative Search Problems".
//!
//! Pure Rust, no Python: the pyo3 crate `rust/python` wraps it.

pub mod action;
pub mod config;
pub mod controllers;
pub mod dynamics;
pub mod error;
pub mod geometry;
pub mod grid;
pub mod layout;
pub mod learned;
pub mod metrics;
pub mod observation;
pub mod perception;
pub mod planner;
pub mod prior;
pub mod render;
pub mod rng;
pub mod rollout;
pub mod sim;
pub mod spawn;
pub mod targets;
pub mod uncertainty;
pub mod vector;
pub mod world;

pub use config::{
    Config, MapSharing, NeighborGuess, PlannerCost, PlannerSampling, PlannerVariant, RewardMode,
    SpawnMode, TargetMotion,
};
pub use dynamics::{Control, Pose};
pub use error::{CoreError, Result};
pub use sim::{RewardTerms, Simulator, StepOutcome};
