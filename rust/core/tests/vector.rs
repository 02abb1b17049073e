//! The vector environment against its promises (`src/vector.rs`): sub-environment
//! `i` reset with seed `s + i` is the single [`Simulator`] reset with `s + i` and
//! given the same actions; results do not depend on the number of threads; the
//! three autoreset modes start the next episode as documented (seeded by
//! [`episode_seed`]); and a refused call changes no sub-environment.

use coopsearch_core::action::ActionMode;
use coopsearch_core::observation::observations;
use coopsearch_core::sim::AgentAction;
use coopsearch_core::vector::{episode_seed, Actions, Autoreset, StepBuffers, VectorSim};
use coopsearch_core::{Config, CoreError, Simulator};

const SEED: u64 = 41;

/// A small world whose episodes end after `max_steps` steps.
fn config(max_steps: usize) -> Config {
    Config {
        n_agents: 3,
        n_targets: 4,
        max_steps,
        ..Config::default()
    }
}

fn vector(
    c: &Config,
    e: usize,
    mode: ActionMode,
    autoreset: Autoreset,
    threads: usize,
) -> VectorSim {
    let c = Config {
        action_mode: mode,
        ..c.clone()
    };
    VectorSim::new(c, e, autoreset, Some(threads), 0).unwrap()
}

/// Owned output buffers of one step (the caller's side of [`StepBuffers`]).
#[derive(Clone, PartialEq, Debug)]
struct Out {
    obs: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    terms: Vec<f32>,
    agent_collisions: Vec<i32>,
    obstacle_collisions: Vec<i32>,
    detections: Vec<i32>,
    used_planner: Vec<bool>,
    finished: Vec<bool>,
    was_reset: Vec<bool>,
    final_obs: Vec<f32>,
    episode: Vec<f64>,
}

impl Out {
    fn new(v: &VectorSim) -> Self {
        let (e, n, d) = (v.num_envs(), v.n_agents(), v.obs_dim());
        let k = v.metric_names().len();
        Out {
            obs: vec![0.0; e * n * d],
            rewards: vec![0.0; e * n],
            terminated: vec![false; e * n],
            truncated: vec![false; e * n],
            terms: vec![0.0; e * n * 4],
            agent_collisions: vec![0; e * n],
            obstacle_collisions: vec![0; e * n],
            detections: vec![0; e * n],
            used_planner: vec![false; e * n],
            finished: vec![false; e],
            was_reset: vec![false; e],
            // a sentinel, to see which rows a step writes
            final_obs: vec![-7.0; e * n * d],
            episode: vec![0.0; e * k],
        }
    }

    fn buffers(&mut self) -> StepBuffers<'_> {
        StepBuffers {
            obs: &mut self.obs,
            rewards: &mut self.rewards,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            terms: &mut self.terms,
            agent_collisions: &mut self.agent_collisions,
            obstacle_collisions: &mut self.obstacle_collisions,
            detections: &mut self.detections,
            used_planner: &mut self.used_planner,
            finished: &mut self.finished,
            was_reset: &mut self.was_reset,
            final_obs: &mut self.final_obs,
            episode: &mut self.episode,
        }
    }

    /// Every value as bits (NaN metrics compare equal to themselves).
    fn bits(&self) -> Vec<u64> {
        let f32s = [&self.obs, &self.rewards, &self.terms, &self.final_obs];
        let i32s = [
            &self.agent_collisions,
            &self.obstacle_collisions,
            &self.detections,
        ];
        let bools = [
            &self.terminated,
            &self.truncated,
            &self.used_planner,
            &self.finished,
            &self.was_reset,
        ];
        let mut out: Vec<u64> = Vec::new();
        out.extend(
            f32s.iter()
                .flat_map(|v| v.iter().map(|x| x.to_bits() as u64)),
        );
        out.extend(i32s.iter().flat_map(|v| v.iter().map(|&x| x as u32 as u64)));
        out.extend(bools.iter().flat_map(|v| v.iter().map(|&x| x as u64)));
        out.extend(self.episode.iter().map(|x| x.to_bits()));
        out
    }

    /// Sub-environment `i`'s rows of the observations.
    fn obs_row<'a>(&'a self, v: &VectorSim, i: usize) -> &'a [f32] {
        let chunk = v.n_agents() * v.obs_dim();
        &self.obs[i * chunk..(i + 1) * chunk]
    }

    fn final_obs_row<'a>(&'a self, v: &VectorSim, i: usize) -> &'a [f32] {
        let chunk = v.n_agents() * v.obs_dim();
        &self.final_obs[i * chunk..(i + 1) * chunk]
    }
}

/// Deterministic actions in [-1, 1] (hybrid: the planner for some agents), or
/// discrete indices covering the primitives and the planner.
struct Script {
    state: u64,
}

impl Script {
    fn next_unit(&mut self) -> f64 {
        self.state = self
            .state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn continuous(&mut self, v: &VectorSim, planner_every: usize, step: usize) -> Vec<f64> {
        let width = v.decoder().mode.width();
        let rows = v.num_envs() * v.n_agents();
        let mut out = Vec::with_capacity(rows * width);
        for row in 0..rows {
            out.push(self.next_unit());
            out.push(self.next_unit());
            if width == 3 {
                let plan = planner_every > 0 && (row + step).is_multiple_of(planner_every);
                out.push(if plan { 1.0 } else { -1.0 });
            }
        }
        out
    }

    fn discrete(&mut self, v: &VectorSim) -> Vec<i64> {
        let top = v.decoder().n_discrete() as f64;
        (0..v.num_envs() * v.n_agents())
            .map(|_| (((self.next_unit() + 1.0) / 2.0 * top) as i64).min(top as i64 - 1))
            .collect()
    }
}

/// One batch of actions for `v` in its mode, and the same actions decoded,
/// row `i * n + agent`.
enum Batch {
    Continuous(Vec<f64>),
    Discrete(Vec<i64>),
}

impl Batch {
    fn of(script: &mut Script, v: &VectorSim, step: usize) -> Self {
        match v.decoder().mode {
            ActionMode::Discrete => Batch::Discrete(script.discrete(v)),
            _ => Batch::Continuous(script.continuous(v, 5, step)),
        }
    }

    fn actions(&self) -> Actions<'_> {
        match self {
            Batch::Continuous(a) => Actions::Continuous(a),
            Batch::Discrete(a) => Actions::Discrete(a),
        }
    }

    fn decoded(&self, v: &VectorSim) -> Vec<AgentAction> {
        let d = v.decoder();
        match self {
            Batch::Continuous(a) => a
                .chunks(d.mode.width())
                .map(|x| d.decode_continuous(x).unwrap())
                .collect(),
            Batch::Discrete(a) => a.iter().map(|&x| d.decode_discrete(x).unwrap()).collect(),
        }
    }
}

fn seeds(e: usize) -> Vec<u64> {
    (0..e as u64).map(|i| SEED + i).collect()
}

fn reset(v: &mut VectorSim, out: &mut Out) {
    v.reset(&seeds(v.num_envs()), &mut out.obs).unwrap();
}

/// A simulator of `v`'s config (its action mode included) reset with `seed`.
fn fresh_like(v: &VectorSim, seed: u64) -> Simulator {
    fresh(v.env(0).unwrap().config(), seed)
}

fn fresh(c: &Config, seed: u64) -> Simulator {
    let mut sim = Simulator::new(c.clone()).unwrap();
    sim.reset(seed).unwrap();
    sim
}

/// The episode metrics of `sim` as bits (some are NaN until they happen).
fn summary(sim: &Simulator) -> Vec<u64> {
    sim.metrics()
        .summary()
        .iter()
        .map(|(_, x)| x.to_bits())
        .collect()
}

fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|x| x.to_bits()).collect()
}

fn states(v: &VectorSim) -> Vec<Vec<u8>> {
    (0..v.num_envs())
        .map(|i| v.env(i).unwrap().to_bytes())
        .collect()
}

#[test]
fn sub_environment_i_is_the_simulator_seeded_s_plus_i_given_the_same_actions() {
    for mode in [
        ActionMode::Hybrid,
        ActionMode::Control,
        ActionMode::Discrete,
    ] {
        let c = config(6);
        let e = 3;
        let mut v = vector(&c, e, mode, Autoreset::Disabled, 2);
        let mut out = Out::new(&v);
        reset(&mut v, &mut out);
        let mut sims: Vec<Simulator> = seeds(e).into_iter().map(|s| fresh_like(&v, s)).collect();
        let n = c.n_agents;
        for (i, sim) in sims.iter().enumerate() {
            assert_eq!(out.obs_row(&v, i), observations(sim), "{mode:?} reset {i}");
            assert_eq!(v.env(i).unwrap().to_bytes(), sim.to_bytes());
        }
        let mut script = Script { state: 5 };
        for step in 0..c.max_steps {
            let batch = Batch::of(&mut script, &v, step);
            v.step(batch.actions(), out.buffers()).unwrap();
            let decoded = batch.decoded(&v);
            for (i, sim) in sims.iter_mut().enumerate() {
                let outcome = sim.step_actions(&decoded[i * n..(i + 1) * n]).unwrap();
                let what = format!("{mode:?} step {step} sub-environment {i}");
                assert_eq!(v.env(i).unwrap().to_bytes(), sim.to_bytes(), "{what}");
                assert_eq!(out.obs_row(&v, i), observations(sim), "{what}");
                let rows = i * n..(i + 1) * n;
                let rewards: Vec<f32> = outcome.rewards.iter().map(|&r| r as f32).collect();
                assert_eq!(out.rewards[rows.clone()], rewards[..], "{what}");
                let terms: Vec<f32> = outcome
                    .terms
                    .iter()
                    .flat_map(|t| t.as_array().map(|x| x as f32))
                    .collect();
                assert_eq!(out.terms[i * n * 4..(i + 1) * n * 4], terms[..], "{what}");
                assert_eq!(out.used_planner[rows.clone()], outcome.used_planner[..]);
                let mut detections = vec![0; n];
                for &(agent, _) in &outcome.detections {
                    detections[agent] += 1;
                }
                assert_eq!(out.detections[rows.clone()], detections[..], "{what}");
                assert!(out.terminated[rows.clone()]
                    .iter()
                    .all(|&t| t == sim.is_terminated()));
                assert!(out.truncated[rows].iter().all(|&t| t == sim.is_truncated()));
                assert_eq!(out.finished[i], sim.is_done(), "{what}");
            }
        }
        // the episodes ran to max_steps, and their metrics are the simulators'
        let k = v.metric_names().len();
        for (i, sim) in sims.iter().enumerate() {
            assert!(out.finished[i] && sim.is_truncated(), "{mode:?} {i}");
            let got = bits(&out.episode[i * k..(i + 1) * k]);
            assert_eq!(got, summary(sim), "{mode:?} metrics of {i}");
        }
        if mode == ActionMode::Hybrid {
            assert!(out.used_planner.iter().any(|&p| p), "the planner was used");
        }
    }
}

/// Every buffer of every step, and the final states, of a run on `threads` threads.
fn run(c: &Config, mode: ActionMode, autoreset: Autoreset, threads: usize) -> Vec<Vec<u64>> {
    let mut v = vector(c, 5, mode, autoreset, threads);
    assert_eq!(v.num_threads(), threads);
    let mut out = Out::new(&v);
    reset(&mut v, &mut out);
    let mut script = Script { state: 77 };
    let mut record = Vec::new();
    for step in 0..2 * c.max_steps + 1 {
        let batch = Batch::of(&mut script, &v, step);
        v.step(batch.actions(), out.buffers()).unwrap();
        record.push(out.bits());
    }
    record.extend(
        states(&v)
            .into_iter()
            .map(|b| b.into_iter().map(u64::from).collect()),
    );
    record
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let c = config(4);
    // One thread steps a batch without the planner on the calling thread,
    // one with it on its pool; more threads always on the pool.
    for (mode, autoreset) in [
        (ActionMode::Hybrid, Autoreset::SameStep),
        (ActionMode::Discrete, Autoreset::NextStep),
        (ActionMode::Control, Autoreset::NextStep),
    ] {
        let one = run(&c, mode, autoreset, 1);
        for threads in [2, 3, 8] {
            assert!(
                one == run(&c, mode, autoreset, threads),
                "{mode:?} {autoreset:?}: {threads} threads differ from 1"
            );
        }
    }
}

#[test]
fn next_step_autoreset_returns_the_last_observation_then_resets_in_the_next_step() {
    let c = config(3);
    let e = 2;
    let mut v = vector(&c, e, ActionMode::Control, Autoreset::NextStep, 2);
    let mut out = Out::new(&v);
    reset(&mut v, &mut out);
    let mut script = Script { state: 9 };
    for step in 0..c.max_steps {
        let batch = Batch::of(&mut script, &v, step);
        v.step(batch.actions(), out.buffers()).unwrap();
    }
    let k = v.metric_names().len();
    for i in 0..e {
        let env = v.env(i).unwrap();
        assert!(out.finished[i] && !out.was_reset[i] && env.is_truncated());
        assert_eq!(
            out.obs_row(&v, i),
            observations(env),
            "the last observation"
        );
        assert_eq!(bits(&out.episode[i * k..(i + 1) * k]), summary(env));
        assert_eq!(v.episode_index(i), Some(0));
    }
    assert!(
        out.final_obs.iter().all(|&x| x == -7.0),
        "final_obs untouched"
    );
    // the next step resets instead of stepping: its actions are ignored
    let ignored = Batch::of(&mut script, &v, 99);
    v.step(ignored.actions(), out.buffers()).unwrap();
    for i in 0..e {
        let next = fresh_like(&v, episode_seed(SEED + i as u64, 1));
        assert_eq!(v.env(i).unwrap().to_bytes(), next.to_bytes(), "{i}");
        assert_eq!(out.obs_row(&v, i), observations(&next));
        assert!(out.was_reset[i] && !out.finished[i]);
        assert_eq!(v.episode_index(i), Some(1));
        assert!(out.episode[i * k..(i + 1) * k].iter().all(|x| x.is_nan()));
    }
    assert!(out.rewards.iter().chain(&out.terms).all(|&x| x == 0.0));
    assert!(out.terminated.iter().chain(&out.truncated).all(|&x| !x));
    assert!(out.agent_collisions.iter().all(|&x| x == 0));
    assert!(out.detections.iter().all(|&x| x == 0) && !out.used_planner.iter().any(|&x| x));
    // and the episode after it steps as a simulator of that seed
    let batch = Batch::of(&mut script, &v, 0);
    v.step(batch.actions(), out.buffers()).unwrap();
    let decoded = batch.decoded(&v);
    let n = c.n_agents;
    for i in 0..e {
        let mut next = fresh_like(&v, episode_seed(SEED + i as u64, 1));
        next.step_actions(&decoded[i * n..(i + 1) * n]).unwrap();
        assert_eq!(v.env(i).unwrap().to_bytes(), next.to_bytes(), "{i}");
        assert!(!out.was_reset[i]);
    }
}

#[test]
fn same_step_autoreset_moves_the_last_observation_to_final_obs_and_starts_at_once() {
    let c = config(3);
    let e = 2;
    let n = c.n_agents;
    let mut v = vector(&c, e, ActionMode::Hybrid, Autoreset::SameStep, 2);
    let mut out = Out::new(&v);
    reset(&mut v, &mut out);
    let mut sims: Vec<Simulator> = seeds(e).into_iter().map(|s| fresh_like(&v, s)).collect();
    let mut script = Script { state: 13 };
    for step in 0..c.max_steps {
        let batch = Batch::of(&mut script, &v, step);
        v.step(batch.actions(), out.buffers()).unwrap();
        let decoded = batch.decoded(&v);
        for (i, sim) in sims.iter_mut().enumerate() {
            sim.step_actions(&decoded[i * n..(i + 1) * n]).unwrap();
        }
        if step + 1 < c.max_steps {
            assert!(out.final_obs.iter().all(|&x| x == -7.0), "step {step}");
        }
    }
    let k = v.metric_names().len();
    for (i, sim) in sims.iter().enumerate() {
        let next = fresh_like(&v, episode_seed(SEED + i as u64, 1));
        assert!(out.finished[i] && !out.was_reset[i]);
        assert!(out.truncated[i * n..(i + 1) * n].iter().all(|&t| t));
        assert_eq!(out.final_obs_row(&v, i), observations(sim), "{i}");
        assert_eq!(out.obs_row(&v, i), observations(&next), "{i}");
        assert_eq!(v.env(i).unwrap().to_bytes(), next.to_bytes(), "{i}");
        assert_eq!(v.episode_index(i), Some(1));
        assert_eq!(bits(&out.episode[i * k..(i + 1) * k]), summary(sim));
    }
}

#[test]
fn disabled_autoreset_refuses_an_ended_sub_environment_until_reset_envs() {
    let c = config(2);
    let e = 3;
    let mut v = vector(&c, e, ActionMode::Control, Autoreset::Disabled, 2);
    let mut out = Out::new(&v);
    reset(&mut v, &mut out);
    let mut script = Script { state: 3 };
    for step in 0..c.max_steps {
        let batch = Batch::of(&mut script, &v, step);
        v.step(batch.actions(), out.buffers()).unwrap();
    }
    assert!(out.finished.iter().all(|&f| f));
    let before = states(&v);
    let batch = Batch::of(&mut script, &v, 0);
    let err = v.step(batch.actions(), out.buffers()).unwrap_err();
    assert_eq!(
        err.to_string(),
        "sub-environment 0 has ended (autoreset is disabled); reset it first"
    );
    assert_eq!(states(&v), before, "a refused step changes nothing");
    // reset_envs resets the masked rows only, into their next episode
    let mut obs = vec![-3.0f32; out.obs.len()];
    v.reset_envs(&[true, false, false], &mut obs).unwrap();
    let next = fresh_like(&v, episode_seed(SEED, 1));
    assert_eq!(v.env(0).unwrap().to_bytes(), next.to_bytes());
    assert_eq!(obs[..c.n_agents * v.obs_dim()], observations(&next)[..]);
    assert!(obs[c.n_agents * v.obs_dim()..].iter().all(|&x| x == -3.0));
    assert_eq!(states(&v)[1..], before[1..]);
    assert_eq!((v.episode_index(0), v.episode_index(1)), (Some(1), Some(0)));
    let err = v.step(batch.actions(), out.buffers()).unwrap_err();
    assert_eq!(
        err.to_string(),
        "sub-environment 1 has ended (autoreset is disabled); reset it first"
    );
    v.reset_envs(&[false, true, true], &mut obs).unwrap();
    v.step(batch.actions(), out.buffers()).unwrap();
    assert!(out.finished.iter().all(|&f| !f));
}

/// A refused call leaves every sub-environment and its episode count as they
/// were, and the next good step is the one a vector env that never saw the
/// refused calls takes.
#[test]
fn refused_calls_leave_every_sub_environment_unchanged() {
    let c = config(20);
    let e = 3;
    let n = c.n_agents;
    let make = |mode| {
        let mut v = vector(&c, e, mode, Autoreset::NextStep, 2);
        let mut out = Out::new(&v);
        let err = v
            .step(Actions::Continuous(&vec![0.0; e * n * 3]), out.buffers())
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "step() called before reset(); call reset(seed=...) first"
        );
        let err = v.reset(&[1, 2], &mut out.obs).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid action: expected 3 seeds (one per sub-environment), got 2"
        );
        reset(&mut v, &mut out);
        (v, out)
    };
    for mode in [ActionMode::Hybrid, ActionMode::Discrete] {
        let (mut v, mut out) = make(mode);
        let (mut twin, mut twin_out) = make(mode);
        let mut script = Script { state: 21 };
        for step in 0..3 {
            let batch = Batch::of(&mut script, &v, step);
            v.step(batch.actions(), out.buffers()).unwrap();
            twin.step(batch.actions(), twin_out.buffers()).unwrap();
        }
        let before = states(&v);
        let good_continuous = script.continuous(&v, 0, 0);
        let good_discrete = script.discrete(&v);
        let mut refuse = |actions: Actions<'_>, out: &mut Out, message: &str| {
            let err = v.step(actions, out.buffers()).unwrap_err();
            assert!(matches!(err, CoreError::InvalidAction(_)), "{err:?}");
            assert_eq!(err.to_string(), message, "{mode:?}");
            assert_eq!(states(&v), before, "{mode:?}: {message}");
            assert_eq!(v.episode_index(2), Some(0));
        };
        match mode {
            ActionMode::Hybrid => {
                let good = good_continuous;
                let mut nan = good.clone();
                nan[(2 * n + 1) * 3 + 1] = f64::NAN;
                let at = |k: usize| format!("{:?}", &nan[k * 3..k * 3 + 3]);
                refuse(
                    Actions::Continuous(&nan),
                    &mut out,
                    &format!(
                        "invalid action: sub-environment 2, agent_1: action is not finite: {} (action[1] is NaN); NaN and inf are never allowed; expected 3 real numbers in [-1, 1] (a float32/float64 array of shape (3,)): speed, steering, and > 0 to use the IDC planner",
                        at(2 * n + 1)
                    ),
                );
                let mut far = good.clone();
                far[3 * n] = 1.5; // sub-environment 1, agent_0, speed
                refuse(
                    Actions::Continuous(&far),
                    &mut out,
                    &format!(
                        "invalid action: sub-environment 1, agent_0: action is out of range: {:?} (action[0] = 1.5 is outside [-1, 1]); expected 3 real numbers in [-1, 1] (a float32/float64 array of shape (3,)): speed, steering, and > 0 to use the IDC planner (or pass clip_actions=True to clip)",
                        &far[3 * n..3 * n + 3]
                    ),
                );
                refuse(
                    Actions::Continuous(&good[1..]),
                    &mut out,
                    &format!("invalid action: expected {} action entries, shape (num_envs, n_agents, width) = (3, 3, 3), got {}", good.len(), good.len() - 1),
                );
                refuse(
                    Actions::Discrete(&[0; 9]),
                    &mut out,
                    "invalid action: integer actions given, but the action mode is continuous; expected 3 real numbers in [-1, 1] (a float32/float64 array of shape (3,)): speed, steering, and > 0 to use the IDC planner",
                );
                let mut short = out.clone();
                short.rewards.pop();
                refuse(
                    Actions::Continuous(&good),
                    &mut short,
                    "invalid action: the rewards buffer holds 8 entries, expected 9",
                );
            }
            ActionMode::Discrete => {
                let good = good_discrete;
                for bad in [-1i64, 12] {
                    let mut wrong = good.clone();
                    wrong[n + 2] = bad;
                    refuse(
                        Actions::Discrete(&wrong),
                        &mut out,
                        &format!("invalid action: sub-environment 1, agent_2: action is out of range: {bad}; expected an integer in [0, 11] (Python int or numpy integer; 11 = use the IDC planner) (clip_actions does not apply to discrete actions)"),
                    );
                }
                refuse(
                    Actions::Continuous(&[0.0; 9]),
                    &mut out,
                    "invalid action: real-valued actions given, but the action mode is discrete; expected an integer in [0, 11] (Python int or numpy integer; 11 = use the IDC planner)",
                );
            }
            ActionMode::Control => unreachable!(),
        }
        let batch = Batch::of(&mut script, &v, 3);
        v.step(batch.actions(), out.buffers()).unwrap();
        twin.step(batch.actions(), twin_out.buffers()).unwrap();
        assert_eq!(states(&v), states(&twin), "{mode:?}");
        assert_eq!(out.bits(), twin_out.bits(), "{mode:?}");
    }
}

#[test]
fn sub_environments_share_what_their_config_fixes_and_hold_no_step_scratch() {
    // Stepped on 2 threads with the planner: the action decoder, the flat
    // prior and the eta tables are one copy among the 4
    // sub-environments (and the template they were cloned from, now gone);
    // the step scratch is the threads', not theirs.
    let c = config(6);
    let mut v = vector(&c, 4, ActionMode::Hybrid, Autoreset::SameStep, 2);
    let mut out = Out::new(&v);
    reset(&mut v, &mut out);
    let mut script = Script { state: 5 };
    for step in 0..8 {
        let batch = Batch::of(&mut script, &v, step);
        v.step(batch.actions(), out.buffers()).unwrap();
    }
    for i in 0..4 {
        for part in v.env(i).unwrap().memory_parts() {
            match part.name {
                "action decoder" | "prior" | "eta tables" => {
                    assert_eq!(part.holders, 4, "{i}: {part:?}")
                }
                name if name.starts_with("step scratch") => {
                    assert_eq!(part.heap, 0, "{i}: {part:?}")
                }
                _ => assert_eq!(part.holders, 1, "{i}: {part:?}"),
            }
        }
    }
    // A single simulator holds its own of each.
    let single = fresh(&c, 3);
    let parts = single.memory_parts();
    assert!(parts.iter().all(|p| p.holders == 1), "{parts:?}");
    let scratch = parts.iter().filter(|p| p.name.starts_with("step scratch"));
    assert!(scratch.map(|p| p.heap).sum::<usize>() > 0);
}
