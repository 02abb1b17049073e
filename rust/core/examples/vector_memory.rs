//! The vector env's memory per sub-environment and its rate against one
//! simulator's (issue 20: at most 32 KiB a sub-environment beside its
//! observation rows; one thread at 1,024 sub-environments at least 80 % of
//! the single simulator's rate with observations).
//!
//! `vector_memory memory [steps = 300] [num_envs = 1024] ['<config json>']`:
//! the heap a `VectorSim` of `num_envs` sub-environments holds after a reset
//! and `steps` steps of random controls, at n = 6 and n = 10 (or the given
//! config), counted by this program's allocator, per sub-environment and part
//! by part ([`Simulator::memory_parts`]); then the resident memory's growth
//! from 64 to 4,096 sub-environments (two fresh processes; `parts`: without it).
//!
//! `vector_memory rate [num_envs = 1024] [rounds = 3] [steps = 400] ['<config json>']`:
//! `rounds` interleaved rounds of a single simulator (`num_envs * steps / 2`
//! steps with every observation written, as `step_profile` and `bench_core`
//! do) and of the vector env on one thread (`steps` batched steps),
//! agent-steps per second of each and their ratio, in wall time and in the
//! CPU time of the process's threads (which a busy machine disturbs less).
//!
//! `vector_memory vector [num_envs = 1024] [steps = 400] ['<config json>']` and
//! `vector_memory single [steps = 409600] ['<config json>']`: one of the two
//! alone, for callgrind.
//!
//! `vector_memory hash [num_envs = 48] [steps = 450] ['<config json>']`: a hash
//! of every bit of every output buffer of every step, in next-step and
//! same-step modes (a check that a change keeps them).
//!
//! Configs run in the control action mode (random controls for every agent,
//! no planner), as `baselines/benchmark.py` runs the vector env.

use std::alloc::{GlobalAlloc, Layout, System};
use std::hash::{DefaultHasher, Hash, Hasher};
use std::sync::atomic::{AtomicIsize, Ordering};
use std::time::Instant;

use coopsearch_core::action::ActionMode;
use coopsearch_core::observation::{obs_dim, write_observations};
use coopsearch_core::rng::{stream, Stream};
use coopsearch_core::vector::{
    Actions, Autoreset, BufferData, BufferSizes, Dtype, StepBuffers, VectorSim, STEP_BUFFERS,
};
use coopsearch_core::{Config, Simulator};
use rand::Rng;

/// The system allocator, counting the bytes and blocks held.
struct Counting;

static BYTES: AtomicIsize = AtomicIsize::new(0);
static BLOCKS: AtomicIsize = AtomicIsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract is passed on unchanged.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            BYTES.fetch_add(layout.size() as isize, Ordering::Relaxed);
            BLOCKS.fetch_add(1, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as alloc.
        unsafe { System.dealloc(ptr, layout) };
        BYTES.fetch_sub(layout.size() as isize, Ordering::Relaxed);
        BLOCKS.fetch_sub(1, Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: as alloc.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            BYTES.fetch_add(
                new_size as isize - layout.size() as isize,
                Ordering::Relaxed,
            );
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

fn held() -> (isize, isize) {
    (
        BYTES.load(Ordering::Relaxed),
        BLOCKS.load(Ordering::Relaxed),
    )
}

/// One owned step buffer of each of [`STEP_BUFFERS`], as the Python env makes them.
enum Held {
    Float32(Vec<f32>),
    Float64(Vec<f64>),
    Int32(Vec<i32>),
    Bool(Vec<bool>),
}

impl Held {
    fn data(&mut self) -> BufferData<'_> {
        match self {
            Held::Float32(v) => BufferData::Float32(v),
            Held::Float64(v) => BufferData::Float64(v),
            Held::Int32(v) => BufferData::Int32(v),
            Held::Bool(v) => BufferData::Bool(v),
        }
    }

    fn hash_into(&self, h: &mut impl Hasher) {
        match self {
            Held::Float32(v) => v.iter().for_each(|x| x.to_bits().hash(h)),
            Held::Float64(v) => v.iter().for_each(|x| x.to_bits().hash(h)),
            Held::Int32(v) => v.hash(h),
            Held::Bool(v) => v.hash(h),
        }
    }
}

struct Buffers {
    held: Vec<Held>,
    bytes: usize,
}

impl Buffers {
    fn of(sizes: &BufferSizes) -> Buffers {
        let mut bytes = 0;
        let held = STEP_BUFFERS
            .iter()
            .map(|b| {
                let len: usize = b.shape(sizes).iter().product();
                match b.dtype {
                    Dtype::Float32 => {
                        bytes += 4 * len;
                        Held::Float32(vec![0.0; len])
                    }
                    Dtype::Float64 => {
                        bytes += 8 * len;
                        Held::Float64(vec![0.0; len])
                    }
                    Dtype::Int32 => {
                        bytes += 4 * len;
                        Held::Int32(vec![0; len])
                    }
                    Dtype::Bool => {
                        bytes += len;
                        Held::Bool(vec![false; len])
                    }
                }
            })
            .collect();
        Buffers { held, bytes }
    }

    fn obs(&mut self) -> &mut [f32] {
        match &mut self.held[0] {
            Held::Float32(v) => v,
            _ => unreachable!("obs is the first buffer, of float32"),
        }
    }

    fn buffers(&mut self) -> StepBuffers<'_> {
        StepBuffers::from_data(self.held.iter_mut().map(Held::data).collect()).expect("sized")
    }
}

fn control_config(json: Option<&String>, n_agents: Option<usize>) -> Config {
    let mut c = json.map_or_else(Config::default, |j| Config::from_json(j).expect("config"));
    if let Some(n) = n_agents {
        c.n_agents = n;
    }
    c.action_mode = ActionMode::Control;
    c
}

/// `steps` batches of uniform random normalised controls in `[-1, 1]`.
fn random_actions(width: usize, steps: usize) -> Vec<Vec<f64>> {
    let mut rng = stream(3, Stream::Controls);
    (0..steps)
        .map(|_| (0..width).map(|_| rng.random_range(-1.0..=1.0)).collect())
        .collect()
}

/// A vector of `e` sub-environments reset with seeds 3.. and its buffers.
fn vector(config: &Config, e: usize, autoreset: Autoreset) -> (VectorSim, Buffers) {
    let sizes = BufferSizes::of(config, e, autoreset).expect("sizes");
    let mut out = Buffers::of(&sizes);
    let mut v = VectorSim::new(config.clone(), e, autoreset, Some(1), 0).expect("vector");
    let seeds: Vec<u64> = (0..e as u64).map(|i| 3 + i).collect();
    v.reset(&seeds, out.obs()).expect("reset");
    (v, out)
}

fn kib(bytes: f64) -> String {
    format!("{:.1} KiB", bytes / 1024.0)
}

/// CPU seconds this process's threads have run (the scheduler's count, in
/// ns: a busy machine's waits for a core do not count).
fn cpu_seconds() -> f64 {
    let tasks = std::fs::read_dir("/proc/self/task").expect("/proc/self/task");
    let ns: u64 = tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("schedstat")).ok())
        .filter_map(|text| text.split_whitespace().next()?.parse::<u64>().ok())
        .sum();
    ns as f64 * 1e-9
}

fn resident_bytes() -> usize {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kib: usize = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|rest| rest.split_whitespace().next()?.parse().ok())
        .unwrap_or(0);
    kib * 1024
}

/// Heap of the vector per sub-environment, by the allocator and by part.
fn memory(config: &Config, e: usize, steps: usize) {
    let obs_row = 4 * config.n_agents * coopsearch_core::observation::obs_dim_of(config);
    let sizes = BufferSizes::of(config, e, Autoreset::NextStep).expect("sizes");
    let mut out = Buffers::of(&sizes);
    let actions = random_actions(e * config.n_agents * 2, steps.min(64));
    let (before, blocks_before) = held();
    let mut v = VectorSim::new(config.clone(), e, Autoreset::NextStep, Some(1), 0).expect("new");
    let (built, _) = held();
    let seeds: Vec<u64> = (0..e as u64).map(|i| 3 + i).collect();
    v.reset(&seeds, out.obs()).expect("reset");
    let (reset, _) = held();
    for s in 0..steps {
        let a = &actions[s % actions.len()];
        v.step(Actions::Continuous(a), out.buffers()).expect("step");
    }
    let (stepped, blocks) = held();
    let per = |b: isize| (b - before) as f64 / e as f64;
    println!(
        "n = {}, {} cells, {e} sub-environments, {steps} steps: heap per sub-environment {} \
         after new, {} after reset, {} after the steps ({:.0} blocks); beside it its \
         observation rows {} and the other step buffers {}",
        config.n_agents,
        config.n_cells(),
        kib(per(built)),
        kib(per(reset)),
        kib(per(stepped)),
        (blocks - blocks_before) as f64 / e as f64,
        kib(obs_row as f64),
        kib((out.bytes as f64 - obs_row as f64 * e as f64) / e as f64),
    );
    // Part by part, each shared part counted once among its holders.
    let mut names: Vec<&str> = Vec::new();
    let mut sums: Vec<f64> = Vec::new();
    for i in 0..e {
        for part in v.env(i).expect("in range").memory_parts() {
            let share = part.heap as f64 / part.holders as f64;
            match names.iter().position(|&n| n == part.name) {
                Some(k) => sums[k] += share,
                None => {
                    names.push(part.name);
                    sums.push(share);
                }
            }
        }
    }
    let total: f64 = sums.iter().sum();
    for (name, sum) in names.iter().zip(&sums) {
        println!("  {name:<32} {:>10}", kib(sum / e as f64));
    }
    println!(
        "  {:<32} {:>10}   (the allocator: {})",
        "sum of the parts",
        kib(total / e as f64),
        kib(per(stepped))
    );
}

/// Resident memory of a fresh process holding `e` sub-environments after
/// `steps` steps, beside the step buffers.
fn rss(config: &Config, e: usize, steps: usize) -> usize {
    let start = resident_bytes();
    let (mut v, mut out) = vector(config, e, Autoreset::NextStep);
    let actions = random_actions(e * config.n_agents * 2, 16);
    for s in 0..steps {
        v.step(Actions::Continuous(&actions[s % 16]), out.buffers())
            .expect("step");
    }
    resident_bytes().saturating_sub(start + out.bytes)
}

fn rss_growth(json: Option<&String>, n: Option<usize>, steps: usize) {
    let me = std::env::current_exe().expect("the program's path");
    let run = |e: usize| -> usize {
        let mut cmd = std::process::Command::new(&me);
        cmd.args(["rss", &e.to_string(), &steps.to_string()]);
        cmd.arg(n.map_or(String::new(), |n| n.to_string()));
        if let Some(j) = json {
            cmd.arg(j);
        }
        let text = cmd.output().expect("a child run").stdout;
        String::from_utf8_lossy(&text)
            .trim()
            .parse()
            .expect("bytes")
    };
    let (small, large) = (run(64), run(4096));
    println!(
        "  resident memory beside the step buffers: {} at 64, {} at 4096 sub-environments: \
         {} per sub-environment",
        kib(small as f64),
        kib(large as f64),
        kib((large as f64 - small as f64) / 4032.0)
    );
}

/// Wall and CPU seconds for `steps` single-simulator steps with
/// observations, as `bench_core`.
fn single(config: &Config, steps: usize, controls_seed: u64) -> (f64, f64) {
    let mut sim = Simulator::new(config.clone()).expect("config");
    sim.reset(3).expect("reset");
    let mut rng = stream(controls_seed, Stream::Controls);
    let controls: Vec<_> = (0..steps).map(|_| sim.random_controls(&mut rng)).collect();
    let mut out = vec![0f32; config.n_agents * obs_dim(&sim)];
    let (start, cpu) = (Instant::now(), cpu_seconds());
    for (k, c) in controls.iter().enumerate() {
        if sim.is_done() {
            sim.reset(3 + k as u64).expect("reset");
        }
        sim.step(c).expect("step");
        write_observations(&sim, &mut out);
    }
    let seconds = (start.elapsed().as_secs_f64(), cpu_seconds() - cpu);
    std::hint::black_box(&out);
    seconds
}

/// Wall and CPU seconds for `steps` batched steps of `e` sub-environments
/// on one thread.
fn batched(config: &Config, e: usize, steps: usize) -> (f64, f64) {
    let (mut v, mut out) = vector(config, e, Autoreset::NextStep);
    let actions = random_actions(e * config.n_agents * 2, steps.min(32));
    let (start, cpu) = (Instant::now(), cpu_seconds());
    for s in 0..steps {
        let a = &actions[s % actions.len()];
        v.step(Actions::Continuous(a), out.buffers()).expect("step");
    }
    let seconds = (start.elapsed().as_secs_f64(), cpu_seconds() - cpu);
    std::hint::black_box(out.obs());
    seconds
}

fn hash(config: &Config, e: usize, steps: usize) {
    for autoreset in [Autoreset::NextStep, Autoreset::SameStep] {
        let (mut v, mut out) = vector(config, e, autoreset);
        let actions = random_actions(e * config.n_agents * 2, steps);
        let mut h = DefaultHasher::new();
        for a in &actions {
            v.step(Actions::Continuous(a), out.buffers()).expect("step");
            out.held.iter().for_each(|b| b.hash_into(&mut h));
        }
        (0..e).for_each(|i| v.env(i).expect("in range").to_bytes().hash(&mut h));
        println!("{autoreset:?} {:016x}", h.finish());
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mode = args.first().map_or("memory", String::as_str);
    let num = |k: usize, default: usize| -> usize {
        args.get(k)
            .filter(|a| !a.starts_with('{'))
            .map_or(default, |a| a.parse().expect("a number"))
    };
    let json = args.iter().find(|a| a.starts_with('{'));
    match mode {
        "memory" | "parts" => {
            let (steps, e) = (num(1, 300), num(2, 1024));
            let ns: Vec<Option<usize>> = if json.is_some() {
                vec![None]
            } else {
                vec![Some(6), Some(10)]
            };
            for n in ns {
                memory(&control_config(json, n), e, steps);
                if mode == "memory" {
                    rss_growth(json, n, steps);
                }
            }
        }
        "rss" => {
            let (e, steps) = (num(1, 64), num(2, 300));
            let n = args.get(3).and_then(|a| a.parse().ok());
            println!("{}", rss(&control_config(json, n), e, steps));
        }
        "rate" => {
            let (e, rounds, steps) = (num(1, 1024), num(2, 3), num(3, 400));
            let config = control_config(json, None);
            let n = config.n_agents as f64;
            let (mut wall, mut cpu) = (Vec::new(), Vec::new());
            let single_steps = e * steps / 2;
            for round in 0..rounds {
                let s = single(&config, single_steps, round as u64);
                let b = batched(&config, e, steps);
                let single_rate = |t: f64| n * single_steps as f64 / t;
                let vector_rate = |t: f64| n * (e * steps) as f64 / t;
                wall.push(vector_rate(b.0) / single_rate(s.0));
                cpu.push(vector_rate(b.1) / single_rate(s.1));
                println!(
                    "round {round}: single {:.0} agent-steps/s ({:.0} per CPU second), vector \
                     ({e} envs, 1 thread) {:.0} ({:.0}): {:.1} % ({:.1} % in CPU time)",
                    single_rate(s.0),
                    single_rate(s.1),
                    vector_rate(b.0),
                    vector_rate(b.1),
                    100.0 * wall[round],
                    100.0 * cpu[round]
                );
            }
            wall.sort_by(f64::total_cmp);
            cpu.sort_by(f64::total_cmp);
            println!(
                "median {:.1} % ({:.1} % in CPU time)",
                100.0 * wall[rounds / 2],
                100.0 * cpu[rounds / 2]
            );
        }
        "vector" => {
            let (e, steps) = (num(1, 1024), num(2, 400));
            batched(&control_config(json, None), e, steps);
        }
        "single" => {
            single(&control_config(json, None), num(1, 409_600), 0);
        }
        "hash" => hash(&control_config(json, None), num(1, 48), num(2, 450)),
        other => panic!("unknown mode {other:?}: memory, rate, vector, single, hash or rss"),
    }
}
