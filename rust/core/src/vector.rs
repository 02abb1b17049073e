//! Many independent copies of the environment stepped in one call, spread over
//! a thread pool (SPEC section 10). Results go straight into caller-owned flat
//! buffers with a leading sub-environment axis, so a learner crosses the
//! language boundary once per batch, not once per environment.
//!
//! Sub-environment `i` reset with seed `s` is the same episode as a single
//! [`Simulator`] reset with `s`; its later episodes (after an autoreset) are
//! seeded by [`episode_seed`]. Every sub-environment owns its random streams,
//! so the results never depend on the number of threads.

use rayon::prelude::*;

pub use crate::action::Actions;
use crate::action::{ActionDecoder, ActionMode, AgentAction};
use crate::config::Config;
use crate::error::{CoreError, Result};
use crate::observation::{obs_dim, state_dim, write_observations, write_state, SliceWriter};
use crate::sim::Simulator;

/// What happens to a sub-environment whose episode ended (Gymnasium 1.x's modes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Autoreset {
    /// The step that ends an episode returns its last observation; the next
    /// step resets the sub-environment instead of stepping it (actions ignored,
    /// reward 0).
    NextStep,
    /// The step that ends an episode resets at once and returns the new
    /// episode's first observation; the last one goes to `final_obs`.
    SameStep,
    /// Never: a finished sub-environment must be reset with [`VectorSim::reset_envs`].
    Disabled,
}

impl Autoreset {
    pub const NAMES: [&'static str; 3] = ["next_step", "same_step", "disabled"];

    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "next_step" => Some(Autoreset::NextStep),
            "same_step" => Some(Autoreset::SameStep),
            "disabled" => Some(Autoreset::Disabled),
            _ => None,
        }
    }
}

/// The seed of episode `episode` (0 = the first) of a sub-environment first
/// reset with `first`: the first seed itself, then a SplitMix64 mix of the two.
pub fn episode_seed(first: u64, episode: u64) -> u64 {
    if episode == 0 {
        return first;
    }
    let mut z = first ^ episode.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Caller-owned output buffers of one step, flat, sub-environment major.
/// `n` is the number of agents, `d` the observation size, `k` the number of
/// episode metrics ([`VectorSim::metric_names`]).
pub struct StepBuffers<'a> {
    /// `E * n * d`
    pub obs: &'a mut [f32],
    /// `E * n`
    pub rewards: &'a mut [f32],
    /// `E * n`
    pub terminated: &'a mut [bool],
    /// `E * n`
    pub truncated: &'a mut [bool],
    /// `E * n * 4`: the reward terms (uncertainty, target, agent and obstacle penalties).
    pub terms: &'a mut [f32],
    /// `E * n`: new agent-agent contacts.
    pub agent_collisions: &'a mut [i32],
    /// `E * n`: 1 when the agent ran into a wall or obstacle.
    pub obstacle_collisions: &'a mut [i32],
    /// `E * n`: targets the agent detected in this step.
    pub detections: &'a mut [i32],
    /// `E * n`
    pub used_planner: &'a mut [bool],
    /// `E`: the sub-environment's episode ended in this step.
    pub finished: &'a mut [bool],
    /// `E`: the sub-environment was reset in this step instead of stepped (next-step mode).
    pub was_reset: &'a mut [bool],
    /// `E * n * d`: the last observation of an episode that ended in this step
    /// (same-step mode, other rows untouched); may be empty in the other modes.
    pub final_obs: &'a mut [f32],
    /// `E * k`: the metric summary of an episode that ended in this step (NaN elsewhere).
    pub episode: &'a mut [f64],
}

/// One sub-environment's share of the buffers.
struct Slot<'a> {
    obs: &'a mut [f32],
    rewards: &'a mut [f32],
    terminated: &'a mut [bool],
    truncated: &'a mut [bool],
    terms: &'a mut [f32],
    agent_collisions: &'a mut [i32],
    obstacle_collisions: &'a mut [i32],
    detections: &'a mut [i32],
    used_planner: &'a mut [bool],
    finished: &'a mut bool,
    was_reset: &'a mut bool,
    final_obs: &'a mut [f32],
    episode: &'a mut [f64],
}

/// `num_envs` simulators of one config and their episode bookkeeping.
pub struct VectorSim {
    /// Never empty; the first one's decoder reads every action.
    envs: Vec<Simulator>,
    autoreset: Autoreset,
    /// The seed of each sub-environment's first episode since the last `reset`.
    first_seeds: Vec<u64>,
    /// Episodes begun since then, per sub-environment.
    episodes: Vec<u64>,
    /// Next-step mode: the episode ended in the previous step.
    pending_reset: Vec<bool>,
    started: bool,
    pool: rayon::ThreadPool,
    n_agents: usize,
    obs_dim: usize,
    state_dim: usize,
    metric_names: Vec<&'static str>,
}

impl VectorSim {
    /// `num_threads = None` uses every core. `extra_bytes_per_env` is what the
    /// caller will allocate per sub-environment beside the core (its buffers):
    /// it counts in the memory check. Asking for more memory than is available
    /// ([`available_memory`]) is [`CoreError::OutOfMemory`], before anything
    /// is allocated. Actions are read as `config.action_mode` and
    /// `config.clip_actions` say, by the simulators' own decoder.
    pub fn new(
        config: Config,
        num_envs: usize,
        autoreset: Autoreset,
        num_threads: Option<usize>,
        extra_bytes_per_env: usize,
    ) -> Result<Self> {
        if !(1..=1 << 20).contains(&num_envs) {
            return Err(CoreError::config("num_envs", num_envs, "1 to 1048576"));
        }
        if let Some(t) = num_threads {
            if !(1..=1024).contains(&t) {
                return Err(CoreError::config("num_threads", t, "None or 1 to 1024"));
            }
        }
        let template = Simulator::new(config)?;
        let core_bytes = core_bytes_per_env(&template);
        check_memory(
            num_envs,
            core_bytes,
            extra_bytes_per_env,
            available_memory(),
        )?;
        let envs = filled(num_envs, &template)?;
        let c = template.config();
        let (n_agents, obs_dim, state_dim) = (c.n_agents, obs_dim(&template), state_dim(&template));
        let metric_names = template
            .metrics()
            .summary()
            .iter()
            .map(|(k, _)| *k)
            .collect();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(num_threads.unwrap_or(0))
            .build()
            .map_err(|e| CoreError::State(format!("cannot start the thread pool: {e}")))?;
        Ok(VectorSim {
            envs,
            autoreset,
            first_seeds: filled(num_envs, &0)?,
            episodes: filled(num_envs, &0)?,
            pending_reset: filled(num_envs, &false)?,
            started: false,
            pool,
            n_agents,
            obs_dim,
            state_dim,
            metric_names,
        })
    }

    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    pub fn n_agents(&self) -> usize {
        self.n_agents
    }

    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    pub fn num_threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    pub fn autoreset(&self) -> Autoreset {
        self.autoreset
    }

    /// The decoder of every sub-environment's actions (they share one config).
    pub fn decoder(&self) -> &ActionDecoder {
        self.envs[0].decoder()
    }

    /// Names of the episode metrics, in the order of `StepBuffers::episode`.
    pub fn metric_names(&self) -> &[&'static str] {
        &self.metric_names
    }

    /// Sub-environment `i` (read only: stepping goes through the batch).
    pub fn env(&self, i: usize) -> Option<&Simulator> {
        self.envs.get(i)
    }

    pub fn is_started(&self) -> bool {
        self.started
    }

    /// Episodes begun by sub-environment `i` since the last [`reset`](Self::reset).
    pub fn episode_index(&self, i: usize) -> Option<u64> {
        self.episodes.get(i).copied()
    }

    /// Resets every sub-environment, `i` with `seeds[i]`, and writes the first
    /// observations (`E * n * d`).
    pub fn reset(&mut self, seeds: &[u64], obs: &mut [f32]) -> Result<()> {
        let e = self.envs.len();
        if seeds.len() != e {
            return Err(CoreError::InvalidAction(format!(
                "expected {e} seeds (one per sub-environment), got {}",
                seeds.len()
            )));
        }
        self.check_len("observations", obs.len(), e * self.n_agents * self.obs_dim)?;
        let chunk = self.n_agents * self.obs_dim;
        let results: Vec<Result<()>> = self.pool.install(|| {
            self.envs
                .par_iter_mut()
                .zip(obs.par_chunks_mut(chunk))
                .zip(seeds.par_iter())
                .map(|((env, out), &seed)| {
                    env.reset(seed)?;
                    write_observations(env, out);
                    Ok(())
                })
                .collect()
        });
        // A reset that fails (no free start in an over-full world) fails for
        // every seed alike, since `new` placed this config once already.
        results.into_iter().collect::<Result<()>>()?;
        self.first_seeds.copy_from_slice(seeds);
        self.episodes.fill(0);
        self.pending_reset.fill(false);
        self.started = true;
        Ok(())
    }

    /// Resets the sub-environments where `mask` is true into their next
    /// episode (seeded by [`episode_seed`]) and writes their first
    /// observations into their rows of `obs`; other rows are untouched.
    pub fn reset_envs(&mut self, mask: &[bool], obs: &mut [f32]) -> Result<()> {
        self.check_started("reset_envs()")?;
        let e = self.envs.len();
        self.check_len("mask", mask.len(), e)?;
        self.check_len("observations", obs.len(), e * self.n_agents * self.obs_dim)?;
        let chunk = self.n_agents * self.obs_dim;
        let (first, episodes) = (&self.first_seeds, &mut self.episodes);
        let results: Vec<Result<()>> = self.pool.install(|| {
            self.envs
                .par_iter_mut()
                .zip(obs.par_chunks_mut(chunk))
                .zip(episodes.par_iter_mut())
                .enumerate()
                .filter(|(i, _)| mask[*i])
                .map(|(i, ((env, out), episode))| {
                    *episode += 1;
                    env.reset(episode_seed(first[i], *episode))?;
                    write_observations(env, out);
                    Ok(())
                })
                .collect()
        });
        for (i, &reset) in mask.iter().enumerate() {
            if reset {
                self.pending_reset[i] = false;
            }
        }
        results.into_iter().collect()
    }

    /// Steps every sub-environment. Every action is checked before anything
    /// moves: a rejected batch changes no sub-environment.
    pub fn step(&mut self, actions: Actions<'_>, out: StepBuffers<'_>) -> Result<()> {
        self.check_started("step()")?;
        let (e, n, d, k) = (
            self.envs.len(),
            self.n_agents,
            self.obs_dim,
            self.metric_names.len(),
        );
        let agent_rows = e * n;
        for (name, len, want) in [
            ("observations", out.obs.len(), agent_rows * d),
            (
                "final observations",
                out.final_obs.len(),
                // optional (empty) where no final observation is ever written
                if self.autoreset == Autoreset::SameStep || !out.final_obs.is_empty() {
                    agent_rows * d
                } else {
                    0
                },
            ),
            ("rewards", out.rewards.len(), agent_rows),
            ("terminations", out.terminated.len(), agent_rows),
            ("truncations", out.truncated.len(), agent_rows),
            ("reward terms", out.terms.len(), agent_rows * 4),
            ("agent collisions", out.agent_collisions.len(), agent_rows),
            (
                "obstacle collisions",
                out.obstacle_collisions.len(),
                agent_rows,
            ),
            ("detections", out.detections.len(), agent_rows),
            ("used_planner", out.used_planner.len(), agent_rows),
            ("finished", out.finished.len(), e),
            ("was_reset", out.was_reset.len(), e),
            ("episode metrics", out.episode.len(), e * k),
        ] {
            self.check_len(name, len, want)?;
        }
        let decoded = self.decode(actions)?;
        if self.autoreset == Autoreset::Disabled {
            if let Some(i) = self.envs.iter().position(Simulator::is_done) {
                return Err(CoreError::State(format!(
                    "sub-environment {i} has ended (autoreset is disabled); reset it first"
                )));
            }
        }
        let slots = slots(out, n, d, k);
        let autoreset = self.autoreset;
        let pool = &self.pool;
        let first = &self.first_seeds;
        let results: Vec<Result<()>> = pool.install(|| {
            self.envs
                .par_iter_mut()
                .zip(slots)
                .zip(decoded.par_chunks(n))
                .zip(self.episodes.par_iter_mut())
                .zip(self.pending_reset.par_iter_mut())
                .enumerate()
                .map(|(i, ((((env, slot), actions), episode), pending))| {
                    step_one(env, slot, actions, autoreset, first[i], episode, pending)
                })
                .collect()
        });
        results.into_iter().collect()
    }

    /// The global state of every sub-environment (`E * state_dim`).
    pub fn write_states(&self, out: &mut [f32]) -> Result<()> {
        self.check_started("state()")?;
        self.check_len("states", out.len(), self.envs.len() * self.state_dim)?;
        self.pool.install(|| {
            self.envs
                .par_iter()
                .zip(out.par_chunks_mut(self.state_dim))
                .for_each(|(env, row)| write_state(env, &mut SliceWriter::new(row)));
        });
        Ok(())
    }

    /// Every action decoded, or an error naming the first bad one.
    fn decode(&self, actions: Actions<'_>) -> Result<Vec<AgentAction>> {
        let n = self.n_agents;
        let lead = [("num_envs", self.envs.len()), ("n_agents", n)];
        self.decoder().decode_all(actions, &lead, |row, why| {
            CoreError::InvalidAction(format!(
                "sub-environment {}, agent_{}: action {why}",
                row / n,
                row % n
            ))
        })
    }

    fn check_started(&self, what: &str) -> Result<()> {
        if self.started {
            return Ok(());
        }
        Err(CoreError::State(format!(
            "{what} called before reset(); call reset(seed=...) first"
        )))
    }

    fn check_len(&self, name: &str, got: usize, want: usize) -> Result<()> {
        if got == want {
            return Ok(());
        }
        Err(CoreError::InvalidAction(format!(
            "the {name} buffer holds {got} entries, expected {want}"
        )))
    }
}

/// Memory one sub-environment of `template`'s config takes in the core,
/// estimated in bytes: twice its serialised state (the state in memory, with
/// its working buffers and allocator slack), and in the modes with a planner
/// action what the planner keeps per agent once it has planned. The `eta`
/// lookup tables are shared by all sub-environments (cloned from one
/// template), so they do not count per sub-environment.
///
/// Measured against the resident memory of the core alone with 512 to 1,024
/// sub-environments reset and stepped 10 times (one thread, the buffers
/// allocated before), the estimate lies within 0.96 to 1.16 times it at the
/// defaults, a 40x20 grid and 12 agents, hybrid and control (62 KiB measured
/// at the defaults, 70 KiB estimated).
pub fn core_bytes_per_env(template: &Simulator) -> usize {
    let c = template.config();
    let planner = match c.action_mode {
        ActionMode::Control => 0,
        ActionMode::Hybrid | ActionMode::Discrete => {
            c.n_agents * (330 * c.planner_branches + 50 * c.planner_nodes + 2400)
        }
    };
    std::mem::size_of::<Simulator>() + 2 * template.to_bytes().len() + planner
}

/// Memory this process can still take, in bytes, where the system says
/// (Linux): the least of `MemAvailable`, the headroom under the process's
/// cgroup memory limit and the headroom under its address-space limit
/// (`ulimit -v`). `None` where none is known.
pub fn available_memory() -> Option<u64> {
    let read = |path: &str| std::fs::read_to_string(path).ok();
    let field = |text: &str, key: &str| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(key))?;
        line[key.len()..].split_whitespace().next()?.parse().ok()
    };
    let mut limits = Vec::new();
    if let Some(kib) = read("/proc/meminfo").and_then(|t| field(&t, "MemAvailable:")) {
        limits.push(kib.saturating_mul(1024));
    }
    // cgroup v2: the process's own group, then the root of the mount
    let group = read("/proc/self/cgroup").and_then(|t| {
        t.lines()
            .find_map(|l| l.strip_prefix("0::").map(str::to_string))
    });
    for dir in group
        .iter()
        .map(|g| format!("/sys/fs/cgroup{g}"))
        .chain(["/sys/fs/cgroup".to_string()])
    {
        let max = read(&format!("{dir}/memory.max")).and_then(|t| t.trim().parse::<u64>().ok());
        let current =
            read(&format!("{dir}/memory.current")).and_then(|t| t.trim().parse::<u64>().ok());
        if let (Some(max), Some(current)) = (max, current) {
            limits.push(max.saturating_sub(current));
            break;
        }
    }
    let address_limit = read("/proc/self/limits").and_then(|t| {
        let line = t.lines().find(|l| l.starts_with("Max address space"))?;
        line["Max address space".len()..]
            .split_whitespace()
            .next()?
            .parse::<u64>()
            .ok()
    });
    let address_used = read("/proc/self/status").and_then(|t| field(&t, "VmSize:"));
    if let (Some(limit), Some(kib)) = (address_limit, address_used) {
        limits.push(limit.saturating_sub(kib.saturating_mul(1024)));
    }
    limits.into_iter().min()
}

/// Refuses `num_envs` sub-environments of `core_bytes` (plus `extra_bytes`
/// outside the core) each when they need more than `available` bytes.
fn check_memory(
    num_envs: usize,
    core_bytes: usize,
    extra_bytes: usize,
    available: Option<u64>,
) -> Result<()> {
    let Some(available) = available else {
        return Ok(());
    };
    let per_env = (core_bytes as u64)
        .saturating_add(extra_bytes as u64)
        .max(1);
    let needed = per_env.saturating_mul(num_envs as u64);
    if needed <= available {
        return Ok(());
    }
    let extra = if extra_bytes > 0 {
        format!(
            ": {} in the core and {} of Python buffers",
            size(core_bytes as u64),
            size(extra_bytes as u64)
        )
    } else {
        String::new()
    };
    Err(CoreError::OutOfMemory(format!(
        "num_envs={num_envs} needs about {} of memory ({} per sub-environment{extra}), but about {} \
         is available; use num_envs <= {} here",
        size(needed),
        size(per_env),
        size(available),
        available / per_env
    )))
}

/// `n` copies of `value`, or [`CoreError::OutOfMemory`] when the list itself
/// cannot be allocated.
fn filled<T: Clone>(n: usize, value: &T) -> Result<Vec<T>> {
    let mut out = Vec::new();
    out.try_reserve_exact(n).map_err(|_| {
        CoreError::OutOfMemory(format!(
            "cannot allocate a list of {n} entries of {} bytes for num_envs={n}",
            std::mem::size_of::<T>()
        ))
    })?;
    out.resize(n, value.clone());
    Ok(out)
}

/// `bytes` in KiB, MiB or GiB, for messages.
fn size(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= (1u64 << 30) as f64 {
        format!("{:.1} GiB", b / (1u64 << 30) as f64)
    } else if b >= (1u64 << 20) as f64 {
        format!("{:.1} MiB", b / (1u64 << 20) as f64)
    } else {
        format!("{:.1} KiB", b / 1024.0)
    }
}

/// Splits the flat buffers into one slot per sub-environment.
fn slots<'a>(out: StepBuffers<'a>, n: usize, d: usize, k: usize) -> Vec<Slot<'a>> {
    let StepBuffers {
        obs,
        rewards,
        terminated,
        truncated,
        terms,
        agent_collisions,
        obstacle_collisions,
        detections,
        used_planner,
        finished,
        was_reset,
        final_obs,
        episode,
    } = out;
    let mut obs = obs.chunks_mut(n * d);
    let mut rewards = rewards.chunks_mut(n);
    let mut terminated = terminated.chunks_mut(n);
    let mut truncated = truncated.chunks_mut(n);
    let mut terms = terms.chunks_mut(n * 4);
    let mut agent_collisions = agent_collisions.chunks_mut(n);
    let mut obstacle_collisions = obstacle_collisions.chunks_mut(n);
    let mut detections = detections.chunks_mut(n);
    let mut used_planner = used_planner.chunks_mut(n);
    // empty outside same-step mode, where no final observation is written
    let mut final_obs = final_obs.chunks_mut(n * d);
    let mut episode = episode.chunks_mut(k.max(1));
    finished
        .iter_mut()
        .zip(was_reset.iter_mut())
        .map(|(finished, was_reset)| Slot {
            obs: obs.next().expect("sized by the caller"),
            rewards: rewards.next().expect("sized"),
            terminated: terminated.next().expect("sized"),
            truncated: truncated.next().expect("sized"),
            terms: terms.next().expect("sized"),
            agent_collisions: agent_collisions.next().expect("sized"),
            obstacle_collisions: obstacle_collisions.next().expect("sized"),
            detections: detections.next().expect("sized"),
            used_planner: used_planner.next().expect("sized"),
            finished,
            was_reset,
            final_obs: final_obs.next().unwrap_or_default(),
            episode: episode.next().unwrap_or_default(),
        })
        .collect()
}

/// Steps (or, in next-step mode after an ending, resets) one sub-environment
/// and writes its slot.
fn step_one(
    env: &mut Simulator,
    slot: Slot<'_>,
    actions: &[AgentAction],
    autoreset: Autoreset,
    first_seed: u64,
    episode: &mut u64,
    pending: &mut bool,
) -> Result<()> {
    *slot.finished = false;
    *slot.was_reset = false;
    slot.episode.fill(f64::NAN);
    if *pending {
        *pending = false;
        *episode += 1;
        env.reset(episode_seed(first_seed, *episode))?;
        write_observations(env, slot.obs);
        slot.rewards.fill(0.0);
        slot.terminated.fill(false);
        slot.truncated.fill(false);
        slot.terms.fill(0.0);
        slot.agent_collisions.fill(0);
        slot.obstacle_collisions.fill(0);
        slot.detections.fill(0);
        slot.used_planner.fill(false);
        *slot.was_reset = true;
        return Ok(());
    }
    let outcome = env.step_actions(actions)?;
    for (i, reward) in outcome.rewards.iter().enumerate() {
        slot.rewards[i] = *reward as f32;
        for (j, term) in outcome.terms[i].as_array().iter().enumerate() {
            slot.terms[i * 4 + j] = *term as f32;
        }
        slot.agent_collisions[i] = outcome.agent_collisions[i] as i32;
        slot.obstacle_collisions[i] = outcome.obstacle_collisions[i] as i32;
        slot.used_planner[i] = outcome.used_planner[i];
    }
    slot.detections.fill(0);
    for &(agent, _) in &outcome.detections {
        slot.detections[agent] += 1;
    }
    let (terminated, truncated) = (env.is_terminated(), env.is_truncated());
    slot.terminated.fill(terminated);
    slot.truncated.fill(truncated);
    if !(terminated || truncated) {
        write_observations(env, slot.obs);
        return Ok(());
    }
    *slot.finished = true;
    for (value, (_, metric)) in slot.episode.iter_mut().zip(env.metrics().summary()) {
        *value = metric;
    }
    match autoreset {
        Autoreset::SameStep => {
            write_observations(env, slot.final_obs);
            *episode += 1;
            env.reset(episode_seed(first_seed, *episode))?;
            write_observations(env, slot.obs);
        }
        Autoreset::NextStep => {
            write_observations(env, slot.obs);
            *pending = true;
        }
        Autoreset::Disabled => write_observations(env, slot.obs),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn too_many_sub_environments_for_the_memory_are_refused_up_front() {
        let err = check_memory(1 << 20, 120 << 10, 30 << 10, Some(8 << 30)).unwrap_err();
        let CoreError::OutOfMemory(message) = err else {
            panic!("not an out-of-memory error: {err:?}");
        };
        assert!(
            message.starts_with("num_envs=1048576 needs about 150.0 GiB of memory (150.0 KiB per sub-environment: 120.0 KiB in the core and 30.0 KiB of Python buffers), but about 8.0 GiB is available; use num_envs <= 55924 here"),
            "{message}"
        );
        assert!(check_memory(55924, 120 << 10, 30 << 10, Some(8 << 30)).is_ok());
        assert!(check_memory(1 << 20, 120 << 10, 0, None).is_ok()); // nothing known
    }

    #[test]
    fn the_estimate_grows_with_the_grid_the_agents_and_the_planner() {
        let at = |f: &dyn Fn(&mut Config), mode| {
            let mut c = Config {
                action_mode: mode,
                ..Config::default()
            };
            f(&mut c);
            core_bytes_per_env(&Simulator::new(c).unwrap())
        };
        let base = at(&|_| {}, ActionMode::Hybrid);
        assert!((50 << 10..100 << 10).contains(&base), "{base}");
        assert!(at(&|c| c.grid = [40, 20], ActionMode::Hybrid) > base + (50 << 10));
        assert!(at(&|c| c.n_agents = 12, ActionMode::Hybrid) > base + (30 << 10));
        assert!(at(&|_| {}, ActionMode::Control) < base);
        // the eta tables are shared by the sub-environments: tau costs nothing per one
        // (only the config's few bytes of JSON differ)
        assert!(at(&|c| c.tau = 1000.0, ActionMode::Hybrid).abs_diff(base) < 64);
    }

    #[test]
    fn the_available_memory_is_known_on_linux() {
        if cfg!(target_os = "linux") {
            let bytes = available_memory().expect("MemAvailable");
            assert!(bytes > 1 << 20, "{bytes}");
        }
    }

    /// A small world whose episodes end after `max_steps` steps, in the
    /// control action mode (two numbers per agent).
    fn small(max_steps: usize) -> Config {
        Config {
            n_agents: 2,
            n_targets: 3,
            max_steps,
            action_mode: ActionMode::Control,
            ..Config::default()
        }
    }

    fn vector(max_steps: usize, e: usize, autoreset: Autoreset) -> VectorSim {
        VectorSim::new(small(max_steps), e, autoreset, Some(2), 0).unwrap()
    }

    /// The caller's side of [`StepBuffers`]: one owned buffer of each.
    #[derive(Debug, Clone)]
    struct Owned {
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

    /// The buffers' names in the errors, in [`Owned::shorten`]'s order.
    const BUFFER_NAMES: [&str; 13] = [
        "observations",
        "rewards",
        "terminations",
        "truncations",
        "reward terms",
        "agent collisions",
        "obstacle collisions",
        "detections",
        "used_planner",
        "finished",
        "was_reset",
        "final observations",
        "episode metrics",
    ];

    impl Owned {
        fn new(v: &VectorSim) -> Owned {
            let (e, n, d) = (v.num_envs(), v.n_agents(), v.obs_dim());
            Owned {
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
                final_obs: vec![0.0; e * n * d],
                episode: vec![0.0; e * v.metric_names().len()],
            }
        }

        /// Buffer `k` one entry short; its length before.
        fn shorten(&mut self, k: usize) -> usize {
            fn pop<T>(b: &mut Vec<T>) -> usize {
                b.pop();
                b.len() + 1
            }
            match k {
                0 => pop(&mut self.obs),
                1 => pop(&mut self.rewards),
                2 => pop(&mut self.terminated),
                3 => pop(&mut self.truncated),
                4 => pop(&mut self.terms),
                5 => pop(&mut self.agent_collisions),
                6 => pop(&mut self.obstacle_collisions),
                7 => pop(&mut self.detections),
                8 => pop(&mut self.used_planner),
                9 => pop(&mut self.finished),
                10 => pop(&mut self.was_reset),
                11 => pop(&mut self.final_obs),
                _ => pop(&mut self.episode),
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
    }

    /// Full speed, a little steering, for every agent of every sub-environment.
    fn actions(v: &VectorSim) -> Vec<f64> {
        [1.0, 0.25].repeat(v.num_envs() * v.n_agents())
    }

    fn states(v: &VectorSim) -> Vec<Vec<u8>> {
        (0..v.num_envs())
            .map(|i| v.env(i).unwrap().to_bytes())
            .collect()
    }

    /// A single simulator of `v`'s config reset with `seed`.
    fn single(v: &VectorSim, seed: u64) -> Simulator {
        let mut sim = Simulator::new(v.env(0).unwrap().config().clone()).unwrap();
        sim.reset(seed).unwrap();
        sim
    }

    #[test]
    fn a_buffer_of_the_wrong_size_is_refused_by_name_and_changes_nothing() {
        for autoreset in [Autoreset::SameStep, Autoreset::NextStep] {
            let mut v = vector(5, 3, autoreset);
            let mut out = Owned::new(&v);
            v.reset(&[4, 5, 6], &mut out.obs).unwrap();
            let good = actions(&v);
            v.step(Actions::Continuous(&good), out.buffers()).unwrap();
            let before = (states(&v), v.episodes.clone(), v.pending_reset.clone());
            for (k, name) in BUFFER_NAMES.iter().enumerate() {
                let mut short = out.clone();
                let want = short.shorten(k);
                let err = v
                    .step(Actions::Continuous(&good), short.buffers())
                    .unwrap_err();
                assert_eq!(
                    err.to_string(),
                    format!(
                        "invalid action: the {name} buffer holds {} entries, expected {want}",
                        want - 1
                    ),
                    "{autoreset:?}"
                );
                let after = (states(&v), v.episodes.clone(), v.pending_reset.clone());
                assert!(after == before, "{autoreset:?}, {name}: the state changed");
            }
            // Only same-step mode writes final observations: elsewhere the
            // buffer may be empty (but not of another size).
            let mut without = out.clone();
            without.final_obs.clear();
            let stepped = v.step(Actions::Continuous(&good), without.buffers());
            assert_eq!(stepped.is_ok(), autoreset != Autoreset::SameStep);
        }
    }

    #[test]
    fn reset_envs_checks_its_call_and_clears_a_pending_next_step_reset() {
        let mut v = vector(2, 3, Autoreset::NextStep);
        let mut out = Owned::new(&v);
        let err = v.reset_envs(&[true; 3], &mut out.obs).unwrap_err();
        assert_eq!(
            err.to_string(),
            "reset_envs() called before reset(); call reset(seed=...) first"
        );
        v.reset(&[10, 11, 12], &mut out.obs).unwrap();
        let before = states(&v);
        let err = v.reset_envs(&[true; 2], &mut out.obs).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid action: the mask buffer holds 2 entries, expected 3"
        );
        let err = v.reset_envs(&[true; 3], &mut out.obs[1..]).unwrap_err();
        assert!(err.to_string().contains("the observations buffer"), "{err}");
        assert_eq!(states(&v), before);
        assert_eq!(v.episode_index(0), Some(0));

        // Both steps of the episodes, then sub-environment 0 is reset by hand:
        // the next step steps it (its reset is done) and resets the others.
        let good = actions(&v);
        for _ in 0..2 {
            v.step(Actions::Continuous(&good), out.buffers()).unwrap();
        }
        assert!(out.finished.iter().all(|&f| f));
        v.reset_envs(&[true, false, false], &mut out.obs).unwrap();
        v.step(Actions::Continuous(&good), out.buffers()).unwrap();
        assert_eq!(out.was_reset, [false, true, true]);
        let mut by_hand = single(&v, episode_seed(10, 1));
        by_hand
            .step_normalised(Actions::Continuous(&good[..4]))
            .unwrap();
        assert_eq!(v.env(0).unwrap().to_bytes(), by_hand.to_bytes());
        for (i, first) in [(1, 11), (2, 12)] {
            let next = single(&v, episode_seed(first, 1));
            assert_eq!(v.env(i).unwrap().to_bytes(), next.to_bytes(), "{i}");
        }
        assert_eq!(
            (0..3).map(|i| v.episode_index(i)).collect::<Vec<_>>(),
            [Some(1); 3]
        );
    }

    #[test]
    fn write_states_gives_each_sub_environment_its_own_state_row() {
        let mut v = vector(6, 3, Autoreset::Disabled);
        let dim = v.state_dim();
        let mut states = vec![-1.0f32; 3 * dim];
        let err = v.write_states(&mut states).unwrap_err();
        assert_eq!(
            err.to_string(),
            "state() called before reset(); call reset(seed=...) first"
        );
        let mut out = Owned::new(&v);
        v.reset(&[3, 1, 4], &mut out.obs).unwrap();
        let good = actions(&v);
        v.step(Actions::Continuous(&good), out.buffers()).unwrap();
        let err = v.write_states(&mut states[..2 * dim]).unwrap_err();
        assert_eq!(
            err.to_string(),
            format!(
                "invalid action: the states buffer holds {} entries, expected {}",
                2 * dim,
                3 * dim
            )
        );
        assert!(
            states.iter().all(|&x| x == -1.0),
            "a refused call writes nothing"
        );
        v.write_states(&mut states).unwrap();
        for (i, seed) in [3, 1, 4].into_iter().enumerate() {
            let mut sim = single(&v, seed);
            sim.step_normalised(Actions::Continuous(&good[..4]))
                .unwrap();
            let row = &states[i * dim..(i + 1) * dim];
            assert_eq!(row, &crate::observation::state(&sim)[..], "{i}");
        }
    }

    #[test]
    fn episode_seeds_start_at_the_first_and_never_meet_another_sub_environments() {
        // The vector env seeds sub-environment i with base + i (wrapping): no
        // later episode of one may repeat an episode of another, as
        // `first + episode` would (episode 1 of 0 = episode 0 of 1).
        for base in [0u64, 41, u64::MAX - 20] {
            let mut seen = std::collections::HashSet::new();
            for i in 0..48u64 {
                let first = base.wrapping_add(i);
                assert_eq!(episode_seed(first, 0), first);
                for episode in 0..48 {
                    let seed = episode_seed(first, episode);
                    assert!(seen.insert(seed), "base {base}: {i}, {episode}");
                }
            }
        }
    }

    #[test]
    fn the_autoreset_names_parse_back_and_nothing_else_does() {
        let modes: Vec<Autoreset> = Autoreset::NAMES
            .iter()
            .map(|name| Autoreset::parse(name).unwrap())
            .collect();
        assert_eq!(
            modes,
            [
                Autoreset::NextStep,
                Autoreset::SameStep,
                Autoreset::Disabled
            ]
        );
        for other in ["", "NextStep", "next-step", "same_step ", "none"] {
            assert_eq!(Autoreset::parse(other), None, "{other:?}");
        }
    }

    #[test]
    fn new_refuses_sizes_out_of_range_naming_the_field() {
        let c = small(5);
        let err = VectorSim::new(c.clone(), 0, Autoreset::NextStep, None, 0)
            .err()
            .unwrap();
        let text = err.to_string();
        assert!(
            text.contains("num_envs") && text.contains("1 to 1048576"),
            "{text}"
        );
        let err = VectorSim::new(c.clone(), 2, Autoreset::NextStep, Some(0), 0)
            .err()
            .unwrap();
        let text = err.to_string();
        assert!(
            text.contains("num_threads") && text.contains("None or 1 to 1024"),
            "{text}"
        );
        let bad = Config { n_agents: 0, ..c };
        assert!(VectorSim::new(bad, 2, Autoreset::NextStep, None, 0).is_err());
    }
}
