//! The task rules, apart from the world: what an agent earns in a step (its
//! reward terms and, by `reward_mode`, its reward) and when an episode ends.
//! As in MPE2, where a scenario's rewards sit beside a world that only steps,
//! the [`Simulator`](super::Simulator) advances the cars, the scans, the
//! targets and the maps, and measures what each agent did in the step: the
//! uncertainty it removed, the target strength it earned, its new contacts
//! with other agents and whether it ran into a wall or obstacle. These rules
//! turn those measures into rewards and decide when the episode is over
//! (SPEC sections 5 and 6).

use super::StepOutcome;
use crate::config::{Config, RewardMode};

/// The names of the reward terms, in the order of [`RewardTerms::as_array`]:
/// each is the config field that weights it, and the key of the term in the
/// environments' infos.
pub const TERM_NAMES: [&str; 4] = [
    "reward_uncertainty",
    "reward_target",
    "penalty_agent_collision",
    "penalty_obstacle_collision",
];

/// The reward terms of one agent in one step, weighted (penalties negative).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RewardTerms {
    pub uncertainty: f64,
    pub target: f64,
    pub agent_collision: f64,
    pub obstacle_collision: f64,
}

impl RewardTerms {
    /// The terms of an agent that removed `removed` uncertainty, earned
    /// `strength` of target strength, came into `contacts` new contacts with
    /// other agents and hit a wall or obstacle `hits` times in the step,
    /// weighted by `config`'s `reward_*` and `penalty_*` fields.
    pub fn of(config: &Config, removed: f64, strength: f64, contacts: u32, hits: u32) -> Self {
        RewardTerms {
            uncertainty: config.reward_uncertainty * removed,
            target: config.reward_target * strength,
            agent_collision: -config.penalty_agent_collision * contacts as f64,
            obstacle_collision: -config.penalty_obstacle_collision * hits as f64,
        }
    }

    pub fn total(&self) -> f64 {
        self.uncertainty + self.target + self.agent_collision + self.obstacle_collision
    }

    /// The terms in the order of [`TERM_NAMES`].
    pub fn as_array(&self) -> [f64; TERM_NAMES.len()] {
        [
            self.uncertainty,
            self.target,
            self.agent_collision,
            self.obstacle_collision,
        ]
    }
}

/// Each agent's reward from every agent's terms: its own total
/// (`"individual"`), or the team's total for everyone (`"team"`).
pub fn rewards(mode: RewardMode, terms: &[RewardTerms]) -> Vec<f64> {
    let own: Vec<f64> = terms.iter().map(RewardTerms::total).collect();
    match mode {
        RewardMode::Individual => own,
        RewardMode::Team => vec![own.iter().sum(); terms.len()],
    }
}

/// Fills `out.terms` and `out.rewards` from what each agent `i` did in the
/// step: `removed[i]`, `strength[i]` and `out`'s collision counts.
pub(super) fn assign_rewards(
    config: &Config,
    removed: &[f64],
    strength: &[f64],
    out: &mut StepOutcome,
) {
    for i in 0..config.n_agents {
        out.terms[i] = RewardTerms::of(
            config,
            removed[i],
            strength[i],
            out.agent_collisions[i],
            out.obstacle_collisions[i],
        );
    }
    out.rewards = rewards(config.reward_mode, &out.terms);
}

/// The episode has run its `max_steps` steps.
pub fn is_truncated(config: &Config, step: usize) -> bool {
    step >= config.max_steps
}

/// Every target detected (`first_detection` holds each target's first
/// detection time), with `terminate_on_all_detected` set. Never at step 0,
/// so that an episode whose targets are all in sight at the start still has
/// one step that reports its termination; never without targets.
pub fn is_terminated(config: &Config, step: usize, first_detection: &[Option<f64>]) -> bool {
    config.terminate_on_all_detected
        && step > 0
        && !first_detection.is_empty()
        && first_detection.iter().all(Option::is_some)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_terms_are_the_weighted_measures_and_penalties_are_negative() {
        let config = Config {
            reward_uncertainty: 2.0,
            reward_target: 3.0,
            penalty_agent_collision: 0.5,
            penalty_obstacle_collision: 0.25,
            ..Config::default()
        };
        let terms = RewardTerms::of(&config, 0.125, 0.5, 2, 1);
        assert_eq!(terms.as_array(), [0.25, 1.5, -1.0, -0.25]);
        // each term is named after the config field that weights it, in order
        let fields: serde_json::Value = serde_json::from_str(&config.to_json()).unwrap();
        for (name, weight) in TERM_NAMES.iter().zip([2.0, 3.0, 0.5, 0.25]) {
            assert_eq!(fields[name].as_f64(), Some(weight), "{name}");
        }
        assert_eq!(terms.total(), 0.5);
        assert_eq!(
            RewardTerms::of(&config, 0.0, 0.0, 0, 0),
            RewardTerms::default()
        );
    }

    #[test]
    fn team_rewards_give_everyone_the_sum_and_individual_rewards_their_own() {
        let terms = [
            RewardTerms {
                uncertainty: 1.0,
                target: 0.5,
                ..RewardTerms::default()
            },
            RewardTerms {
                agent_collision: -0.25,
                ..RewardTerms::default()
            },
            RewardTerms::default(),
        ];
        assert_eq!(rewards(RewardMode::Individual, &terms), [1.5, -0.25, 0.0]);
        assert_eq!(rewards(RewardMode::Team, &terms), [1.25; 3]);
        assert!(rewards(RewardMode::Team, &[]).is_empty());
    }

    #[test]
    fn an_episode_ends_at_max_steps_or_once_every_target_is_detected() {
        let config = Config {
            max_steps: 10,
            terminate_on_all_detected: true,
            ..Config::default()
        };
        assert!(!is_truncated(&config, 9) && is_truncated(&config, 10));
        let all = [Some(1.0), Some(0.0)];
        assert!(is_terminated(&config, 1, &all));
        assert!(!is_terminated(&config, 0, &all), "never at step 0");
        assert!(!is_terminated(&config, 5, &[Some(1.0), None]));
        assert!(!is_terminated(&config, 5, &[]), "never without targets");
        let keep_going = Config {
            terminate_on_all_detected: false,
            ..config
        };
        assert!(!is_terminated(&keep_going, 5, &all));
    }
}
