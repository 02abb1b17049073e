//! Synthetic networks with deterministic weights, for the benches, the
//! profiling example and the tests of the learned actors (no `rand` needed,
//! the same weights on every machine).

use super::mlp::{Dense, Mlp};

/// `n` values in `[-scale, scale)` from a small xorshift generator seeded by `seed`.
pub fn values(n: usize, seed: u64, scale: f32) -> Vec<f32> {
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
        })
        .collect()
}

/// A network of layer widths `sizes` (input first): tanh hidden layers, an
/// identity output, weights of scale `1.5 / sqrt(inputs)` and small biases.
pub fn network(sizes: &[usize]) -> Mlp {
    let last = sizes.len() - 2;
    let layers = sizes
        .windows(2)
        .enumerate()
        .map(|(k, pair)| {
            let (i, o) = (pair[0], pair[1]);
            let w = values(o * i, 10 + k as u64, 1.5 / (i as f32).sqrt());
            let b = values(o, 20 + k as u64, 0.1);
            let act = if k == last { "identity" } else { "tanh" };
            Dense::new(k, &w, &[o, i], &b, &[o], act).expect("a synthetic layer is valid")
        })
        .collect();
    Mlp::new(layers, None).expect("a synthetic network is valid")
}
