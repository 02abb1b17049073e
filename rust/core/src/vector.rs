//! Many independent copies of the environment stepped in one call, spread over
//! a thread pool (SPEC section 10). Results go straight into caller-owned flat
//! buffers with a leading sub-environment axis, so a learner crosses the
//! language boundary once per batch, not once per environment.
//!
//! Sub-environment `i` reset with seed `s` is the same episode as a single
//! [`Simulator`] reset with `s`; its later episodes (after an autoreset) are
//! seeded by [`episode_seed`]. Every sub-environment owns its random streams,
//! so the results never depend on the number of threads.

use std::cell::Cell;

use rayon::prelude::*;

pub use crate::action::Actions;
use crate::action::{ActionDecoder, ActionMode, AgentAction};
use crate::config::Config;
use crate::error::{CoreError, Result};
use crate::metrics::Metrics;
use crate::observation::{
    obs_dim, obs_dim_of, state_dim, write_observations, write_state, SliceWriter,
};
use crate::sim::{Simulator, StepScratch};

/// Reward terms per agent in the `terms` buffer (one per name of `TERM_NAMES`).
const TERMS: usize = crate::sim::task::TERM_NAMES.len();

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
    /// `E * n * TERMS`: the reward terms (`sim::task::TERM_NAMES`: uncertainty, target,
    /// agent and obstacle penalties).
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

/// The element type of a step buffer (numpy's names in [`Dtype::name`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    Float32,
    Float64,
    Int32,
    Bool,
}

impl Dtype {
    /// numpy's name of the type.
    pub fn name(self) -> &'static str {
        match self {
            Dtype::Float32 => "float32",
            Dtype::Float64 => "float64",
            Dtype::Int32 => "int32",
            Dtype::Bool => "bool",
        }
    }
}

/// The shape of a step buffer, `E` sub-environments of `n` agents.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axes {
    /// `(E,)`: one entry per sub-environment.
    Env,
    /// `(E, n)`: one entry per agent.
    Agent,
    /// `(E, n, d)`: one observation of `d` numbers per agent.
    AgentObs,
    /// `(E, n, 4)`: the four reward terms of each agent
    /// ([`RewardTerms::as_array`](crate::sim::RewardTerms::as_array)).
    AgentTerms,
    /// `(E, k)`: the `k` episode metrics of each sub-environment.
    EnvMetrics,
}

/// What a new buffer is filled with. A step writes every entry of every
/// buffer but `final_obs` (only the rows of episodes that ended in it), so
/// those may start unset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fill {
    /// Anything (numpy's `empty`).
    Unset,
    Zero,
    Nan,
}

/// One output buffer of [`VectorSim::step`]: the one description that the
/// core's size check, the binding's arguments and the Python env's arrays
/// are all made from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepBuffer {
    /// The binding's name of the argument (its messages name it so).
    pub name: &'static str,
    /// What the size check calls it ("the {label} buffer holds ...").
    pub label: &'static str,
    pub dtype: Dtype,
    pub axes: Axes,
    pub fill: Fill,
    /// Written only in same-step mode; in the other modes it may be empty
    /// (shape `(0,)`) or of its full size.
    pub same_step_only: bool,
}

impl StepBuffer {
    const fn new(name: &'static str, label: &'static str, dtype: Dtype, axes: Axes) -> Self {
        StepBuffer {
            name,
            label,
            dtype,
            axes,
            fill: Fill::Unset,
            same_step_only: false,
        }
    }

    const fn filled(self, fill: Fill) -> Self {
        StepBuffer { fill, ..self }
    }

    /// The buffer's shape for `sizes`: `(0,)` for a same-step-only buffer in
    /// the other modes.
    pub fn shape(&self, sizes: &BufferSizes) -> Vec<usize> {
        if !self.written(sizes) {
            return vec![0];
        }
        let (e, n) = (sizes.num_envs, sizes.n_agents);
        match self.axes {
            Axes::Env => vec![e],
            Axes::Agent => vec![e, n],
            Axes::AgentObs => vec![e, n, sizes.obs_dim],
            Axes::AgentTerms => vec![e, n, TERMS],
            Axes::EnvMetrics => vec![e, sizes.metrics],
        }
    }

    /// Whether a step of `sizes`' mode writes the buffer.
    fn written(&self, sizes: &BufferSizes) -> bool {
        !self.same_step_only || sizes.autoreset == Autoreset::SameStep
    }

    /// The entries of the buffer when written (the product of its shape).
    fn full_len(&self, sizes: &BufferSizes) -> usize {
        let rows = match self.axes {
            Axes::Env | Axes::EnvMetrics => sizes.num_envs,
            Axes::Agent | Axes::AgentObs | Axes::AgentTerms => sizes.num_envs * sizes.n_agents,
        };
        rows * match self.axes {
            Axes::Env | Axes::Agent => 1,
            Axes::AgentObs => sizes.obs_dim,
            Axes::AgentTerms => TERMS,
            Axes::EnvMetrics => sizes.metrics,
        }
    }

    /// The entries a buffer holding `got` must hold: its shape's, or, for a
    /// buffer that the mode does not write, 0 or its full size.
    fn wanted(&self, sizes: &BufferSizes, got: usize) -> usize {
        if self.written(sizes) || got != 0 {
            self.full_len(sizes)
        } else {
            0
        }
    }
}

/// The output buffers of a step, in the order of [`StepBuffers`]'s fields,
/// the binding's arguments and the Python env's arrays.
pub const STEP_BUFFERS: [StepBuffer; 13] = [
    StepBuffer::new("obs", "observations", Dtype::Float32, Axes::AgentObs),
    StepBuffer::new("rewards", "rewards", Dtype::Float32, Axes::Agent),
    StepBuffer::new("terminated", "terminations", Dtype::Bool, Axes::Agent),
    StepBuffer::new("truncated", "truncations", Dtype::Bool, Axes::Agent),
    StepBuffer::new("terms", "reward terms", Dtype::Float32, Axes::AgentTerms),
    StepBuffer::new(
        "agent_collisions",
        "agent collisions",
        Dtype::Int32,
        Axes::Agent,
    ),
    StepBuffer::new(
        "obstacle_collisions",
        "obstacle collisions",
        Dtype::Int32,
        Axes::Agent,
    ),
    StepBuffer::new("detections", "detections", Dtype::Int32, Axes::Agent),
    StepBuffer::new("used_planner", "used_planner", Dtype::Bool, Axes::Agent),
    StepBuffer::new("finished", "finished", Dtype::Bool, Axes::Env).filled(Fill::Zero),
    StepBuffer::new("was_reset", "was_reset", Dtype::Bool, Axes::Env).filled(Fill::Zero),
    StepBuffer {
        same_step_only: true,
        ..StepBuffer::new(
            "final_obs",
            "final observations",
            Dtype::Float32,
            Axes::AgentObs,
        )
        .filled(Fill::Zero)
    },
    StepBuffer::new(
        "episode",
        "episode metrics",
        Dtype::Float64,
        Axes::EnvMetrics,
    )
    .filled(Fill::Nan),
];

/// The sizes the shapes of the step buffers are made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BufferSizes {
    pub num_envs: usize,
    pub n_agents: usize,
    pub obs_dim: usize,
    /// The episode metrics ([`VectorSim::metric_names`]).
    pub metrics: usize,
    pub autoreset: Autoreset,
}

impl BufferSizes {
    /// The sizes of `num_envs` sub-environments of `config` in `autoreset`
    /// mode, without building any (a caller allocating its buffers, or
    /// counting their memory, before the [`VectorSim`]); `num_envs` as
    /// [`VectorSim::new`] takes it.
    pub fn of(config: &Config, num_envs: usize, autoreset: Autoreset) -> Result<Self> {
        check_num_envs(num_envs)?;
        config.validate()?;
        Ok(BufferSizes {
            num_envs,
            n_agents: config.n_agents,
            obs_dim: obs_dim_of(config),
            metrics: metric_names().len(),
            autoreset,
        })
    }
}

/// One step buffer's entries, of its element type (the binding's view of a
/// numpy array).
#[derive(Debug)]
pub enum BufferData<'a> {
    Float32(&'a mut [f32]),
    Float64(&'a mut [f64]),
    Int32(&'a mut [i32]),
    Bool(&'a mut [bool]),
}

impl<'a> BufferData<'a> {
    pub fn dtype(&self) -> Dtype {
        match self {
            BufferData::Float32(_) => Dtype::Float32,
            BufferData::Float64(_) => Dtype::Float64,
            BufferData::Int32(_) => Dtype::Int32,
            BufferData::Bool(_) => Dtype::Bool,
        }
    }

    fn float32(self) -> Option<&'a mut [f32]> {
        match self {
            BufferData::Float32(data) => Some(data),
            _ => None,
        }
    }

    fn float64(self) -> Option<&'a mut [f64]> {
        match self {
            BufferData::Float64(data) => Some(data),
            _ => None,
        }
    }

    fn int32(self) -> Option<&'a mut [i32]> {
        match self {
            BufferData::Int32(data) => Some(data),
            _ => None,
        }
    }

    fn bool(self) -> Option<&'a mut [bool]> {
        match self {
            BufferData::Bool(data) => Some(data),
            _ => None,
        }
    }
}

impl<'a> StepBuffers<'a> {
    /// The buffers from one entry each of [`STEP_BUFFERS`], in its order; an
    /// error for another count, or naming the first buffer of another
    /// element type.
    pub fn from_data(data: Vec<BufferData<'a>>) -> Result<Self> {
        if data.len() != STEP_BUFFERS.len() {
            let names: Vec<&str> = STEP_BUFFERS.iter().map(|b| b.name).collect();
            return Err(CoreError::InvalidAction(format!(
                "a step writes {} buffers ({}), got {}",
                STEP_BUFFERS.len(),
                names.join(", "),
                data.len()
            )));
        }
        let mut data = data.into_iter().zip(&STEP_BUFFERS);
        Ok(StepBuffers {
            obs: take(&mut data, BufferData::float32)?,
            rewards: take(&mut data, BufferData::float32)?,
            terminated: take(&mut data, BufferData::bool)?,
            truncated: take(&mut data, BufferData::bool)?,
            terms: take(&mut data, BufferData::float32)?,
            agent_collisions: take(&mut data, BufferData::int32)?,
            obstacle_collisions: take(&mut data, BufferData::int32)?,
            detections: take(&mut data, BufferData::int32)?,
            used_planner: take(&mut data, BufferData::bool)?,
            finished: take(&mut data, BufferData::bool)?,
            was_reset: take(&mut data, BufferData::bool)?,
            final_obs: take(&mut data, BufferData::float32)?,
            episode: take(&mut data, BufferData::float64)?,
        })
    }

    /// Each buffer's length, in the order of [`STEP_BUFFERS`].
    pub fn lens(&self) -> [usize; 13] {
        [
            self.obs.len(),
            self.rewards.len(),
            self.terminated.len(),
            self.truncated.len(),
            self.terms.len(),
            self.agent_collisions.len(),
            self.obstacle_collisions.len(),
            self.detections.len(),
            self.used_planner.len(),
            self.finished.len(),
            self.was_reset.len(),
            self.final_obs.len(),
            self.episode.len(),
        ]
    }
}

/// The next buffer of [`StepBuffers::from_data`], of the type `pick` takes.
fn take<'a, T>(
    data: &mut impl Iterator<Item = (BufferData<'a>, &'static StepBuffer)>,
    pick: fn(BufferData<'a>) -> Option<&'a mut [T]>,
) -> Result<&'a mut [T]> {
    let Some((buffer, spec)) = data.next() else {
        return Err(CoreError::InvalidAction(format!(
            "a step writes {} buffers",
            STEP_BUFFERS.len()
        )));
    };
    let got = buffer.dtype();
    pick(buffer).ok_or_else(|| {
        CoreError::InvalidAction(format!(
            "the {} buffer holds {} entries, expected {}",
            spec.label,
            got.name(),
            spec.dtype.name()
        ))
    })
}

/// The names of the episode metrics (one column each of the `episode`
/// buffer), as every episode's summary lists them.
fn metric_names() -> Vec<&'static str> {
    Metrics::new(1, 1, 1, 1.0, 1, 1.0)
        .summary()
        .iter()
        .map(|(name, _)| *name)
        .collect()
}

/// `num_envs` as [`VectorSim::new`] takes it.
fn check_num_envs(num_envs: usize) -> Result<()> {
    if !(1..=1 << 20).contains(&num_envs) {
        return Err(CoreError::config("num_envs", num_envs, "1 to 1048576"));
    }
    Ok(())
}

thread_local! {
    /// The step scratch this thread lends the sub-environments it steps.
    static SCRATCH: Cell<StepScratch> = Cell::new(StepScratch::default());
}

/// `f` on `env` with this thread's step scratch lent to it. The scratch is
/// taken out of the thread's cell for the call, so a call nested in it (a
/// planner's parallel decisions may run another sub-environment's step on
/// this thread) gets an empty one of its own rather than this one.
fn with_thread_scratch<R>(env: &mut Simulator, f: impl FnOnce(&mut Simulator) -> R) -> R {
    let mut scratch = SCRATCH.take();
    env.swap_scratch(&mut scratch);
    let out = f(env);
    env.swap_scratch(&mut scratch);
    SCRATCH.set(scratch);
    out
}

/// `f` of every item, on `pool`'s threads; on the calling thread itself
/// where `direct` (a pool of one thread would only hand the work to its
/// thread and wait for it, and a busy machine can be slow to wake that one).
/// The results in the order of the items.
fn map_items<T: Send, R: Send>(
    pool: &rayon::ThreadPool,
    direct: bool,
    items: Vec<T>,
    f: impl Fn(T) -> R + Sync + Send,
) -> Vec<R> {
    if direct {
        items.into_iter().map(f).collect()
    } else {
        pool.install(|| items.into_par_iter().map(f).collect())
    }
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
        check_num_envs(num_envs)?;
        if let Some(t) = num_threads {
            if !(1..=1024).contains(&t) {
                return Err(CoreError::config("num_threads", t, "None or 1 to 1024"));
            }
        }
        let mut template = Simulator::new(config)?;
        // The sub-environments borrow a thread's step scratch: none gets a copy.
        template.swap_scratch(&mut StepScratch::default());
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
        let metric_names = metric_names();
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

    /// The sizes of this vector's step buffers ([`STEP_BUFFERS`]).
    pub fn buffer_sizes(&self) -> BufferSizes {
        BufferSizes {
            num_envs: self.envs.len(),
            n_agents: self.n_agents,
            obs_dim: self.obs_dim,
            metrics: self.metric_names.len(),
            autoreset: self.autoreset,
        }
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
        let direct = self.single_thread();
        let items: Vec<_> = self
            .envs
            .iter_mut()
            .zip(obs.chunks_mut(chunk))
            .zip(seeds)
            .collect();
        let results = map_items(&self.pool, direct, items, |((env, out), &seed)| {
            with_thread_scratch(env, |env| env.reset(seed))?;
            write_observations(env, out);
            Ok(())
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
        let direct = self.single_thread();
        let items: Vec<_> = self
            .envs
            .iter_mut()
            .zip(obs.chunks_mut(chunk))
            .zip(self.episodes.iter_mut())
            .zip(&self.first_seeds)
            .zip(mask)
            .filter(|(_, &reset)| reset)
            .collect();
        let results = map_items(
            &self.pool,
            direct,
            items,
            |((((env, out), episode), &first), _)| {
                *episode += 1;
                let seed = episode_seed(first, *episode);
                with_thread_scratch(env, |env| env.reset(seed))?;
                write_observations(env, out);
                Ok(())
            },
        );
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
        let (n, d, k) = (self.n_agents, self.obs_dim, self.metric_names.len());
        let sizes = self.buffer_sizes();
        for (buffer, got) in STEP_BUFFERS.iter().zip(out.lens()) {
            self.check_len(buffer.label, got, buffer.wanted(&sizes, got))?;
        }
        let decoded = self.decode(actions)?;
        if self.autoreset == Autoreset::Disabled {
            if let Some(i) = self.envs.iter().position(Simulator::is_done) {
                return Err(CoreError::State(format!(
                    "sub-environment {i} has ended (autoreset is disabled); reset it first"
                )));
            }
        }
        let autoreset = self.autoreset;
        // The planner's decisions run in parallel on the pool: a batch that
        // may plan goes there even with one thread.
        let plans = decoded.iter().any(|a| matches!(a, AgentAction::Planner));
        let direct = self.single_thread() && !plans;
        let items: Vec<_> = self
            .envs
            .iter_mut()
            .zip(slots(out, n, d, k))
            .zip(decoded.chunks(n))
            .zip(self.episodes.iter_mut())
            .zip(self.pending_reset.iter_mut())
            .zip(&self.first_seeds)
            .collect();
        let results = map_items(&self.pool, direct, items, |item| {
            let (((((env, slot), actions), episode), pending), &first) = item;
            with_thread_scratch(env, |env| {
                step_one(env, slot, actions, autoreset, first, episode, pending)
            })
        });
        results.into_iter().collect()
    }

    /// The global state of every sub-environment (`E * state_dim`).
    pub fn write_states(&self, out: &mut [f32]) -> Result<()> {
        self.check_started("state()")?;
        self.check_len("states", out.len(), self.envs.len() * self.state_dim)?;
        let items: Vec<_> = self
            .envs
            .iter()
            .zip(out.chunks_mut(self.state_dim))
            .collect();
        map_items(&self.pool, self.single_thread(), items, |(env, row)| {
            write_state(env, &mut SliceWriter::new(row))
        });
        Ok(())
    }

    /// Whether the pool has one thread (its work can run on the caller's).
    fn single_thread(&self) -> bool {
        self.pool.current_num_threads() == 1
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
    let mut terms = terms.chunks_mut(n * TERMS);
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
            slot.terms[i * TERMS + j] = *term as f32;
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

    /// One owned buffer of the caller's, of its element type.
    #[derive(Debug, Clone, PartialEq)]
    enum Held {
        Float32(Vec<f32>),
        Float64(Vec<f64>),
        Int32(Vec<i32>),
        Bool(Vec<bool>),
    }

    impl Held {
        /// `len` entries of `dtype`, each `fill` (`Unset` as zero).
        fn new(dtype: Dtype, len: usize, fill: Fill) -> Held {
            let x = if fill == Fill::Nan { f64::NAN } else { 0.0 };
            match dtype {
                Dtype::Float32 => Held::Float32(vec![x as f32; len]),
                Dtype::Float64 => Held::Float64(vec![x; len]),
                Dtype::Int32 => Held::Int32(vec![0; len]),
                Dtype::Bool => Held::Bool(vec![false; len]),
            }
        }

        fn data(&mut self) -> BufferData<'_> {
            match self {
                Held::Float32(v) => BufferData::Float32(v),
                Held::Float64(v) => BufferData::Float64(v),
                Held::Int32(v) => BufferData::Int32(v),
                Held::Bool(v) => BufferData::Bool(v),
            }
        }

        fn len(&self) -> usize {
            match self {
                Held::Float32(v) => v.len(),
                Held::Float64(v) => v.len(),
                Held::Int32(v) => v.len(),
                Held::Bool(v) => v.len(),
            }
        }

        fn truncate(&mut self, len: usize) {
            match self {
                Held::Float32(v) => v.truncate(len),
                Held::Float64(v) => v.truncate(len),
                Held::Int32(v) => v.truncate(len),
                Held::Bool(v) => v.truncate(len),
            }
        }
    }

    /// The caller's side of [`StepBuffers`]: one owned buffer of each of
    /// [`STEP_BUFFERS`], made from its description as the Python env makes its arrays.
    #[derive(Debug, Clone, PartialEq)]
    struct Owned {
        held: Vec<Held>,
    }

    impl Owned {
        /// Every buffer in full (`final_obs` too, in every mode).
        fn new(v: &VectorSim) -> Owned {
            let full = BufferSizes {
                autoreset: Autoreset::SameStep,
                ..v.buffer_sizes()
            };
            Owned::of(&full)
        }

        /// The buffers of the shapes of `sizes`.
        fn of(sizes: &BufferSizes) -> Owned {
            let held = STEP_BUFFERS
                .iter()
                .map(|b| Held::new(b.dtype, b.shape(sizes).iter().product(), b.fill))
                .collect();
            Owned { held }
        }

        fn at(&mut self, name: &str) -> &mut Held {
            let k = STEP_BUFFERS.iter().position(|b| b.name == name).unwrap();
            &mut self.held[k]
        }

        fn obs(&mut self) -> &mut Vec<f32> {
            match self.at("obs") {
                Held::Float32(v) => v,
                other => panic!("obs is {other:?}"),
            }
        }

        fn bools(&mut self, name: &str) -> &[bool] {
            match self.at(name) {
                Held::Bool(v) => v,
                other => panic!("{name} is {other:?}"),
            }
        }

        fn clear(&mut self, name: &str) {
            self.at(name).truncate(0);
        }

        fn buffers(&mut self) -> StepBuffers<'_> {
            StepBuffers::from_data(self.held.iter_mut().map(Held::data).collect()).unwrap()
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
            v.reset(&[4, 5, 6], out.obs()).unwrap();
            let good = actions(&v);
            v.step(Actions::Continuous(&good), out.buffers()).unwrap();
            let before = (states(&v), v.episodes.clone(), v.pending_reset.clone());
            for (k, buffer) in STEP_BUFFERS.iter().enumerate() {
                let mut short = out.clone();
                let want = short.held[k].len();
                short.held[k].truncate(want - 1);
                let err = v
                    .step(Actions::Continuous(&good), short.buffers())
                    .unwrap_err();
                assert_eq!(
                    err.to_string(),
                    format!(
                        "invalid action: the {} buffer holds {} entries, expected {want}",
                        buffer.label,
                        want - 1
                    ),
                    "{autoreset:?}"
                );
                let after = (states(&v), v.episodes.clone(), v.pending_reset.clone());
                assert!(
                    after == before,
                    "{autoreset:?}, {}: the state changed",
                    buffer.name
                );
            }
            // Only same-step mode writes final observations: elsewhere the
            // buffer may be empty (but not of another size).
            let mut without = out.clone();
            without.clear("final_obs");
            let stepped = v.step(Actions::Continuous(&good), without.buffers());
            assert_eq!(stepped.is_ok(), autoreset != Autoreset::SameStep);
        }
    }

    #[test]
    fn buffers_made_from_their_description_are_the_ones_a_step_takes() {
        // In every mode, one buffer of each description's shape, type and
        // fill is what a step takes (final_obs empty outside same-step
        // mode), and the sizes known before the vector is built are its own.
        let config = small(5);
        for autoreset in [
            Autoreset::SameStep,
            Autoreset::NextStep,
            Autoreset::Disabled,
        ] {
            let mut v = VectorSim::new(config.clone(), 3, autoreset, Some(1), 0).unwrap();
            let sizes = BufferSizes::of(&config, 3, autoreset).unwrap();
            assert_eq!(sizes, v.buffer_sizes());
            assert_eq!(sizes.metrics, v.metric_names().len());
            let mut out = Owned::of(&sizes);
            let final_obs = STEP_BUFFERS.iter().position(|b| b.name == "final_obs");
            let final_len = out.held[final_obs.unwrap()].len();
            assert_eq!(final_len == 0, autoreset != Autoreset::SameStep);
            v.reset(&[1, 2, 3], out.obs()).unwrap();
            v.step(Actions::Continuous(&actions(&v)), out.buffers())
                .unwrap();
        }
        let names: Vec<&str> = STEP_BUFFERS.iter().map(|b| b.name).collect();
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len(), "{names:?}");
        let err = BufferSizes::of(&config, 0, Autoreset::NextStep).unwrap_err();
        assert!(err.to_string().contains("num_envs"), "{err}");
    }

    #[test]
    fn from_data_names_a_buffer_of_another_type_and_counts_them() {
        // Each field takes the entry of its description's place and type:
        // buffer k of another type is refused naming buffer k.
        let v = vector(5, 2, Autoreset::NextStep);
        for (k, buffer) in STEP_BUFFERS.iter().enumerate() {
            let mut out = Owned::new(&v);
            let other = if buffer.dtype == Dtype::Float64 {
                Dtype::Int32
            } else {
                Dtype::Float64
            };
            out.held[k] = Held::new(other, 1, Fill::Zero);
            let err = StepBuffers::from_data(out.held.iter_mut().map(Held::data).collect())
                .map(|_| ())
                .unwrap_err();
            assert_eq!(
                err.to_string(),
                format!(
                    "invalid action: the {} buffer holds {} entries, expected {}",
                    buffer.label,
                    other.name(),
                    buffer.dtype.name()
                )
            );
        }
        let mut out = Owned::new(&v);
        out.held.pop();
        let err = StepBuffers::from_data(out.held.iter_mut().map(Held::data).collect())
            .map(|_| ())
            .unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("a step writes 13 buffers (obs, rewards,"),
            "{text}"
        );
        assert!(text.ends_with("final_obs, episode), got 12"), "{text}");
    }

    #[test]
    fn reset_envs_checks_its_call_and_clears_a_pending_next_step_reset() {
        let mut v = vector(2, 3, Autoreset::NextStep);
        let mut out = Owned::new(&v);
        let err = v.reset_envs(&[true; 3], out.obs()).unwrap_err();
        assert_eq!(
            err.to_string(),
            "reset_envs() called before reset(); call reset(seed=...) first"
        );
        v.reset(&[10, 11, 12], out.obs()).unwrap();
        let before = states(&v);
        let err = v.reset_envs(&[true; 2], out.obs()).unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid action: the mask buffer holds 2 entries, expected 3"
        );
        let err = v.reset_envs(&[true; 3], &mut out.obs()[1..]).unwrap_err();
        assert!(err.to_string().contains("the observations buffer"), "{err}");
        assert_eq!(states(&v), before);
        assert_eq!(v.episode_index(0), Some(0));

        // Both steps of the episodes, then sub-environment 0 is reset by hand:
        // the next step steps it (its reset is done) and resets the others.
        let good = actions(&v);
        for _ in 0..2 {
            v.step(Actions::Continuous(&good), out.buffers()).unwrap();
        }
        assert!(out.bools("finished").iter().all(|&f| f));
        v.reset_envs(&[true, false, false], out.obs()).unwrap();
        v.step(Actions::Continuous(&good), out.buffers()).unwrap();
        assert_eq!(out.bools("was_reset"), [false, true, true]);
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
        v.reset(&[3, 1, 4], out.obs()).unwrap();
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
