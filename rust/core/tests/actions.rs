//! The simulator's own decoding of normalised actions (`step_normalised`):
//! the path of the ParallelEnv and the Gymnasium env.

use coopsearch_core::action::{ActionMode, Actions, PLANNER_ACTION};
use coopsearch_core::sim::AgentAction;
use coopsearch_core::{Config, Simulator};

fn config(mode: ActionMode, clip: bool) -> Config {
    Config {
        n_agents: 4,
        max_steps: 40,
        action_mode: mode,
        clip_actions: clip,
        ..Config::default()
    }
}

fn started(config: Config, seed: u64) -> Simulator {
    let mut sim = Simulator::new(config).unwrap();
    sim.reset(seed).unwrap();
    sim
}

/// A reproducible stream of numbers in [0, 1).
struct Lcg(u64);

impl Lcg {
    fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn normalised_steps_drive_the_decoded_actions_bit_for_bit() {
    for mode in [
        ActionMode::Hybrid,
        ActionMode::Control,
        ActionMode::Discrete,
    ] {
        let mut by_rows = started(config(mode, false), 7);
        let mut by_actions = started(config(mode, false), 7);
        let mut rng = Lcg(3);
        let n = 4;
        for step in 0..30 {
            let out = if mode == ActionMode::Discrete {
                let rows: Vec<i64> = (0..n)
                    .map(|_| (rng.unit() * (PLANNER_ACTION + 1) as f64) as i64)
                    .collect();
                let decoded: Vec<AgentAction> = rows
                    .iter()
                    .map(|&k| by_actions.decoder().decode_discrete(k).unwrap())
                    .collect();
                let a = by_rows.step_normalised(Actions::Discrete(&rows)).unwrap();
                (a, by_actions.step_actions(&decoded).unwrap())
            } else {
                let width = mode.width();
                let mut rows: Vec<f64> = (0..n * width).map(|_| 2.0 * rng.unit() - 1.0).collect();
                if mode == ActionMode::Hybrid {
                    // the planner now and then, never all the time
                    for i in 0..n {
                        rows[i * width + 2] = if (step + i) % 5 == 0 { 0.5 } else { -0.5 };
                    }
                }
                let decoded: Vec<AgentAction> = rows
                    .chunks(width)
                    .map(|a| by_actions.decoder().decode_continuous(a).unwrap())
                    .collect();
                let a = by_rows.step_normalised(Actions::Continuous(&rows)).unwrap();
                (a, by_actions.step_actions(&decoded).unwrap())
            };
            assert_eq!(out.0, out.1, "{mode:?} step {step}");
            assert_eq!(
                by_rows.to_bytes(),
                by_actions.to_bytes(),
                "{mode:?} step {step}"
            );
        }
    }
}

#[test]
fn bad_actions_name_the_agent_and_the_allowed_values_and_change_nothing() {
    let mut sim = started(config(ActionMode::Hybrid, false), 1);
    sim.step_normalised(Actions::Continuous(&[0.0; 12]))
        .unwrap();
    let before = sim.to_bytes();
    let mut nan = [0.0; 12];
    nan[3 * 3 + 1] = f64::NAN;
    let mut wide = [0.0; 12];
    wide[2 * 3 + 2] = 1.5;
    for (rows, agent, problem) in [
        (
            nan,
            "agent_3",
            "is not finite: [0.0, NaN, 0.0] (action[1] is NaN)",
        ),
        (
            wide,
            "agent_2",
            "is out of range: [0.0, 0.0, 1.5] (action[2] = 1.5 is outside [-1, 1])",
        ),
    ] {
        let err = sim
            .step_normalised(Actions::Continuous(&rows))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(&format!("action of '{agent}' {problem}")),
            "{err}"
        );
        assert!(err.contains("expected 3 real numbers in [-1, 1]"), "{err}");
        assert_eq!(sim.to_bytes(), before);
    }
    let err = sim
        .step_normalised(Actions::Continuous(&[0.0; 8]))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("shape (n_agents, width) = (4, 3), got 8"),
        "{err}"
    );
    let err = sim
        .step_normalised(Actions::Discrete(&[0; 4]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("integer actions given"), "{err}");
    assert_eq!(sim.to_bytes(), before);

    let mut discrete = started(config(ActionMode::Discrete, true), 1);
    let before = discrete.to_bytes();
    for bad in [12, -1, i64::MAX] {
        let err = discrete
            .step_normalised(Actions::Discrete(&[0, bad, 3, 3]))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(&format!("action of 'agent_1' is out of range: {bad}")),
            "{err}"
        );
        assert!(err.contains("expected an integer in [0, 11]"), "{err}");
        assert!(err.contains("clip_actions does not apply"), "{err}");
    }
    assert_eq!(discrete.to_bytes(), before);
}

#[test]
fn clip_actions_clips_continuous_actions_to_the_range_ends() {
    let mut clipped = started(config(ActionMode::Control, true), 5);
    let mut exact = started(config(ActionMode::Control, false), 5);
    let wild = [7.0, -3.0, -2.0, 1.5, 0.5, 0.25, -9e18, 9e18];
    let ends = [1.0, -1.0, -1.0, 1.0, 0.5, 0.25, -1.0, 1.0];
    clipped.step_normalised(Actions::Continuous(&wild)).unwrap();
    exact.step_normalised(Actions::Continuous(&ends)).unwrap();
    assert_eq!(clipped.poses(), exact.poses());
    let err = exact
        .step_normalised(Actions::Continuous(&wild))
        .unwrap_err()
        .to_string();
    assert!(err.contains("clip_actions=True"), "{err}");
}

#[test]
fn the_action_fields_are_config_fields_and_survive_a_snapshot() {
    let c = Config::from_json(r#"{"action_mode": "discrete", "clip_actions": true}"#).unwrap();
    assert_eq!(
        (c.action_mode, c.clip_actions),
        (ActionMode::Discrete, true)
    );
    assert_eq!(Config::from_json(&c.to_json()).unwrap(), c);
    let d = Config::default();
    assert_eq!((d.action_mode, d.clip_actions), (ActionMode::Hybrid, false));
    let err = Config::from_json(r#"{"action_mode": "joystick"}"#)
        .unwrap_err()
        .to_string();
    assert!(err.contains("`action_mode`"), "{err}");
    for name in ActionMode::NAMES {
        assert!(err.contains(name), "{err}");
        assert_eq!(ActionMode::parse(name).unwrap().name(), name);
    }
    let sim = started(c, 2);
    let loaded = Simulator::from_bytes(&sim.to_bytes()).unwrap();
    assert_eq!(loaded.decoder().space_spec(), ("discrete", 12));
    assert_eq!(
        loaded.decoder().decode_discrete(PLANNER_ACTION as i64),
        Ok(AgentAction::Planner)
    );
}
