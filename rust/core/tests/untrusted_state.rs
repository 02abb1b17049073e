//! Serialised states are untrusted (they come from pickles): a loaded state
//! must satisfy every invariant of a stepped one, or be refused; nothing
//! loaded may make a later call panic or produce non-finite output.

use coopsearch_core::config::{MapSharing, SpawnMode};
use coopsearch_core::observation;
use coopsearch_core::render::render;
use coopsearch_core::sim::AgentAction;
use coopsearch_core::{Config, Control, CoreError, Simulator};
use proptest::prelude::*;

mod common;
use common::obstacle;

/// Offsets of the leading fields of the postcard layout of [`Simulator`]
/// (config, grid, started, seed, step, poses, controls), read with the
/// format's varints; checked against the simulator's own values.
struct Layout {
    nx: (usize, usize),
    step: (usize, usize),
    poses: usize,
}

fn varint(bytes: &[u8], at: usize) -> (u128, usize) {
    let (mut value, mut shift, mut k) = (0u128, 0, at);
    loop {
        let b = bytes[k];
        value |= u128::from(b & 0x7f) << shift;
        k += 1;
        if b & 0x80 == 0 {
            return (value, k);
        }
        shift += 7;
    }
}

fn encode_varint(mut value: u128) -> Vec<u8> {
    let mut out = Vec::new();
    loop {
        let b = (value & 0x7f) as u8;
        value >>= 7;
        if value == 0 {
            out.push(b);
            return out;
        }
        out.push(b | 0x80);
    }
}

fn f64_at(bytes: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(bytes[at..at + 8].try_into().unwrap())
}

fn layout(sim: &Simulator, bytes: &[u8]) -> Layout {
    let (config_len, start) = varint(bytes, 0);
    let nx_at = start + config_len as usize;
    let (nx, after_nx) = varint(bytes, nx_at);
    assert_eq!(nx as usize, sim.grid().nx);
    let (ny, at) = varint(bytes, after_nx);
    assert_eq!(ny as usize, sim.grid().ny);
    let at = at + 16 + 1; // cell_w, cell_h, started
    let (_seed, step_at) = varint(bytes, at);
    let (step, after_step) = varint(bytes, step_at);
    assert_eq!(step as usize, sim.step_count());
    let (n, poses) = varint(bytes, after_step);
    assert_eq!(n as usize, sim.poses().len());
    for (i, p) in sim.poses().iter().enumerate() {
        assert_eq!(f64_at(bytes, poses + 24 * i), p.x);
        assert_eq!(f64_at(bytes, poses + 24 * i + 16), p.theta);
    }
    Layout {
        nx: (nx_at, after_nx),
        step: (step_at, after_step),
        poses,
    }
}

fn splice(bytes: &[u8], span: (usize, usize), with: &[u8]) -> Vec<u8> {
    [&bytes[..span.0], with, &bytes[span.1..]].concat()
}

fn with_f64(bytes: &[u8], at: usize, value: f64) -> Vec<u8> {
    let mut out = bytes.to_vec();
    out[at..at + 8].copy_from_slice(&value.to_le_bytes());
    out
}

/// Every occurrence of `old` (as 8 little-endian bytes) replaced by `new`.
fn replace_f64(bytes: &[u8], old: f64, new: f64) -> (Vec<u8>, usize) {
    let (pattern, mut out, mut count) = (old.to_le_bytes(), bytes.to_vec(), 0);
    let mut k = 0;
    while k + 8 <= out.len() {
        if out[k..k + 8] == pattern {
            out[k..k + 8].copy_from_slice(&new.to_le_bytes());
            count += 1;
            k += 8;
        } else {
            k += 1;
        }
    }
    (out, count)
}

fn refused(bytes: &[u8]) -> String {
    match Simulator::from_bytes(bytes) {
        Err(CoreError::Serialization(why)) => why,
        Err(other) => panic!("refused with a non-state error: {other}"),
        Ok(_) => panic!("a tampered state was accepted"),
    }
}

/// Half of the agents on the planner for `steps` steps (fewer if the episode ends).
fn planning_sim(config: Config, steps: usize) -> Simulator {
    let mut sim = Simulator::new(config).unwrap();
    sim.reset(5).unwrap();
    let n = sim.config().n_agents;
    let v = sim.config().v_max;
    for s in 0..steps {
        if sim.is_done() {
            break;
        }
        let actions: Vec<AgentAction> = (0..n)
            .map(|i| {
                if i % 2 == 0 {
                    AgentAction::Planner
                } else {
                    AgentAction::Control(Control {
                        v,
                        phi: if s % 3 == 0 { 0.3 } else { -0.2 },
                    })
                }
            })
            .collect();
        sim.step_actions(&actions).unwrap();
    }
    sim
}

/// After loading, every output is finite and observations are within their bounds.
fn assert_sane(sim: &Simulator) {
    let obs = observation::observations(sim);
    let (low, high) = observation::obs_bounds(sim);
    let dim = low.len();
    for (k, v) in obs.iter().enumerate() {
        let j = k % dim;
        assert!(
            v.is_finite() && *v >= low[j] && *v <= high[j],
            "observation entry {j} = {v} outside [{}, {}]",
            low[j],
            high[j]
        );
    }
    assert!(observation::state(sim).iter().all(|v| v.is_finite()));
    for p in sim.poses() {
        assert!(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite());
    }
}

#[test]
fn a_grid_size_that_wraps_the_cell_count_is_refused() {
    let sim = planning_sim(Config::default(), 3);
    let bytes = sim.to_bytes();
    let at = layout(&sim, &bytes);
    // nx + 2^63 times ny = 10 wraps back to nx * ny (mod 2^64): the old size check passed.
    let nx = sim.grid().nx as u128 + (1u128 << 63);
    let tampered = splice(&bytes, at.nx, &encode_varint(nx));
    let why = refused(&tampered);
    assert!(why.contains("grid"), "{why}");
    let tampered = splice(&bytes, at.nx, &encode_varint(u64::MAX as u128));
    refused(&tampered);
}

#[test]
fn non_finite_or_outside_poses_are_refused() {
    let sim = planning_sim(Config::default(), 3);
    let bytes = sim.to_bytes();
    let at = layout(&sim, &bytes);
    for (offset, value) in [
        (0, f64::NAN),
        (0, f64::INFINITY),
        (8, 1e9),
        (8, -1e-3),
        (0, 150.0 + 1e-9),
        (16, 4.0),
        (16, f64::NAN),
    ] {
        let why = refused(&with_f64(&bytes, at.poses + offset, value));
        assert!(why.contains("agent 0"), "{why}");
    }
    // Untampered, it loads and continues identically.
    let copy = Simulator::from_bytes(&bytes).unwrap();
    assert_eq!(copy.to_bytes(), bytes);
}

#[test]
fn step_counters_beyond_the_episode_are_refused() {
    let config = Config {
        max_steps: 10,
        ..Config::default()
    };
    let sim = planning_sim(config, 4);
    let bytes = sim.to_bytes();
    let at = layout(&sim, &bytes);
    for step in [11u128, 1 << 40, u64::MAX as u128] {
        let why = refused(&splice(&bytes, at.step, &encode_varint(step)));
        assert!(why.contains("max_steps"), "{why}");
    }
    // Within the episode but not matching the recorded series.
    refused(&splice(&bytes, at.step, &encode_varint(7)));
}

#[test]
fn scan_and_detection_times_in_the_future_or_not_finite_are_refused() {
    let sim = planning_sim(Config::default(), 6);
    let t = sim.time();
    let bytes = sim.to_bytes();
    // The last scan time of a scanned cell appears in the maps (and elsewhere):
    // each occurrence tampered alone must be refused.
    let scanned = sim
        .global_map()
        .last_scan
        .iter()
        .copied()
        .find(|&s| s > 0.0 && s < t)
        .expect("some cell was scanned during the episode");
    for bad in [f64::NAN, t + 0.5, 1e300, -1.0] {
        let (all, count) = replace_f64(&bytes, scanned, bad);
        assert!(count > 0);
        refused(&all);
    }
}

#[test]
fn plan_points_outside_the_area_are_refused_and_would_draw_quickly() {
    let sim = planning_sim(Config::default(), 2);
    let plan = sim.last_plan(0).expect("agent 0 plans");
    let end = *plan.chosen.last().unwrap();
    assert_ne!(end.position(), sim.poses()[0].position());
    let bytes = sim.to_bytes();
    for bad in [1e9, f64::NAN, -1e-6, f64::INFINITY] {
        let (tampered, count) = replace_f64(&bytes, end.y, bad);
        assert!(count > 0);
        let why = refused(&tampered);
        assert!(why.contains("plan"), "{why}");
    }
}

#[test]
fn every_stepped_state_loads_back_exactly() {
    let configs = [
        Config::default(),
        Config {
            sigma: 4.0,
            sigma_heading: 0.3,
            sigma_speed: 1.0,
            map_sharing: MapSharing::Perceived,
            detection_probability: 0.5,
            ..Config::default()
        },
        Config {
            map_sharing: MapSharing::Global,
            terminate_on_all_detected: true,
            sensor_radius: 60.0,
            ..Config::preset("obstacles").unwrap()
        },
        Config {
            v_min: 1.0,
            max_steps: 7,
            ..Config::default()
        },
    ];
    for config in configs {
        // Built but never reset, and at several points of an episode.
        let fresh = Simulator::new(config.clone()).unwrap();
        Simulator::from_bytes(&fresh.to_bytes()).unwrap();
        for steps in [0, 1, 5] {
            let steps = steps.min(config.max_steps);
            let sim = planning_sim(config.clone(), steps);
            let copy = Simulator::from_bytes(&sim.to_bytes())
                .unwrap_or_else(|e| panic!("{steps} steps of {config:?}: {e}"));
            assert_eq!(copy.to_bytes(), sim.to_bytes());
        }
        let mut sim = planning_sim(config.clone(), 0);
        while !sim.is_done() && sim.step_count() < 40 {
            let n = sim.config().n_agents;
            sim.step_actions(&vec![AgentAction::Planner; n]).unwrap();
        }
        Simulator::from_bytes(&sim.to_bytes()).unwrap();
    }
}

#[test]
fn a_config_that_is_not_a_json_object_is_refused_inside_state_bytes() {
    let sim = Simulator::new(Config::default()).unwrap();
    let bytes = sim.to_bytes();
    let (len, at) = varint(&bytes, 0);
    let text = "[]";
    let tampered = [
        &encode_varint(text.len() as u128)[..],
        text.as_bytes(),
        &bytes[at + len as usize..],
    ]
    .concat();
    assert!(Simulator::from_bytes(&tampered).is_err());
}

/// Drives a loaded state through every call a user can make.
fn exercise(mut sim: Simulator) {
    assert_sane(&sim);
    let _ = render(&sim);
    let _ = sim.metrics().summary();
    let n = sim.config().n_agents;
    for k in 0..3 {
        let actions: Vec<AgentAction> = (0..n)
            .map(|i| {
                if (i + k) % 2 == 0 {
                    AgentAction::Planner
                } else {
                    AgentAction::Control(Control::default())
                }
            })
            .collect();
        if sim.step_actions(&actions).is_err() {
            break;
        }
        assert_sane(&sim);
    }
    let _ = render(&sim);
    if sim.reset(9).is_ok() {
        assert_sane(&sim);
    }
}

/// The state every fuzz case tampers with, built once.
fn fuzz_base() -> &'static [u8] {
    static BASE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    BASE.get_or_init(|| {
        let config = Config {
            n_agents: 4,
            sigma: 2.0,
            map_sharing: MapSharing::Perceived,
            ..Config::preset("obstacles").unwrap()
        };
        planning_sim(config, 5).to_bytes()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn flipped_bytes_never_panic(
        flips in prop::collection::vec((any::<prop::sample::Index>(), 1u8..=255), 1..6),
    ) {
        let mut bytes = fuzz_base().to_vec();
        for (index, mask) in flips {
            let at = index.index(bytes.len());
            bytes[at] ^= mask;
        }
        if let Ok(sim) = Simulator::from_bytes(&bytes) {
            exercise(sim);
        }
    }

    #[test]
    fn overwritten_numbers_never_panic(
        at in any::<prop::sample::Index>(),
        value in prop_oneof![
            Just(f64::NAN), Just(f64::INFINITY), Just(-1e300), Just(1e9), Just(-1.0),
            Just(0.0), Just(5e-324), -1e4..1e4f64,
        ],
    ) {
        let base = fuzz_base();
        let at = at.index(base.len() - 8);
        if let Ok(sim) = Simulator::from_bytes(&with_f64(base, at, value)) {
            exercise(sim);
        }
    }

}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    #[test]
    fn random_episodes_load_back(
        obstacles in prop::collection::vec(obstacle(), 0..4),
        seed in 0u64..1000,
        sigma in 0.0..5.0f64,
        sharing in prop_oneof![Just(MapSharing::None), Just(MapSharing::Perceived), Just(MapSharing::Global)],
        plan in prop::collection::vec(prop::collection::vec((0.0..=1.0f64, -1.0..=1.0f64, any::<bool>()), 3), 0..25),
        dt in 0.1..3.0f64,
        spawn in prop_oneof![Just(SpawnMode::Random), Just(SpawnMode::Edge)],
    ) {
        let config = Config {
            n_agents: 3, obstacles, dt, sigma, sigma_speed: sigma, map_sharing: sharing, spawn,
            max_steps: 20, ..Config::default()
        };
        let Ok(mut sim) = Simulator::new(config.clone()) else { return Ok(()) };
        sim.reset(seed).unwrap();
        for triples in plan {
            if sim.is_done() {
                break;
            }
            let actions: Vec<AgentAction> = triples
                .iter()
                .map(|&(a, b, planner)| if planner {
                    AgentAction::Planner
                } else {
                    AgentAction::Control(Control { v: a * config.v_max, phi: b * config.phi_max })
                })
                .collect();
            sim.step_actions(&actions).unwrap();
            let copy = Simulator::from_bytes(&sim.to_bytes());
            prop_assert!(copy.is_ok(), "{:?}", copy.err());
        }
    }
}
