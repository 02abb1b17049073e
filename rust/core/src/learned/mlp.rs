//! A multilayer perceptron's forward pass in float32 whose result for a row
//! depends on that row and the weights alone, bit for bit, whatever the batch
//! and the machine.
//!
//! Each output `o` of a layer is `act(s + b[o])` with `s` summed in one fixed
//! order: lane `l` (of [`LANES`]) adds `w[o, i] * x[i]` for `i = l, l + 8,
//! l + 16, ...` in increasing `i`, starting from `+0.0`; the lanes are then
//! combined as `((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7))`. Every
//! product and sum is a separately rounded IEEE float32 operation (Rust never
//! fuses them into an FMA) and `tanh` gives the bits of the pure-Rust
//! `libm::tanhf`. Each (row, output) sum has its own accumulators, so neither
//! the batch size, the row's place in it, the threads nor the CPU's vector
//! width changes a bit.
//!
//! The kernel stores each output's weights as a row padded with zeros to whole
//! lanes, so that the eight lane sums of one output and one row are the eight
//! entries of one vector and a step of the sum is a vector multiply and a
//! vector add of eight consecutive inputs. It takes [`ROW_GROUP`] rows and one
//! output at a time, the rows' input vectors first gathered step by step (the
//! eight inputs `8i..8i + 8` of every row of the group side by side), so that
//! a step loads the output's weight vector once for all the rows and reads
//! each input vector straight into its multiply; the rows left over go in
//! groups of eight, six or four the same way, then at most three rows with
//! more outputs at a time. The lanes are combined with horizontal adds that pair
//! them as above.
//! That is only a schedule (the operations of each sum are the ones above, in
//! that order), so any grouping of rows gives the same bits. Where the CPU has
//! AVX2 (detected at run time) the kernel is AVX intrinsics and `tanh` is
//! evaluated eight outputs at a time (`super::tanh`, the same float32
//! operations as `libm::tanhf`, checked equal over all 2^32 float32); elsewhere
//! it is portable code and `libm::tanhf` itself. The tests compare every
//! schedule with the order written out plainly, one row and one output at a
//! time.

use rayon::prelude::*;

#[cfg(target_arch = "x86_64")]
use super::tanh::avx2 as tanh;
use crate::error::{CoreError, Result};

/// Independent accumulators of a dot product (and the zero padding of a row).
pub const LANES: usize = 8;
/// Most layers an actor may have.
pub const MAX_LAYERS: usize = 64;
/// Most inputs or outputs of one layer.
pub const MAX_WIDTH: usize = 4096;
/// Most weights and biases of an actor, all layers together (32 MiB of float32).
pub const MAX_PARAMETERS: usize = 1 << 23;
/// Largest magnitude of a weight, bias or observation mean.
pub const MAX_ABS_PARAMETER: f32 = 1e6;
/// Largest observation clip.
pub const MAX_OBS_CLIP: f64 = 1e6;
/// Rows the kernel takes at a time, each weight loaded once for all of them
/// (twelve accumulators, the weight and a product fill 14 of the 16 AVX registers).
pub const ROW_GROUP: usize = 12;
/// Rows a thread takes at a time; smaller batches run on the calling thread.
const BLOCK_ROWS: usize = 64;

/// A layer's activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Identity,
    Tanh,
    Relu,
}

impl Activation {
    /// The names an exported actor may use, in this order.
    pub const NAMES: [&'static str; 3] = ["identity", "tanh", "relu"];

    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "identity" => Some(Activation::Identity),
            "tanh" => Some(Activation::Tanh),
            "relu" => Some(Activation::Relu),
            _ => None,
        }
    }

    #[inline]
    fn apply(self, v: f32) -> f32 {
        match self {
            Activation::Identity => v,
            Activation::Tanh => libm::tanhf(v),
            Activation::Relu => {
                if v < 0.0 {
                    0.0
                } else {
                    v
                }
            }
        }
    }
}

impl Activation {
    /// The activation of every entry of a padded row (whole lanes); with `AVX`,
    /// `tanh` eight entries at a time in AVX2 (the same bits).
    #[inline(always)]
    fn apply_row<const AVX: bool>(self, row: &mut [f32]) {
        match self {
            Activation::Identity => {}
            #[cfg(target_arch = "x86_64")]
            Activation::Tanh if AVX => {
                for lanes in row.as_chunks_mut::<LANES>().0 {
                    // SAFETY: `AVX` is only set by `Dense::apply` where the CPU has AVX2.
                    unsafe { *lanes = tanh::store(tanh::tanh(tanh::load(lanes))) };
                }
            }
            _ => row.iter_mut().for_each(|v| *v = self.apply(*v)),
        }
    }
}

/// `n` rounded up to whole lanes: the length of a padded row.
fn padded(n: usize) -> usize {
    n.div_ceil(LANES) * LANES
}

/// A shape as Python writes it: `(7,)`, `(128, 269)`.
pub(crate) fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => {
            let parts: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
            format!("({})", parts.join(", "))
        }
    }
}

/// The first entry of `values` that is not finite or exceeds `bound` in magnitude.
fn first_out_of_bound(values: &[f32], bound: f32) -> Option<(usize, f32)> {
    values
        .iter()
        .position(|v| !v.is_finite() || v.abs() > bound)
        .map(|at| (at, values[at]))
}

/// One layer, `x -> act(W x + b)`. `W` is stored row by row (an output's
/// weights from each input), each row padded with zeros to whole lanes.
#[derive(Debug, Clone)]
pub struct Dense {
    inputs: usize,
    outputs: usize,
    weights: Vec<f32>,
    bias: Vec<f32>,
    activation: Activation,
}

impl Dense {
    /// Layer `index` of an actor from its weight (shape `(outputs, inputs)`,
    /// torch's layout, row-major data), its bias (shape `(outputs,)`) and its
    /// activation (one of [`Activation::NAMES`]); every entry finite and at
    /// most [`MAX_ABS_PARAMETER`] in magnitude.
    pub fn new(
        index: usize,
        weight: &[f32],
        weight_shape: &[usize],
        bias: &[f32],
        bias_shape: &[usize],
        activation: &str,
    ) -> Result<Self> {
        let fail = |what: String| Err(CoreError::Policy(format!("layer {index}: {what}")));
        let (outputs, inputs) = match (weight_shape, bias_shape) {
            (&[o, i], &[b]) if b == o => (o, i),
            _ => {
                return fail(format!(
                    "weight {} and bias {} do not fit (weight (outputs, inputs), bias (outputs,))",
                    shape_text(weight_shape),
                    shape_text(bias_shape)
                ))
            }
        };
        if outputs == 0 || inputs == 0 || outputs > MAX_WIDTH || inputs > MAX_WIDTH {
            return fail(format!(
                "weight {}; each side must be 1 to {MAX_WIDTH}",
                shape_text(weight_shape)
            ));
        }
        if weight.len() != outputs * inputs || bias.len() != outputs {
            return fail(format!(
                "{} weights and {} biases given for shapes {} and {}",
                weight.len(),
                bias.len(),
                shape_text(weight_shape),
                shape_text(bias_shape)
            ));
        }
        let Some(activation) = Activation::parse(activation) else {
            return fail(format!(
                "activation '{activation}'; allowed: {}",
                Activation::NAMES.join(", ")
            ));
        };
        let rule = format!(
            "weights and biases must be finite and at most {MAX_ABS_PARAMETER:e} in magnitude"
        );
        if let Some((at, v)) = first_out_of_bound(weight, MAX_ABS_PARAMETER) {
            return fail(format!(
                "weight entry ({}, {}) is {v}; {rule}",
                at / inputs,
                at % inputs
            ));
        }
        if let Some((at, v)) = first_out_of_bound(bias, MAX_ABS_PARAMETER) {
            return fail(format!("bias entry {at} is {v}; {rule}"));
        }
        let stride = padded(inputs);
        let mut padded_rows = vec![0.0; outputs * stride];
        for (row, w) in padded_rows
            .chunks_exact_mut(stride)
            .zip(weight.chunks_exact(inputs))
        {
            row[..inputs].copy_from_slice(w);
        }
        Ok(Dense {
            inputs,
            outputs,
            weights: padded_rows,
            bias: bias.to_vec(),
            activation,
        })
    }

    pub fn inputs(&self) -> usize {
        self.inputs
    }

    pub fn outputs(&self) -> usize {
        self.outputs
    }

    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// `rows` padded rows of `x` (zero padding) into rows of `y`
    /// (`padded(outputs)` entries each, the padding set to zero); `gathered` is
    /// room for the kernel's own layout of a group's inputs.
    fn apply(&self, x: &[f32], rows: usize, y: &mut [f32], gathered: &mut Vec<Lanes>) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX and AVX2, checked just above.
            unsafe { self.apply_avx2(x, rows, y, gathered) };
            return;
        }
        self.apply_in::<false>(x, rows, y, gathered);
    }

    /// [`Dense::apply`] in AVX2 (the same operations, 256-bit vectors).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,avx2")]
    fn apply_avx2(&self, x: &[f32], rows: usize, y: &mut [f32], gathered: &mut Vec<Lanes>) {
        self.apply_in::<true>(x, rows, y, gathered);
    }

    /// The kernel: [`ROW_GROUP`] rows at a time, then the rows left in groups of 8,
    /// 6 or 4 the same way and the last three or fewer with more outputs at a time
    /// (each row's bits do not depend on its group); with `AVX` its sums and `tanh`
    /// in AVX2 intrinsics (only where the CPU has AVX2), else in portable code.
    #[inline(always)]
    fn apply_in<const AVX: bool>(
        &self,
        x: &[f32],
        rows: usize,
        y: &mut [f32],
        gathered: &mut Vec<Lanes>,
    ) {
        let (xs, ys) = (padded(self.inputs), padded(self.outputs));
        let (mut x, mut y) = (&x[..rows * xs], &mut y[..rows * ys]);
        // the next `n` rows of `x` and of `y`
        let mut take = |n: usize| {
            let (xa, xr) = x.split_at(n * xs);
            let (ya, yr) = std::mem::take(&mut y).split_at_mut(n * ys);
            (x, y) = (xr, yr);
            (xa, ya)
        };
        for _ in 0..rows / ROW_GROUP {
            let (x, y) = take(ROW_GROUP);
            self.gathered_group::<ROW_GROUP, AVX>(x, y, gathered);
        }
        let mut left = rows % ROW_GROUP;
        if left >= 8 {
            let (x, y) = take(8);
            self.gathered_group::<8, AVX>(x, y, gathered);
            left -= 8;
        }
        if left >= 6 {
            let (x, y) = take(6);
            self.gathered_group::<6, AVX>(x, y, gathered);
            left -= 6;
        } else if left >= 4 {
            let (x, y) = take(4);
            self.gathered_group::<4, AVX>(x, y, gathered);
            left -= 4;
        }
        // (more outputs at a time: 8 accumulator vectors or more in flight, to hide
        // the latency of the adds)
        let (x, y) = take(left);
        match left {
            1 => self.group::<1, 8, AVX>(x, y),
            2 => self.group::<2, 4, AVX>(x, y),
            3 => self.group::<3, 3, AVX>(x, y),
            _ => {}
        }
    }

    /// `R` rows of `x` into `R` rows of `y`, one output at a time, the rows' input
    /// vectors gathered first into `gathered`: step `i` holds vector `i` of each row,
    /// in row order, so that the kernel walks one array.
    #[inline(always)]
    fn gathered_group<const R: usize, const AVX: bool>(
        &self,
        x: &[f32],
        y: &mut [f32],
        gathered: &mut Vec<Lanes>,
    ) {
        let (xs, ys) = (padded(self.inputs), padded(self.outputs));
        let steps = xs / LANES;
        if gathered.len() < steps * R {
            gathered.resize(steps * R, [0.0; LANES]);
        }
        let gathered = gathered[..steps * R].as_chunks_mut::<R>().0;
        for (r, row) in x.chunks_exact(xs).enumerate() {
            for (step, v) in gathered.iter_mut().zip(row.as_chunks().0) {
                step[r] = *v;
            }
        }
        // each row's outputs as a slice of `outputs` entries: no bound to check per entry
        let outputs = self.outputs;
        let mut out_rows = y.chunks_exact_mut(ys).map(|row| &mut row[..outputs]);
        let mut out: [&mut [f32]; R] =
            std::array::from_fn(|_| out_rows.next().expect("a group's rows"));
        for o in 0..outputs {
            let w = self.weights[o * xs..(o + 1) * xs].as_chunks().0;
            let sums = gathered_sums::<R, AVX>(w, gathered, self.bias[o]);
            for (row, &v) in out.iter_mut().zip(&sums) {
                row[o] = v;
            }
        }
        for row in y.chunks_exact_mut(ys) {
            row[self.outputs..].fill(0.0);
            self.activation.apply_row::<AVX>(row);
        }
    }

    /// `R` rows of `x` into `R` rows of `y`, `O` outputs at a time (then one at a time).
    #[inline(always)]
    fn group<const R: usize, const O: usize, const AVX: bool>(&self, x: &[f32], y: &mut [f32]) {
        let (xs, ys) = (padded(self.inputs), padded(self.outputs));
        let rows: [&[Lanes]; R] = std::array::from_fn(|r| x[r * xs..(r + 1) * xs].as_chunks().0);
        let mut store = |first: usize, sums: &[[f32; R]]| {
            for (q, per_row) in sums.iter().enumerate() {
                for (r, &v) in per_row.iter().enumerate() {
                    y[r * ys + first + q] = v;
                }
            }
        };
        let mut outputs = self.weights.chunks_exact(O * xs);
        for (k, w) in (&mut outputs).enumerate() {
            let first = k * O;
            let w: [&[Lanes]; O] = std::array::from_fn(|q| w[q * xs..(q + 1) * xs].as_chunks().0);
            let b: [f32; O] = std::array::from_fn(|q| self.bias[first + q]);
            store(first, &sums::<O, R, AVX>(w, rows, b));
        }
        let done = self.outputs - self.outputs % O;
        for (k, w) in outputs.remainder().chunks_exact(xs).enumerate() {
            let o = done + k;
            store(
                o,
                &sums::<1, R, AVX>([w.as_chunks().0], rows, [self.bias[o]]),
            );
        }
        for row in y.chunks_exact_mut(ys) {
            row[self.outputs..].fill(0.0);
            self.activation.apply_row::<AVX>(row);
        }
    }
}

/// Eight float32: eight consecutive inputs or weights, or the lane sums of one
/// output and one row.
type Lanes = [f32; LANES];

/// The lanes of one sum combined in the documented order.
#[inline(always)]
fn combine(a: Lanes) -> f32 {
    ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))
}

/// The pre-activations `[r]`, `sum + b`, of one output `w` (a padded weight row)
/// and the `R` rows of a gathered group (`x[i][r]`: vector `i` of row `r`), each sum
/// in the documented order; in AVX intrinsics with `AVX`.
#[inline(always)]
fn gathered_sums<const R: usize, const AVX: bool>(
    w: &[Lanes],
    x: &[[Lanes; R]],
    b: f32,
) -> [f32; R] {
    #[cfg(target_arch = "x86_64")]
    if AVX {
        // SAFETY: `AVX` is only set by `Dense::apply` where the CPU has AVX2.
        return unsafe { avx::gathered_sums(w, x, b) };
    }
    let x = &x[..w.len()];
    // lane `l` of each adds `w * x` over the inputs `l, l + 8, ...` in order, from +0.0
    let mut acc = [[0.0f32; LANES]; R];
    for (wv, xv) in w.iter().zip(x) {
        for (a, xv) in acc.iter_mut().zip(xv) {
            for l in 0..LANES {
                a[l] += wv[l] * xv[l];
            }
        }
    }
    acc.map(|a| combine(a) + b)
}

/// The pre-activations `[q][r]`, `sum + b[q]`, of outputs `w[q]` (padded weight
/// rows) and rows `x[r]` (padded input rows of the same length), each sum in the
/// documented order; in AVX intrinsics with `AVX`.
#[inline(always)]
fn sums<const O: usize, const R: usize, const AVX: bool>(
    w: [&[Lanes]; O],
    x: [&[Lanes]; R],
    b: [f32; O],
) -> [[f32; R]; O] {
    #[cfg(target_arch = "x86_64")]
    if AVX {
        // SAFETY: `AVX` is only set by `Dense::apply` where the CPU has AVX2.
        return unsafe { avx::sums(w, x, b) };
    }
    let n = w[0].len();
    let (w, x): ([&[Lanes]; O], [&[Lanes]; R]) = (w.map(|w| &w[..n]), x.map(|x| &x[..n]));
    // lane `l` of each adds `w * x` over the inputs `l, l + 8, ...` in order, from +0.0
    let mut acc = [[[0.0f32; LANES]; R]; O];
    for i in 0..n {
        let xv: [Lanes; R] = x.map(|x| x[i]);
        for (a, w) in acc.iter_mut().zip(w) {
            let wv = w[i];
            for (a, xv) in a.iter_mut().zip(&xv) {
                for l in 0..LANES {
                    a[l] += wv[l] * xv[l];
                }
            }
        }
    }
    std::array::from_fn(|q| acc[q].map(|a| combine(a) + b[q]))
}

/// The kernel's sums in AVX intrinsics: each a separate multiply and add of
/// float32 vectors (`vmulps`, `vaddps`; never fused), the lanes combined by two
/// horizontal adds and an add of the vector's halves, which pair them as the
/// documented order does.
#[cfg(target_arch = "x86_64")]
mod avx {
    use super::Lanes;
    use std::arch::x86_64::*;

    #[inline]
    #[target_feature(enable = "avx")]
    fn load(v: &Lanes) -> __m256 {
        // SAFETY: `v` holds the 8 float32 an unaligned 256-bit load reads.
        unsafe { _mm256_loadu_ps(v.as_ptr()) }
    }

    /// `((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7)) + b` of each of four vectors:
    /// `hadd` pairs neighbouring lanes within each 128-bit half, twice, and the halves
    /// are added last.
    #[inline]
    #[target_feature(enable = "avx")]
    fn reduce(a: [__m256; 4], b: f32) -> [f32; 4] {
        let pairs = _mm256_hadd_ps(_mm256_hadd_ps(a[0], a[1]), _mm256_hadd_ps(a[2], a[3]));
        let halves = _mm_add_ps(
            _mm256_castps256_ps128(pairs),
            _mm256_extractf128_ps::<1>(pairs),
        );
        let mut out = [0.0; 4];
        // SAFETY: `out` has room for the 4 float32 an unaligned 128-bit store writes.
        unsafe { _mm_storeu_ps(out.as_mut_ptr(), _mm_add_ps(halves, _mm_set1_ps(b))) };
        out
    }

    /// [`super::gathered_sums`] in AVX: per step one load of the weights and, for
    /// each row, a multiply that reads the row's input vector and an add.
    #[inline]
    #[target_feature(enable = "avx")]
    pub(super) fn gathered_sums<const R: usize>(w: &[Lanes], x: &[[Lanes; R]], b: f32) -> [f32; R] {
        let mut acc = [_mm256_setzero_ps(); R];
        let step = |acc: &mut [__m256; R], w: &Lanes, x: &[Lanes; R]| {
            let wv = load(w);
            for (a, x) in acc.iter_mut().zip(x) {
                *a = _mm256_add_ps(*a, _mm256_mul_ps(wv, load(x)));
            }
        };
        // two steps an iteration, in order (half the loop's own instructions)
        let ((w2, w1), (x2, x1)) = (w.as_chunks::<2>(), x[..w.len()].as_chunks::<2>());
        for (w, x) in w2.iter().zip(x2) {
            step(&mut acc, &w[0], &x[0]);
            step(&mut acc, &w[1], &x[1]);
        }
        for (w, x) in w1.iter().zip(x1) {
            step(&mut acc, w, x);
        }
        // four rows a reduction, the last one's missing rows filled with its first
        let mut out = [0.0; R];
        for (o, a) in out.chunks_mut(4).zip(acc.chunks(4)) {
            let sums = reduce(
                std::array::from_fn(|j| a.get(j).copied().unwrap_or(a[0])),
                b,
            );
            o.copy_from_slice(&sums[..o.len()]);
        }
        out
    }

    #[inline]
    #[target_feature(enable = "avx")]
    pub(super) fn sums<const O: usize, const R: usize>(
        w: [&[Lanes]; O],
        x: [&[Lanes]; R],
        b: [f32; O],
    ) -> [[f32; R]; O] {
        const { assert!(R <= 4, "one reduction takes four rows") };
        let n = w[0].len();
        assert!(w.iter().all(|w| w.len() == n) && x.iter().all(|x| x.len() >= n));
        let mut acc = [[_mm256_setzero_ps(); R]; O];
        for i in 0..n {
            // SAFETY: `i < n`, and every slice holds at least `n` entries (asserted above).
            let xv: [__m256; R] = std::array::from_fn(|r| load(unsafe { x[r].get_unchecked(i) }));
            for (a, w) in acc.iter_mut().zip(w) {
                // SAFETY: as above.
                let wv = load(unsafe { w.get_unchecked(i) });
                for (a, &xv) in a.iter_mut().zip(&xv) {
                    *a = _mm256_add_ps(*a, _mm256_mul_ps(wv, xv));
                }
            }
        }
        std::array::from_fn(|q| {
            let four = std::array::from_fn(|r| acc[q].get(r).copied().unwrap_or(acc[q][0]));
            let sums = reduce(four, b[q]);
            std::array::from_fn(|r| sums[r])
        })
    }
}

/// The observation normalisation of Stable-Baselines3's `VecNormalize`:
/// `clip((x - mean) * scale, -clip, clip)` with `scale = 1 / sqrt(var + eps)`
/// computed in float64 and rounded once to float32.
#[derive(Debug, Clone)]
pub struct Normalisation {
    mean: Vec<f32>,
    scale: Vec<f32>,
    clip: f32,
}

impl Normalisation {
    /// From the running mean and variance of the observations, `epsilon` and
    /// the clip: means finite and at most [`MAX_ABS_PARAMETER`] in magnitude,
    /// variances finite and `>= 0`, `epsilon` finite and `>= 0` with every
    /// scale finite in float32, the clip finite in `(0, 1e6]`.
    pub fn new(mean: &[f32], var: &[f32], epsilon: f64, clip: f64) -> Result<Self> {
        let fail = |what: String| Err(CoreError::Policy(what));
        if mean.len() != var.len() {
            return fail(format!(
                "obs_mean has {} entries, obs_var {}; they must have the same shape",
                mean.len(),
                var.len()
            ));
        }
        if let Some((at, v)) = first_out_of_bound(mean, MAX_ABS_PARAMETER) {
            return fail(format!(
                "obs_mean entry {at} is {v}; the means must be finite and at most \
                 {MAX_ABS_PARAMETER:e} in magnitude"
            ));
        }
        if let Some(at) = var.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return fail(format!(
                "obs_var entry {at} is {}; the variances must be finite and >= 0",
                var[at]
            ));
        }
        if !(epsilon.is_finite() && epsilon >= 0.0) {
            return fail(format!("obs_epsilon {epsilon}; allowed: finite, >= 0"));
        }
        if !(clip.is_finite() && clip > 0.0 && clip <= MAX_OBS_CLIP) {
            return fail(format!(
                "obs_clip {clip}; allowed: finite, in (0, {MAX_OBS_CLIP:e}]"
            ));
        }
        let scale: Vec<f32> = var
            .iter()
            .map(|&v| (1.0 / (f64::from(v) + epsilon).sqrt()) as f32)
            .collect();
        if let Some(at) = scale.iter().position(|s| !s.is_finite()) {
            return fail(format!(
                "obs_var entry {at} is {} and obs_epsilon {epsilon}: the scale \
                 1 / sqrt(var + eps) is not finite in float32",
                var[at]
            ));
        }
        Ok(Normalisation {
            mean: mean.to_vec(),
            scale,
            clip: clip as f32,
        })
    }

    pub fn len(&self) -> usize {
        self.mean.len()
    }

    pub fn is_empty(&self) -> bool {
        self.mean.is_empty()
    }

    fn apply(&self, x: &mut [f32]) {
        for ((v, &m), &s) in x.iter_mut().zip(&self.mean).zip(&self.scale) {
            *v = ((*v - m) * s).clamp(-self.clip, self.clip);
        }
    }
}

/// An actor's network: optional normalisation, the layers, then a clip of
/// every output to `[-1, 1]`.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Dense>,
    normalisation: Option<Normalisation>,
}

impl Mlp {
    /// Checks that the layers chain (each takes what the one before gives), that
    /// there are 1 to [`MAX_LAYERS`] of them with at most [`MAX_PARAMETERS`]
    /// weights and biases, and that the normalisation has one entry per input.
    pub fn new(layers: Vec<Dense>, normalisation: Option<Normalisation>) -> Result<Self> {
        let fail = |what: String| Err(CoreError::Policy(what));
        if layers.is_empty() || layers.len() > MAX_LAYERS {
            return fail(format!(
                "an exported actor has 1 to {MAX_LAYERS} layers, this one {}",
                layers.len()
            ));
        }
        for (k, pair) in layers.windows(2).enumerate() {
            if pair[1].inputs != pair[0].outputs {
                return fail(format!(
                    "layer {} takes {} inputs, layer {k} gives {}",
                    k + 1,
                    pair[1].inputs,
                    pair[0].outputs
                ));
            }
        }
        let parameters: usize = layers.iter().map(|l| l.outputs * (l.inputs + 1)).sum();
        if parameters > MAX_PARAMETERS {
            return fail(format!(
                "{parameters} weights and biases; an exported actor has at most {MAX_PARAMETERS}"
            ));
        }
        if let Some(n) = &normalisation {
            if n.len() != layers[0].inputs {
                return fail(format!(
                    "obs_mean and obs_var must have shape ({},), the network's inputs; got ({},)",
                    layers[0].inputs,
                    n.len()
                ));
            }
        }
        Ok(Mlp {
            layers,
            normalisation,
        })
    }

    pub fn layers(&self) -> &[Dense] {
        &self.layers
    }

    pub fn input_dim(&self) -> usize {
        self.layers[0].inputs
    }

    pub fn output_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs
    }

    /// Outputs (`rows * output_dim`) of the rows of `inputs` (`rows * input_dim`,
    /// all finite).
    pub fn forward(&self, inputs: &[f32], out: &mut [f32]) -> Result<()> {
        let width = self.input_dim();
        let rows = super::features::check_rows(inputs, width)?;
        self.run(rows, out, |row, dest| {
            dest.copy_from_slice(&inputs[row * width..(row + 1) * width])
        })
    }

    /// Outputs of `rows` rows into `out`, each input row written by
    /// `fill(row, dest)` (`input_dim` entries); large batches are shared among
    /// rayon's threads in blocks (the result does not depend on it).
    pub(crate) fn run<F>(&self, rows: usize, out: &mut [f32], fill: F) -> Result<()>
    where
        F: Fn(usize, &mut [f32]) + Sync,
    {
        let width = self.output_dim();
        if out.len() != rows * width {
            return Err(CoreError::Policy(format!(
                "{rows} rows give {} outputs, the output has room for {}",
                rows * width,
                out.len()
            )));
        }
        if rows <= BLOCK_ROWS {
            self.block(0, out, &fill);
        } else {
            out.par_chunks_mut(BLOCK_ROWS * width)
                .enumerate()
                .for_each(|(b, chunk)| self.block(b * BLOCK_ROWS, chunk, &fill));
        }
        Ok(())
    }

    /// Rows `first..` of the batch, as many as `out` holds.
    fn block<F>(&self, first: usize, out: &mut [f32], fill: &F)
    where
        F: Fn(usize, &mut [f32]),
    {
        let width = self.output_dim();
        let rows = out.len() / width;
        let (inputs, stride) = (self.input_dim(), padded(self.input_dim()));
        let widest = self.layers.iter().map(|l| padded(l.outputs)).max();
        let size = rows * stride.max(widest.unwrap_or(0));
        SCRATCH.with_borrow_mut(|(x, y, gathered)| {
            // (reused between calls: every entry a layer reads is written first)
            for buffer in [&mut *x, &mut *y] {
                if buffer.len() < size {
                    buffer.resize(size, 0.0);
                }
            }
            for (r, row) in x[..rows * stride].chunks_exact_mut(stride).enumerate() {
                let (row, padding) = row.split_at_mut(inputs);
                fill(first + r, row);
                if let Some(n) = &self.normalisation {
                    n.apply(row);
                }
                padding.fill(0.0);
            }
            for layer in &self.layers {
                layer.apply(x, rows, y, gathered);
                std::mem::swap(x, y);
            }
            let stride = padded(width);
            for (o, row) in out.chunks_exact_mut(width).zip(x.chunks_exact(stride)) {
                for (v, &a) in o.iter_mut().zip(row) {
                    *v = a.clamp(-1.0, 1.0);
                }
            }
        });
    }
}

thread_local! {
    /// The rows of a layer's input and output and the kernel's gathered inputs,
    /// kept between the calls of a thread.
    static SCRATCH: std::cell::RefCell<(Vec<f32>, Vec<f32>, Vec<Lanes>)> = const {
        std::cell::RefCell::new((Vec::new(), Vec::new(), Vec::new()))
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learned::synthetic::values;

    fn network(sizes: &[usize], activations: &[&str], normalise: bool) -> Mlp {
        let layers = sizes
            .windows(2)
            .zip(activations)
            .enumerate()
            .map(|(k, (pair, act))| {
                let (i, o) = (pair[0], pair[1]);
                let w = values(o * i, 10 + k as u64, 1.5 / (i as f32).sqrt());
                let b = values(o, 20 + k as u64, 0.3);
                Dense::new(k, &w, &[o, i], &b, &[o], act).unwrap()
            })
            .collect();
        let norm = normalise.then(|| {
            let mean = values(sizes[0], 1, 0.5);
            let var: Vec<f32> = values(sizes[0], 2, 1.0).iter().map(|v| v.abs()).collect();
            Normalisation::new(&mean, &var, 1e-8, 5.0).unwrap()
        });
        Mlp::new(layers, norm).unwrap()
    }

    /// The network in float64, written out plainly.
    fn reference(sizes: &[usize], activations: &[&str], normalise: bool, x: &[f32]) -> Vec<f64> {
        let mut v: Vec<f64> = x.iter().map(|&a| f64::from(a)).collect();
        if normalise {
            let mean = values(sizes[0], 1, 0.5);
            let var = values(sizes[0], 2, 1.0);
            for (i, a) in v.iter_mut().enumerate() {
                let s = 1.0 / (f64::from(var[i].abs()) + 1e-8).sqrt();
                *a = ((*a - f64::from(mean[i])) * s).clamp(-5.0, 5.0);
            }
        }
        for (k, (pair, act)) in sizes.windows(2).zip(activations).enumerate() {
            let (i, o) = (pair[0], pair[1]);
            let w = values(o * i, 10 + k as u64, 1.5 / (i as f32).sqrt());
            let b = values(o, 20 + k as u64, 0.3);
            v = (0..o)
                .map(|r| {
                    let s: f64 = (0..i).map(|c| f64::from(w[r * i + c]) * v[c]).sum();
                    let z = s + f64::from(b[r]);
                    match *act {
                        "tanh" => z.tanh(),
                        "relu" => z.max(0.0),
                        _ => z,
                    }
                })
                .collect();
        }
        v.iter().map(|a| a.clamp(-1.0, 1.0)).collect()
    }

    const SIZES: [usize; 4] = [37, 19, 12, 3];
    const ACTS: [&str; 3] = ["tanh", "relu", "identity"];

    fn batch(rows: usize) -> Vec<f32> {
        values(rows * SIZES[0], 99, 2.0)
    }

    #[test]
    fn the_forward_pass_matches_a_float64_reference() {
        for normalise in [false, true] {
            let net = network(&SIZES, &ACTS, normalise);
            let x = batch(20);
            let mut out = vec![0.0; 20 * 3];
            net.forward(&x, &mut out).unwrap();
            for (r, row) in out.chunks_exact(3).enumerate() {
                let want = reference(&SIZES, &ACTS, normalise, &x[r * 37..(r + 1) * 37]);
                for (a, b) in row.iter().zip(&want) {
                    assert!(
                        (f64::from(*a) - b).abs() < 2e-6,
                        "row {r}: {row:?} vs {want:?}"
                    );
                }
            }
            assert!(out.iter().any(|v| v.abs() < 1.0), "not all saturated");
        }
    }

    #[test]
    fn a_row_gives_the_same_bits_in_any_batch_size_and_order() {
        let net = network(&SIZES, &ACTS, true);
        let rows = 200;
        let x = batch(rows);
        let alone: Vec<Vec<f32>> = (0..rows)
            .map(|r| {
                let mut o = vec![0.0; 3];
                net.forward(&x[r * 37..(r + 1) * 37], &mut o).unwrap();
                o
            })
            .collect();
        // sizes across the threads' blocks of 64 rows, the rows reversed and
        // shifted so that each lands at another place in its block
        for size in [1, 2, 3, 5, 37, 63, 64, 65, 130, 200] {
            let order: Vec<usize> = (0..size).map(|k| (size - 1 - k + 17) % rows).collect();
            let flat: Vec<f32> = order
                .iter()
                .flat_map(|&r| x[r * 37..(r + 1) * 37].iter().copied())
                .collect();
            let mut out = vec![0.0; size * 3];
            net.forward(&flat, &mut out).unwrap();
            for (row, &r) in out.chunks_exact(3).zip(&order) {
                let bits: Vec<u32> = row.iter().map(|v| v.to_bits()).collect();
                let want: Vec<u32> = alone[r].iter().map(|v| v.to_bits()).collect();
                assert_eq!(bits, want, "row {r} in a batch of {size}");
            }
        }
    }

    #[test]
    fn the_sum_order_is_the_documented_one() {
        // one output over 11 inputs: lanes 0..8, then 8..11 added to lanes 0..3
        let w: Vec<f32> = (0..11).map(|i| 1.0 + i as f32 * 1e-3).collect();
        let x: Vec<f32> = (0..11)
            .map(|i| if i % 3 == 0 { 1e7 } else { 0.1 + i as f32 })
            .collect();
        let layer = Dense::new(0, &w, &[1, 11], &[0.25], &[1], "identity").unwrap();
        let mut lanes = [0.0f32; 8];
        for i in 0..11 {
            lanes[i % 8] += w[i] * x[i];
        }
        let l = lanes;
        let want = (((l[0] + l[1]) + (l[2] + l[3])) + ((l[4] + l[5]) + (l[6] + l[7]))) + 0.25;
        let mut padded_x = x.clone();
        padded_x.resize(16, 0.0);
        let mut y = vec![0.0; 8];
        layer.apply(&padded_x, 1, &mut y, &mut Vec::new());
        assert_eq!(y[0].to_bits(), want.to_bits());
        assert!(y[1..].iter().all(|&v| v == 0.0));
    }

    /// The documented order, written out plainly one row and one output at a time: the
    /// reference every kernel schedule must match bit for bit.
    fn scalar_layer(w: &[f32], b: &[f32], act: &str, inputs: usize, x: &[f32]) -> Vec<f32> {
        w.chunks_exact(inputs)
            .zip(b)
            .map(|(w, &b)| {
                let mut l = [0.0f32; LANES];
                for (i, (&w, &x)) in w.iter().zip(x).enumerate() {
                    l[i % LANES] += w * x;
                }
                let sum = ((l[0] + l[1]) + (l[2] + l[3])) + ((l[4] + l[5]) + (l[6] + l[7]));
                let v = sum + b;
                match act {
                    "tanh" => libm::tanhf(v),
                    "relu" if v < 0.0 => 0.0,
                    _ => v,
                }
            })
            .collect()
    }

    /// Inputs of many magnitudes (so that another order of a sum would change its bits).
    fn wide_values(n: usize, seed: u64) -> Vec<f32> {
        let unit = values(n, seed, 1.0);
        let scale = values(n, seed + 1, 1.0);
        unit.iter()
            .zip(&scale)
            .map(|(u, s)| u * 10f32.powi((s * 4.0).round() as i32))
            .collect()
    }

    #[test]
    fn every_schedule_gives_the_bits_of_the_plain_scalar_order() {
        // the AVX path (through apply, where the CPU has it) and the portable one, row
        // counts around the row group, outputs odd and even, inputs around whole lanes
        for (inputs, outputs) in [
            (601, 128),
            (37, 19),
            (8, 3),
            (128, 3),
            (5, 8),
            (16, 17),
            (1, 1),
        ] {
            for act in ["tanh", "relu", "identity"] {
                let w = wide_values(outputs * inputs, 5);
                let b = values(outputs, 6, 0.5);
                let layer = Dense::new(0, &w, &[outputs, inputs], &b, &[outputs], act).unwrap();
                let (xs, ys) = (padded(inputs), padded(outputs));
                // every path: the groups of 12, 8, 6, 4 and each smaller one after them
                for rows in [
                    1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 13, 16, 18, 19, 22, 23, 24, 30,
                ] {
                    let mut x = values(rows * xs, 7 + rows as u64, 2.0);
                    x.iter_mut().step_by(3).for_each(|v| *v *= 1e4);
                    for row in x.chunks_exact_mut(xs) {
                        row[inputs..].fill(0.0);
                    }
                    let run = |f: &dyn Fn(&mut [f32])| {
                        let mut y = vec![f32::NAN; rows * ys];
                        f(&mut y);
                        y.iter().map(|v| v.to_bits()).collect::<Vec<u32>>()
                    };
                    let fast = run(&|y| layer.apply(&x, rows, y, &mut Vec::new()));
                    let portable = run(&|y| layer.apply_in::<false>(&x, rows, y, &mut Vec::new()));
                    assert_eq!(fast, portable, "{inputs} -> {outputs} {act}, {rows} rows");
                    for (r, got) in fast.chunks_exact(ys).enumerate() {
                        let want = scalar_layer(&w, &b, act, inputs, &x[r * xs..]);
                        let want: Vec<u32> = want.iter().map(|v| v.to_bits()).collect();
                        assert_eq!(got[..outputs], want, "{inputs} -> {outputs} {act}, row {r}");
                        assert!(got[outputs..].iter().all(|&v| v == 0), "zero padding");
                    }
                }
            }
        }
    }

    #[test]
    fn a_network_of_the_shipped_size_gives_the_scalar_bits_in_any_batch() {
        let sizes = [601, 128, 128, 3];
        let acts = ["tanh", "tanh", "identity"];
        let params: Vec<(Vec<f32>, Vec<f32>)> = sizes
            .windows(2)
            .enumerate()
            .map(|(k, p)| {
                let w = values(p[0] * p[1], 40 + k as u64, 2.0 / (p[0] as f32).sqrt());
                (w, values(p[1], 50 + k as u64, 0.3))
            })
            .collect();
        let layers = params
            .iter()
            .zip(sizes.windows(2))
            .zip(acts)
            .enumerate()
            .map(|(k, (((w, b), p), a))| Dense::new(k, w, &[p[1], p[0]], b, &[p[1]], a).unwrap())
            .collect();
        let net = Mlp::new(layers, None).unwrap();
        let rows = 150;
        let x = wide_values(rows * sizes[0], 9);
        let want: Vec<u32> = x
            .chunks_exact(sizes[0])
            .flat_map(|row| {
                let mut v = row.to_vec();
                for (((w, b), p), a) in params.iter().zip(sizes.windows(2)).zip(acts) {
                    v = scalar_layer(w, b, a, p[0], &v);
                }
                v.into_iter().map(|a| a.clamp(-1.0, 1.0).to_bits())
            })
            .collect();
        assert!(
            want.iter().any(|&v| f32::from_bits(v).abs() < 0.99),
            "not all saturated"
        );
        for size in [1, 2, 3, 4, 5, 6, 37, 63, 64, 65, 150] {
            let mut out = vec![0.0; size * 3];
            net.forward(&x[..size * sizes[0]], &mut out).unwrap();
            let got: Vec<u32> = out.iter().map(|v| v.to_bits()).collect();
            assert_eq!(got, want[..size * 3], "a batch of {size}");
        }
    }

    #[test]
    fn bad_layers_are_refused_naming_the_layer_and_the_rule() {
        let w = vec![0.5; 6];
        let cases: Vec<(Result<Dense>, &str)> = vec![
            (
                Dense::new(0, &w, &[2, 3], &[0.0; 7], &[7], "tanh"),
                "layer 0: weight (2, 3) and bias (7,) do not fit",
            ),
            (
                Dense::new(1, &w, &[6], &[0.0; 6], &[6], "tanh"),
                "layer 1: weight (6,) and bias (6,)",
            ),
            (
                Dense::new(2, &w, &[2, 3], &[0.0; 2], &[2], "sigmoid"),
                "layer 2: activation 'sigmoid'; allowed: identity, tanh, relu",
            ),
            (
                Dense::new(
                    0,
                    &[0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0],
                    &[2, 3],
                    &[0.0; 2],
                    &[2],
                    "tanh",
                ),
                "layer 0: weight entry (0, 1) is NaN",
            ),
            (
                Dense::new(0, &w, &[2, 3], &[0.0, 2e6], &[2], "tanh"),
                "layer 0: bias entry 1 is 2000000",
            ),
            (
                Dense::new(0, &[], &[0, 3], &[], &[0], "tanh"),
                "weight (0, 3); each side must be 1 to 4096",
            ),
        ];
        for (result, words) in cases {
            let message = result.unwrap_err().to_string();
            assert!(message.contains(words), "{message}");
        }
        let a = Dense::new(0, &w, &[2, 3], &[0.0; 2], &[2], "tanh").unwrap();
        let b = Dense::new(1, &w, &[3, 2], &[0.0; 3], &[3], "tanh").unwrap();
        let message = Mlp::new(vec![a.clone(), a.clone()], None)
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("layer 1 takes 3 inputs, layer 0 gives 2"),
            "{message}"
        );
        let message = Mlp::new(vec![], None).unwrap_err().to_string();
        assert!(message.contains("1 to 64 layers"), "{message}");
        let norm = Normalisation::new(&[0.0; 2], &[1.0; 2], 1e-8, 10.0).unwrap();
        let message = Mlp::new(vec![a.clone(), b], Some(norm))
            .unwrap_err()
            .to_string();
        assert!(message.contains("must have shape (3,)"), "{message}");
    }

    #[test]
    fn bad_normalisations_are_refused() {
        let cases = [
            (
                Normalisation::new(&[f32::NAN], &[1.0], 1e-8, 10.0),
                "obs_mean entry 0 is NaN",
            ),
            (
                Normalisation::new(&[0.0], &[-1.0], 1e-8, 10.0),
                "obs_var entry 0 is -1",
            ),
            (
                Normalisation::new(&[0.0], &[f32::INFINITY], 1e-8, 10.0),
                "obs_var entry 0 is inf",
            ),
            (
                Normalisation::new(&[0.0], &[1.0], 1e-8, f64::NAN),
                "obs_clip NaN",
            ),
            (Normalisation::new(&[0.0], &[1.0], 1e-8, 0.0), "obs_clip 0"),
            (Normalisation::new(&[0.0], &[0.0], 0.0, 10.0), "scale"),
            (
                Normalisation::new(&[0.0], &[1.0], -1.0, 10.0),
                "obs_epsilon -1",
            ),
            (
                Normalisation::new(&[0.0, 1.0], &[1.0], 1e-8, 10.0),
                "same shape",
            ),
        ];
        for (result, words) in cases {
            let message = result.unwrap_err().to_string();
            assert!(message.contains(words), "{message}");
        }
    }
}
