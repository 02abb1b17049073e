//! The IDC planner (SPEC section 8; the paper's "An Integrated Decision and
//! Control using RRT"), a pure module: it reads one agent's view of the
//! simulator and returns a plan of whole-step controls, drawing only from the
//! random generator it is given.
//!
//! - [`frechet`]: discrete Frechet distance, the paper's cost `J`.
//! - [`hull`]: convex hull area, the paper's alternative cost.
//! - [`sampling`]: importance sampling of configurations from `U_i`.
//! - [`rrt`]: the kinodynamic RRT (Build-RRT with `Flag` 0 or 1, Extend-RRT).
//! - [`gain`]: the uncertainty a branch would remove.
//! - [`guess`]: guessed neighbour trajectories.
//! - [`plan`](mod@plan): one decision, [`plan()`].

pub mod frechet;
pub mod gain;
pub mod guess;
pub mod hull;
pub mod plan;
pub mod rrt;
pub mod sampling;

pub use frechet::discrete_frechet;
pub use hull::{convex_hull, hull_area};
pub use plan::{plan, Plan, PlanInput, PlannerSettings};
pub use rrt::{Car, Growth, Node, Rrt, RrtSettings, Tree};
pub use sampling::Sampler;
