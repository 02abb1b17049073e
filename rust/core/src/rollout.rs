//! Whole episodes inside the core: a built-in policy drives a simulator from
//! reset to its last step with no Python in the loop, for the study runner.
//!
//! An episode here is the one the Python environment gives with the same
//! policy: the IDC policy asks every agent for the planner at every step, a
//! scripted controller's [`Command::control`](crate::controllers::Command) is
//! exactly the control the environment decodes from its action, and the
//! simulator is reset with the trial's seed and the controller with the same
//! seed, as `make_policy(name, env, seed)` and `policy.reset(seed)` do.

use rayon::prelude::*;

use crate::action::ActionMode;
use crate::config::Config;
use crate::controllers::{Controller, Greedy, Lawnmower, RandomSearch};
use crate::dynamics::Control;
use crate::error::{CoreError, Result};
use crate::sim::{AgentAction, Simulator};

/// Who decides every agent's action in an episode.
pub enum Driver {
    /// The IDC planner for every agent (the variant is the config's).
    Planner,
    /// A scripted controller (random search, lawnmower, greedy).
    Scripted(Box<dyn Controller + Send>),
}

/// The built-in policies a [`Driver`] can be made of, by name.
pub const DRIVER_NAMES: [&str; 4] = ["idc", "random", "lawnmower", "greedy"];

impl Driver {
    /// The built-in policy `name` (one of [`DRIVER_NAMES`], default settings)
    /// for agents acting in `mode`, as the Python policy classes build it.
    pub fn named(name: &str, config: &Config, mode: ActionMode) -> Result<Driver> {
        Ok(match name {
            "idc" if mode == ActionMode::Control => {
                return Err(CoreError::InvalidAction(
                    "the IDC policy needs action_mode \"hybrid\" or \"discrete\" (the modes with a planner action)".into(),
                ))
            }
            "idc" => Driver::Planner,
            "random" => Driver::Scripted(Box::new(RandomSearch::new(
                config,
                mode,
                Default::default(),
                0,
            )?)),
            "lawnmower" => Driver::Scripted(Box::new(Lawnmower::new(
                config,
                mode,
                Default::default(),
            )?)),
            "greedy" => Driver::Scripted(Box::new(Greedy::new(config, mode, Default::default())?)),
            _ => {
                return Err(CoreError::InvalidAction(format!(
                    "no built-in policy {name:?}; allowed: {}",
                    DRIVER_NAMES.join(", ")
                )))
            }
        })
    }
}

/// Resets `sim` with `seed` (and the driver's randomness with the same seed)
/// and steps it until the episode is truncated or terminated.
pub fn run_episode(sim: &mut Simulator, driver: &mut Driver, seed: u64) -> Result<()> {
    sim.reset(seed)?;
    let n = sim.config().n_agents;
    let planner = vec![AgentAction::Planner; n];
    let mut controls: Vec<Control> = Vec::with_capacity(n);
    if let Driver::Scripted(controller) = driver {
        controller.reset(seed);
    }
    while !(sim.is_truncated() || sim.is_terminated()) {
        match driver {
            Driver::Planner => {
                sim.step_actions(&planner)?;
            }
            Driver::Scripted(controller) => {
                controls.clear();
                controls.extend(controller.commands(sim)?.iter().map(|c| c.control));
                sim.step(&controls)?;
            }
        }
    }
    Ok(())
}

/// One finished simulator per seed (read its metrics and time series), the
/// episodes spread over `threads` worker threads (0: rayon's default). Each
/// episode gets a fresh simulator and a fresh driver from `make_driver`, so
/// results do not depend on the number of threads or on the order of seeds.
pub fn run_episodes<F>(
    config: &Config,
    seeds: &[u64],
    threads: usize,
    make_driver: F,
) -> Result<Vec<Simulator>>
where
    F: Fn() -> Result<Driver> + Sync,
{
    config.validate()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| CoreError::State(format!("cannot start the rollout threads: {e}")))?;
    pool.install(|| {
        seeds
            .par_iter()
            .map(|&seed| {
                let mut sim = Simulator::new(config.clone())?;
                let mut driver = make_driver()?;
                run_episode(&mut sim, &mut driver, seed)?;
                Ok(sim)
            })
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Config {
        Config {
            n_agents: 3,
            max_steps: 30,
            ..Config::default()
        }
    }

    #[test]
    fn a_planner_rollout_is_the_episode_stepped_by_hand() {
        let config = small();
        let mut by_hand = Simulator::new(config.clone()).unwrap();
        by_hand.reset(11).unwrap();
        let planner = vec![AgentAction::Planner; config.n_agents];
        while !by_hand.is_truncated() {
            by_hand.step_actions(&planner).unwrap();
        }
        let sims = run_episodes(&config, &[11, 12], 2, || Ok(Driver::Planner)).unwrap();
        assert_eq!(sims[0].to_bytes(), by_hand.to_bytes());
        assert_eq!(sims[0].step_count(), 30);
        assert_ne!(sims[1].to_bytes(), by_hand.to_bytes());
        // Threads do not change a result.
        let one = run_episodes(&config, &[12, 11], 1, || Ok(Driver::Planner)).unwrap();
        assert_eq!(one[1].to_bytes(), sims[0].to_bytes());
    }

    #[test]
    fn scripted_rollouts_follow_their_controller_step_by_step() {
        let config = small();
        for name in ["random", "lawnmower", "greedy"] {
            for mode in [
                ActionMode::Hybrid,
                ActionMode::Discrete,
                ActionMode::Control,
            ] {
                let mut sim = Simulator::new(config.clone()).unwrap();
                sim.reset(5).unwrap();
                let Driver::Scripted(mut controller) = Driver::named(name, &config, mode).unwrap()
                else {
                    panic!("{name} is scripted");
                };
                controller.reset(5);
                while !sim.is_truncated() {
                    let controls: Vec<Control> = controller
                        .commands(&sim)
                        .unwrap()
                        .iter()
                        .map(|c| c.control)
                        .collect();
                    sim.step(&controls).unwrap();
                }
                let sims =
                    run_episodes(&config, &[5], 1, || Driver::named(name, &config, mode)).unwrap();
                assert_eq!(sims[0].to_bytes(), sim.to_bytes(), "{name} {mode:?}");
            }
        }
    }

    #[test]
    fn unknown_names_and_idc_without_a_planner_action_are_errors() {
        let config = small();
        let err = Driver::named("idc", &config, ActionMode::Control)
            .err()
            .unwrap();
        assert!(err.to_string().contains("hybrid"), "{err}");
        let err = Driver::named("lawnmover", &config, ActionMode::Hybrid)
            .err()
            .unwrap();
        assert!(err.to_string().contains("lawnmower"), "{err}");
    }

    #[test]
    fn an_invalid_config_is_an_error_not_a_panic() {
        let config = Config {
            n_agents: 0,
            ..small()
        };
        assert!(run_episodes(&config, &[1], 1, || Ok(Driver::Planner)).is_err());
    }
}
