//! Scripted controllers: the reference policies random search, lawnmower and
//! greedy, run in the core beside the IDC planner.
//!
//! A controller decides one agent at a time from what that agent observes of
//! itself ([`OwnView`]: its own pose and its own map `U_i`, exactly as its
//! observation encodes them, float32 rounding included), never from other
//! agents' state. It returns a [`Command`]: the action in the env's action
//! space and the control `(v, phi)` that action drives once the env decodes it
//! ([`Codec`]), so every check is made on what will really be driven.
//!
//! The collision checks are the core's own ([`Checker`]): held controls are
//! stepped with the environment's arcs and checked with the planner's edge
//! check ([`Rrt::edge_is_free`]), and a pose is *live* when the car can circle
//! there at full lock without touching anything (the same circle forwards or
//! backwards). Without reverse (`v_min >= 0`, the default) a car that stops
//! facing a wall closer than it can turn away from stays there for the rest
//! of the episode, so all three controllers only ever step from live pose to
//! live pose when they can; with `v_min < 0` they also try reverse controls
//! when no forward one is safe, and so back such a car out.
//!
//! Each controller is driven by [`Controller::command`] (one agent, from its
//! view) or [`Controller::controls`] (all agents of a [`Simulator`], their views
//! built as their observations would give them), and [`Controller::reset`]
//! reseeds it. Whatever is random comes from one ChaCha stream per agent,
//! derived from the controller's seed alone.
//!
//! The modules, one concept each (their public items are re-exported here):
//! - `codec`: [`Action`], [`Command`], [`Codec`] (actions to controls and back).
//! - `view`: [`OwnView`] and the pose and map an observation gives an agent.
//! - `checker`: [`Checker`], the collision checks and live poses.
//! - `controller`: the [`Controller`] trait and what every controller shares.
//! - `scripted`: [`Scripted`], any of the three behind one type.
//! - `shield`: [`Shield`], the same checks as a filter on controls chosen
//!   elsewhere (a learned actor's).
//! - [`random_search`], [`lawnmower`], [`greedy`]: the three controllers.
//!
//! [`Rrt::edge_is_free`]: crate::planner::Rrt::edge_is_free
//! [`Simulator`]: crate::sim::Simulator

mod checker;
mod codec;
mod controller;
pub mod greedy;
pub mod lawnmower;
pub mod random_search;
mod scripted;
mod shield;
mod view;

pub(crate) use checker::fallback_rank;
pub use checker::Checker;
pub use codec::{Action, Codec, Command};
pub use controller::Controller;
pub(crate) use controller::{check_agent, read_state, write_state};
pub use greedy::{Greedy, GreedySettings};
pub use lawnmower::{Lawnmower, LawnmowerSettings, Orientation};
pub use random_search::{RandomSearch, RandomSearchSettings};
pub use scripted::Scripted;
pub use shield::Shield;
pub(crate) use view::eta_weight;
pub use view::{decode_pose, obs_dim, observed_eta, observed_pose, OwnView};
