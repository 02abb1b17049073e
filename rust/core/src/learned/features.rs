//! Egocentric features of an observation: what an agent's own observation says
//! in its own frame (`coopsearch_env.learned.egocentric_features` documents
//! them for users). Float32 arithmetic in a fixed order, with the pure-Rust
//! `libm` for the transcendental functions, so a row's features depend on that
//! row alone, bit for bit, on any machine.
//!
//! | part | length | content |
//! |---|---|---|
//! | `map_mean` | `BINS` | mean `eta` of the own map's cells in each bin |
//! | `map_mass` | `BINS` | sum of `eta` in each bin over the mean number of cells per bin |
//! | `walls` | `RAY_ANGLES.len()` | distance to the area's walls along each ray over `RAY_SCALE_M`, in `[0, 1]` |
//! | `neighbors` | `4 K` | per slot: forward and left offset (units of `R`, as observed), cosine and sine of the heading relative to the agent's; 0 for empty slots |
//! | `targets` | `2 m` | per known target: forward and left offset over `TARGET_SCALE_M`, in `[-3, 3]`; 0 for unknown ones |
//! | `prior_mass` | `BINS` | only when the observation ends with the `prior` part: the sum of `eta` times the prior over each bin's cells, times `BINS` (equal to `map_mass` under a flat prior) |
//!
//! The observation's optional `rays` part (already in the agent's frame and in
//! `[0, 1]`) is left to the network as it is.
//!
//! A bin is a sector of `2 pi / SECTORS` around the heading, counted
//! anticlockwise from straight behind, times a ring: nearer than
//! `RINGS_M[0]`, then each next ring edge, then beyond the last; bin index
//! `ring * SECTORS + sector`.

use rayon::prelude::*;

use crate::config::Config;
use crate::error::{CoreError, Result};
use crate::observation::{NEIGHBOR_LEN, POSE_LEN, TARGET_LEN};

/// Angular sectors around the heading.
pub const SECTORS: usize = 8;
/// Ring edges, metres from the agent.
pub const RINGS_M: [f64; 2] = [15.0, 40.0];
/// Map bins: the sectors times the rings and the space beyond the last.
pub const BINS: usize = SECTORS * (RINGS_M.len() + 1);
/// Directions of the wall distances, radians from the heading (anticlockwise):
/// 0, +-30, +-60, +-90 and 180 degrees, rounded to 4 decimals as the actors
/// were trained with (not `FRAC_PI_6` and its kin: that would move the rays).
#[allow(clippy::approx_constant)]
pub const RAY_ANGLES: [f64; 8] = [
    0.0, 0.5236, -0.5236, 1.0472, -1.0472, 1.5708, -1.5708, 3.1416,
];
/// Scale of the wall distances, metres (a distance beyond it gives 1).
pub const RAY_SCALE_M: f64 = 50.0;
/// Scale of the target offsets, metres.
pub const TARGET_SCALE_M: f64 = 50.0;
/// Bound of the scaled target offsets.
const TARGET_CLIP: f32 = 3.0;
/// A ray component smaller than this in magnitude never meets that axis' walls.
const RAY_EPS: f32 = 1e-6;
/// Features per neighbour slot and per target.
const NEIGHBOR_FEATURES: usize = 4;
const TARGET_FEATURES: usize = 2;

/// Largest area side, metres, and largest grid, slot and target counts a layout may have.
const MAX_SIDE_M: f64 = 1e6;
const MAX_CELLS: usize = 1 << 16;
const MAX_SLOTS: usize = 256;
/// Rows a thread takes at a time; smaller batches run on the calling thread.
const BLOCK_ROWS: usize = 64;

/// What decoding an observation needs: the area `width x height` (metres), the
/// grid `nx x ny`, the neighbour slots `k`, the targets `m`, and the optional
/// parts after `time_left`: `rays` range readings and the `prior` map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureLayout {
    width: f64,
    height: f64,
    nx: usize,
    ny: usize,
    k: usize,
    m: usize,
    rays: usize,
    prior: bool,
}

impl FeatureLayout {
    /// A checked layout: sides finite in `(0, 1e6]` m, `nx, ny >= 1` with at
    /// most 65,536 cells, `k` and `m` at most 256.
    pub fn new(width: f64, height: f64, nx: usize, ny: usize, k: usize, m: usize) -> Result<Self> {
        for (name, side) in [("width", width), ("height", height)] {
            if !(side.is_finite() && side > 0.0 && side <= MAX_SIDE_M) {
                return Err(CoreError::Policy(format!(
                    "feature layout {name} {side}; allowed: finite, in (0, {MAX_SIDE_M}] m"
                )));
            }
        }
        if nx == 0 || ny == 0 || nx.checked_mul(ny).is_none_or(|c| c > MAX_CELLS) {
            return Err(CoreError::Policy(format!(
                "feature layout grid ({nx}, {ny}); allowed: nx, ny >= 1, at most {MAX_CELLS} cells"
            )));
        }
        for (name, count) in [("k (neighbour slots)", k), ("m (targets)", m)] {
            if count > MAX_SLOTS {
                return Err(CoreError::Policy(format!(
                    "feature layout {name} {count}; allowed: 0 to {MAX_SLOTS}"
                )));
            }
        }
        Ok(FeatureLayout {
            width,
            height,
            nx,
            ny,
            k,
            m,
            rays: 0,
            prior: false,
        })
    }

    /// The layout of the observations of `config`'s env, optional parts included.
    pub fn of_config(config: &Config) -> Result<Self> {
        FeatureLayout::new(
            config.width,
            config.height,
            config.grid[0],
            config.grid[1],
            config.obs_neighbors,
            config.n_targets,
        )?
        .with_tail(config.obs_rays, config.obs_prior)
    }

    /// The layout of observations that end with `rays` range readings (at most
    /// 256) and, with `prior`, the prior map.
    pub fn with_tail(self, rays: usize, prior: bool) -> Result<Self> {
        if rays > MAX_SLOTS {
            return Err(CoreError::Policy(format!(
                "feature layout rays {rays}; allowed: 0 to {MAX_SLOTS}"
            )));
        }
        Ok(FeatureLayout {
            rays,
            prior,
            ..self
        })
    }

    pub fn cells(&self) -> usize {
        self.nx * self.ny
    }

    /// Where the `prior` part starts (the observation's end without it).
    fn prior_start(&self) -> usize {
        POSE_LEN + self.cells() + NEIGHBOR_LEN * self.k + TARGET_LEN * self.m + 1 + self.rays
    }

    /// Entries of the observation this layout decodes (SPEC section 7).
    pub fn obs_dim(&self) -> usize {
        self.prior_start() + if self.prior { self.cells() } else { 0 }
    }

    /// Entries of the features of one observation.
    pub fn extra_dim(&self) -> usize {
        let prior = if self.prior { BINS } else { 0 };
        2 * BINS + RAY_ANGLES.len() + NEIGHBOR_FEATURES * self.k + TARGET_FEATURES * self.m + prior
    }
}

/// The features of one layout, with its cell centres and ray directions made once.
#[derive(Debug, Clone)]
pub struct Egocentric {
    layout: FeatureLayout,
    width: f32,
    height: f32,
    /// Cell centres (m), row-major from the bottom-left cell, as the map.
    cell_x: Vec<f32>,
    cell_y: Vec<f32>,
    ray_cos: [f32; RAY_ANGLES.len()],
    ray_sin: [f32; RAY_ANGLES.len()],
    /// Squared ring edges, m^2.
    ring2: [f32; RINGS_M.len()],
}

impl Egocentric {
    pub fn new(layout: FeatureLayout) -> Self {
        let FeatureLayout {
            width,
            height,
            nx,
            ny,
            ..
        } = layout;
        // centres in float64, then rounded once (as the documented formula)
        let (dx, dy) = (width / nx as f64, height / ny as f64);
        let cell_x = (0..ny)
            .flat_map(|_| (0..nx).map(move |i| ((i as f64 + 0.5) * dx) as f32))
            .collect();
        let cell_y = (0..ny)
            .flat_map(|j| std::iter::repeat_n(((j as f64 + 0.5) * dy) as f32, nx))
            .collect();
        Egocentric {
            layout,
            width: width as f32,
            height: height as f32,
            cell_x,
            cell_y,
            ray_cos: RAY_ANGLES.map(|a| libm::cos(a) as f32),
            ray_sin: RAY_ANGLES.map(|a| libm::sin(a) as f32),
            ring2: RINGS_M.map(|r| (r * r) as f32),
        }
    }

    pub fn layout(&self) -> &FeatureLayout {
        &self.layout
    }

    /// The features (`extra_dim` entries) of one observation (`obs_dim` entries).
    ///
    /// # Panics
    /// If the slices have other lengths (callers check them: [`Egocentric::rows`]).
    pub fn row(&self, obs: &[f32], out: &mut [f32]) {
        let cells = self.layout.cells();
        assert_eq!(obs.len(), self.layout.obs_dim());
        assert_eq!(out.len(), self.layout.extra_dim());
        let (px, py) = (obs[0] * self.width, obs[1] * self.height);
        let (c, s) = (obs[2], obs[3]);
        let eta = &obs[POSE_LEN..POSE_LEN + cells];
        let (map, rest) = out.split_at_mut(2 * BINS);
        let (walls, rest) = rest.split_at_mut(RAY_ANGLES.len());
        let (neighbors, rest) = rest.split_at_mut(NEIGHBOR_FEATURES * self.layout.k);
        let (targets, prior_mass) = rest.split_at_mut(TARGET_FEATURES * self.layout.m);
        let prior = self.layout.prior.then(|| {
            let start = self.layout.prior_start();
            &obs[start..start + cells]
        });
        self.map_bins(px, py, c, s, eta, prior, map, prior_mass);
        self.walls(px, py, c, s, walls);
        let slots = &obs[POSE_LEN + cells..POSE_LEN + cells + NEIGHBOR_LEN * self.layout.k];
        for (slot, f) in slots
            .chunks_exact(NEIGHBOR_LEN)
            .zip(neighbors.chunks_exact_mut(NEIGHBOR_FEATURES))
        {
            let (present, dx, dy, hc, hs) = (slot[0], slot[1], slot[2], slot[3], slot[4]);
            f[0] = (dx * c + dy * s) * present;
            f[1] = (dy * c - dx * s) * present;
            f[2] = (hc * c + hs * s) * present;
            f[3] = (hs * c - hc * s) * present;
        }
        let start = POSE_LEN + cells + NEIGHBOR_LEN * self.layout.k;
        let known = &obs[start..start + TARGET_LEN * self.layout.m];
        let scale = TARGET_SCALE_M as f32;
        for (target, f) in known
            .chunks_exact(TARGET_LEN)
            .zip(targets.chunks_exact_mut(TARGET_FEATURES))
        {
            let (dx, dy) = (target[1] * self.width, target[2] * self.height);
            f[0] = ((dx * c + dy * s) / scale).clamp(-TARGET_CLIP, TARGET_CLIP) * target[0];
            f[1] = ((dy * c - dx * s) / scale).clamp(-TARGET_CLIP, TARGET_CLIP) * target[0];
        }
    }

    /// The bins of cells `first..first + out.len()` (those of [`bin_of`]),
    /// eight at a time in AVX2 where the CPU has it.
    fn bins(&self, px: f32, py: f32, c: f32, s: f32, first: usize, out: &mut [u8]) {
        let last = first + out.len();
        let (xs, ys) = (&self.cell_x[first..last], &self.cell_y[first..last]);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX and AVX2, checked just above.
            unsafe { avx2::bins([px, py, c, s], xs, ys, &self.ring2, out) };
            return;
        }
        for ((b, &x), &y) in out.iter_mut().zip(xs).zip(ys) {
            *b = bin_of(px, py, c, s, x, y, &self.ring2) as u8;
        }
    }

    /// Mean and mass of `eta` per bin into `out`, and with a `prior` `BINS` times the sum of
    /// `eta` times the prior per bin into `prior_out`; each cell binned once, the sums in
    /// float64, cell by cell in the map's order.
    #[allow(clippy::too_many_arguments)]
    fn map_bins(
        &self,
        px: f32,
        py: f32,
        c: f32,
        s: f32,
        eta: &[f32],
        prior: Option<&[f32]>,
        out: &mut [f32],
        prior_out: &mut [f32],
    ) {
        let mut sums = [0.0f64; BIN_SLOTS];
        let mut counts = [0u32; BIN_SLOTS];
        let mut weighted = [0.0f64; BIN_SLOTS];
        let cells = self.layout.cells();
        let mut bins = [0u8; BIN_CHUNK];
        for first in (0..cells).step_by(BIN_CHUNK) {
            let bins = &mut bins[..BIN_CHUNK.min(cells - first)];
            self.bins(px, py, c, s, first, bins);
            let eta = &eta[first..first + bins.len()];
            // (without a prior, `eta` stands in for it, never read)
            let p = prior.map_or(eta, |p| &p[first..first + bins.len()]);
            for ((&bin, &e), &p) in bins.iter().zip(eta).zip(p) {
                // (a bin is below BINS: the mask changes none, it only spares a bound check)
                let (bin, e) = (usize::from(bin) % BIN_SLOTS, f64::from(e));
                sums[bin] += e;
                counts[bin] += 1;
                if prior.is_some() {
                    weighted[bin] += e * f64::from(p);
                }
            }
        }
        let per_bin = BINS as f64 / self.layout.cells() as f64;
        let (mean, mass) = out.split_at_mut(BINS);
        for b in 0..BINS {
            mean[b] = (sums[b] / f64::from(counts[b].max(1))) as f32;
            mass[b] = (sums[b] * per_bin) as f32;
        }
        if prior.is_some() {
            for (f, sum) in prior_out.iter_mut().zip(weighted) {
                *f = (sum * BINS as f64) as f32;
            }
        }
    }

    /// Distance to the walls of `[0, W] x [0, H]` along each ray, over the scale, in `[0, 1]`.
    fn walls(&self, px: f32, py: f32, c: f32, s: f32, out: &mut [f32]) {
        let scale = RAY_SCALE_M as f32;
        for ((f, &ca), &sa) in out.iter_mut().zip(&self.ray_cos).zip(&self.ray_sin) {
            let (rx, ry) = (c * ca - s * sa, s * ca + c * sa);
            let along = |r: f32, p: f32, side: f32| {
                if r > RAY_EPS {
                    (side - p) / r
                } else if r < -RAY_EPS {
                    -p / r
                } else {
                    f32::INFINITY
                }
            };
            let t = along(rx, px, self.width).min(along(ry, py, self.height));
            *f = (t / scale).clamp(0.0, 1.0);
        }
    }

    /// The features of `rows = obs.len() / obs_dim` observations, row after
    /// row, into `out` (`rows * extra_dim`); large batches are shared among
    /// rayon's threads (the result does not depend on it).
    pub fn rows(&self, obs: &[f32], out: &mut [f32]) -> Result<()> {
        let (width, extra) = (self.layout.obs_dim(), self.layout.extra_dim());
        let rows = check_rows(obs, width)?;
        if out.len() != rows * extra {
            return Err(CoreError::Policy(format!(
                "the features of {rows} observations take {} entries, the output has {}",
                rows * extra,
                out.len()
            )));
        }
        let block = |(obs, out): (&[f32], &mut [f32])| {
            for (o, f) in obs.chunks_exact(width).zip(out.chunks_exact_mut(extra)) {
                self.row(o, f);
            }
        };
        if rows <= BLOCK_ROWS {
            block((obs, out));
        } else {
            obs.par_chunks(BLOCK_ROWS * width)
                .zip(out.par_chunks_mut(BLOCK_ROWS * extra))
                .for_each(block);
        }
        Ok(())
    }
}

/// Cells whose bins are found before their values are added up.
const BIN_CHUNK: usize = 64;
/// Room for the sums of every bin: the power of two at or above `BINS`.
const BIN_SLOTS: usize = BINS.next_power_of_two();

/// The bin of the cell centred at `(x, y)` for an agent at `(px, py)` heading
/// `(c, s)`, with the squared ring edges `ring2`.
#[inline]
fn bin_of(px: f32, py: f32, c: f32, s: f32, x: f32, y: f32, ring2: &[f32; RINGS_M.len()]) -> usize {
    let (dx, dy) = (x - px, y - py);
    let mut bin = sector(dx * c + dy * s, dy * c - dx * s);
    let distance2 = dx * dx + dy * dy;
    for &edge2 in ring2 {
        if distance2 > edge2 {
            bin += SECTORS;
        }
    }
    bin
}

/// How far from the sectors' edges an offset must lie (relative to its larger
/// component) for [`sector`] to take it without `atan2`: 2^-8, about 0.2 degrees,
/// several thousand times the float32 rounding errors of the `atan2` path.
const SECTOR_MARGIN: f32 = 1.0 / 256.0;

/// The sector of an offset clearly inside an octant, by `4 (left < 0) + 2 (forward < 0)
/// + (|forward| > |left|)`.
const OCTANTS: [u8; 8] = [5, 4, 6, 7, 2, 3, 1, 0];

/// The sector of the offset `forward`, `left` (the agent's frame): the angle from
/// straight behind, anticlockwise, `atan2f(left, forward) + pi`, in sectors of
/// `2 pi / SECTORS`, rounded down (the last sector takes the angle pi).
///
/// The sectors' edges are the axes and the diagonals of the agent's frame, so an
/// offset clearly inside one (its smaller component more than `SECTOR_MARGIN`
/// times the larger, and short of it by more than that) gets its sector from
/// the signs and the larger component, without `atan2`: that `atan2` path, off
/// by a few float32 roundings, could not leave the sector either. Any other
/// offset (near an edge, zero, not finite, tiny or huge) takes the `atan2` path.
#[inline]
fn sector(forward: f32, left: f32) -> usize {
    const _: () = assert!(SECTORS == 8, "the octants of the frame are the sectors");
    let (af, al) = (forward.abs(), left.abs());
    let (small, large) = if af < al { (af, al) } else { (al, af) };
    let clear = small > large * SECTOR_MARGIN
        && small * (1.0 + SECTOR_MARGIN) < large
        && (1e-20..1e20).contains(&large);
    if clear {
        let index = 4 * usize::from(left < 0.0) + 2 * usize::from(forward < 0.0);
        return usize::from(OCTANTS[index + usize::from(af > al)]);
    }
    sector_by_atan2(forward, left)
}

/// [`bin_of`] eight cells at a time: the same float32 operations on vectors, the
/// octant looked up by a permutation, and each lane that [`sector`] would send
/// through `atan2f` sent there.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{bin_of, OCTANTS, RINGS_M, SECTORS, SECTOR_MARGIN};
    use std::arch::x86_64::*;

    /// `pose`: the agent's `[px, py, c, s]`; `xs`, `ys`: the cells' centres; one bin
    /// of each into `out`.
    #[target_feature(enable = "avx,avx2")]
    pub(super) fn bins(pose: [f32; 4], xs: &[f32], ys: &[f32], ring2: &[f32; 2], out: &mut [u8]) {
        const _: () = assert!(RINGS_M.len() == 2 && SECTORS == 8);
        let [px, py, c, s] = pose;
        let (vpx, vpy, vc, vs) = (
            _mm256_set1_ps(px),
            _mm256_set1_ps(py),
            _mm256_set1_ps(c),
            _mm256_set1_ps(s),
        );
        let octants = _mm256_setr_epi32(
            OCTANTS[0].into(),
            OCTANTS[1].into(),
            OCTANTS[2].into(),
            OCTANTS[3].into(),
            OCTANTS[4].into(),
            OCTANTS[5].into(),
            OCTANTS[6].into(),
            OCTANTS[7].into(),
        );
        let zero = _mm256_setzero_ps();
        let abs = |v: __m256| _mm256_andnot_ps(_mm256_set1_ps(-0.0), v);
        let bit = |mask: __m256, value: i32| {
            _mm256_and_si256(_mm256_castps_si256(mask), _mm256_set1_epi32(value))
        };
        let n = out.len() / 8 * 8;
        for ((out, xs), ys) in out[..n]
            .chunks_exact_mut(8)
            .zip(xs.chunks_exact(8))
            .zip(ys.chunks_exact(8))
        {
            // SAFETY: each chunk holds the 8 float32 an unaligned 256-bit load reads.
            let (x, y) = unsafe { (_mm256_loadu_ps(xs.as_ptr()), _mm256_loadu_ps(ys.as_ptr())) };
            let (dx, dy) = (_mm256_sub_ps(x, vpx), _mm256_sub_ps(y, vpy));
            let forward = _mm256_add_ps(_mm256_mul_ps(dx, vc), _mm256_mul_ps(dy, vs));
            let left = _mm256_sub_ps(_mm256_mul_ps(dy, vc), _mm256_mul_ps(dx, vs));
            let distance2 = _mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy));
            // sector's test, lane by lane
            let (af, al) = (abs(forward), abs(left));
            let below = _mm256_cmp_ps::<_CMP_LT_OQ>(af, al);
            let small = _mm256_blendv_ps(al, af, below);
            let large = _mm256_blendv_ps(af, al, below);
            let margin = _mm256_set1_ps(SECTOR_MARGIN);
            let clear = _mm256_and_ps(
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GT_OQ>(small, _mm256_mul_ps(large, margin)),
                    _mm256_cmp_ps::<_CMP_LT_OQ>(
                        _mm256_mul_ps(small, _mm256_set1_ps(1.0 + SECTOR_MARGIN)),
                        large,
                    ),
                ),
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(large, _mm256_set1_ps(1e-20)),
                    _mm256_cmp_ps::<_CMP_LT_OQ>(large, _mm256_set1_ps(1e20)),
                ),
            );
            let index = _mm256_or_si256(
                _mm256_or_si256(
                    bit(_mm256_cmp_ps::<_CMP_LT_OQ>(left, zero), 4),
                    bit(_mm256_cmp_ps::<_CMP_LT_OQ>(forward, zero), 2),
                ),
                bit(_mm256_cmp_ps::<_CMP_GT_OQ>(af, al), 1),
            );
            let octant = _mm256_permutevar8x32_epi32(octants, index);
            let rings = _mm256_add_epi32(
                bit(
                    _mm256_cmp_ps::<_CMP_GT_OQ>(distance2, _mm256_set1_ps(ring2[0])),
                    8,
                ),
                bit(
                    _mm256_cmp_ps::<_CMP_GT_OQ>(distance2, _mm256_set1_ps(ring2[1])),
                    8,
                ),
            );
            let mut bins = [0i32; 8];
            // SAFETY: `bins` has room for the 8 int32 an unaligned 256-bit store writes.
            unsafe {
                _mm256_storeu_si256(bins.as_mut_ptr().cast(), _mm256_add_epi32(octant, rings))
            };
            // the lanes near a sector's edge (or not finite) as sector takes them
            let mut unclear = !_mm256_movemask_ps(clear) & 0xff;
            while unclear != 0 {
                let lane = unclear.trailing_zeros() as usize;
                bins[lane] = bin_of(px, py, c, s, xs[lane], ys[lane], ring2) as i32;
                unclear &= unclear - 1;
            }
            for (o, &b) in out.iter_mut().zip(&bins) {
                *o = b as u8;
            }
        }
        for ((o, &x), &y) in out[n..].iter_mut().zip(&xs[n..]).zip(&ys[n..]) {
            *o = bin_of(px, py, c, s, x, y, ring2) as u8;
        }
    }
}

/// [`sector`] through `atan2f`: the definition.
fn sector_by_atan2(forward: f32, left: f32) -> usize {
    let to_sector = (SECTORS as f64 / (2.0 * std::f64::consts::PI)) as f32;
    let angle = libm::atan2f(left, forward);
    let position = (angle + std::f32::consts::PI) * to_sector;
    (position as usize).min(SECTORS - 1)
}

/// The rows of a flat batch of observations of `width` entries, all finite.
pub(crate) fn check_rows(obs: &[f32], width: usize) -> Result<usize> {
    if width == 0 || !obs.len().is_multiple_of(width) {
        return Err(CoreError::Policy(format!(
            "observations must have shape (B, {width}); got {} entries",
            obs.len()
        )));
    }
    if !all_finite(obs) {
        let at = obs.iter().position(|v| !v.is_finite()).unwrap_or(0);
        return Err(CoreError::Policy(format!(
            "observation {} entry {} is {}; observations must be finite",
            at / width,
            at % width,
            obs[at]
        )));
    }
    Ok(obs.len() / width)
}

/// Whether every entry is finite: 32 entries a step with no branch on each (the
/// compiler makes it a few vector compares), about 8 times fewer instructions than
/// a search for the first entry that is not.
fn all_finite(values: &[f32]) -> bool {
    let (chunks, rest) = values.as_chunks::<32>();
    chunks
        .iter()
        .all(|c| c.iter().fold(true, |ok, v| ok & v.is_finite()))
        && rest.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_configs_layout_reads_that_configs_observations() {
        for (rays, prior, preset) in [
            (0, false, "default"),
            (16, true, "hotspots"),
            (4, true, "cluttered"),
        ] {
            let config = Config {
                obs_rays: rays,
                obs_prior: prior,
                ..Config::preset(preset).unwrap()
            };
            let layout = FeatureLayout::of_config(&config).unwrap();
            assert_eq!(layout.obs_dim(), crate::observation::obs_dim_of(&config));
            assert_eq!((layout.rays, layout.prior), (rays, prior));
        }
    }

    fn layout() -> FeatureLayout {
        FeatureLayout::new(100.0, 50.0, 20, 10, 5, 8).unwrap()
    }

    /// An observation of the agent at `(x, y)` (m) heading `theta`, map all `eta`.
    fn observation(l: &FeatureLayout, x: f32, y: f32, theta: f32, eta: f32) -> Vec<f32> {
        let mut obs = vec![0.0; l.obs_dim()];
        obs[..4].copy_from_slice(&[x / 100.0, y / 50.0, theta.cos(), theta.sin()]);
        obs[POSE_LEN..POSE_LEN + l.cells()].fill(eta);
        obs
    }

    #[test]
    fn the_default_layout_has_the_documented_sizes() {
        let l = layout();
        assert_eq!((l.obs_dim(), l.extra_dim()), (269, 48 + 8 + 20 + 16));
    }

    #[test]
    fn rays_and_the_prior_extend_the_observation_and_the_prior_adds_its_bins() {
        let l = layout().with_tail(16, true).unwrap();
        assert_eq!((l.obs_dim(), l.extra_dim()), (269 + 16 + 200, 92 + BINS));
        assert!(layout().with_tail(300, false).is_err());
        let features = Egocentric::new(l);
        let mut obs = observation(&l, 50.0, 25.0, 0.3, 0.5);
        let start = l.prior_start();
        // the rays are left to the network: they change no feature
        obs[start - 16..start].fill(0.25);
        obs[start..].fill(1.0 / 200.0);
        let mut flat = vec![0.0; l.extra_dim()];
        features.row(&obs, &mut flat);
        // a flat prior: prior_mass is map_mass
        let (mass, prior_mass) = (&flat[BINS..2 * BINS], &flat[92..]);
        for (a, b) in mass.iter().zip(prior_mass) {
            assert!((a - b).abs() < 1e-6, "{mass:?} {prior_mass:?}");
        }
        // all the prior on the cell at (52.5, 27.5), 2.5 m ahead-left of the agent
        obs[start..].fill(0.0);
        obs[start + 5 * 20 + 10] = 1.0;
        let mut peaked = vec![0.0; l.extra_dim()];
        features.row(&obs, &mut peaked);
        let (c, s) = (0.3f32.cos(), 0.3f32.sin());
        let bin = bin_of(50.0, 25.0, c, s, 52.5, 27.5, &features.ring2);
        assert!(bin < SECTORS, "the inner ring");
        for (b, &v) in peaked[92..].iter().enumerate() {
            let want = if b == bin { 0.5 * BINS as f32 } else { 0.0 };
            assert_eq!(v, want, "bin {b}");
        }
        assert_eq!(flat[..92], peaked[..92]);
    }

    #[test]
    fn the_sector_without_atan2_is_the_sector_by_atan2() {
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut unit = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        let mut checked = 0;
        let mut check = |forward: f32, left: f32| {
            assert_eq!(
                sector(forward, left),
                sector_by_atan2(forward, left),
                "offset ({forward:e}, {left:e})"
            );
            checked += 1;
        };
        // random offsets of all sizes
        for _ in 0..200_000 {
            let scale = 10f32.powi((unit() * 8.0) as i32);
            check(unit() * scale, unit() * scale);
        }
        // at and around the edges: the axes, the diagonals, and the margin on both sides
        for _ in 0..20_000 {
            let large = (unit().abs() + 1e-3) * 10f32.powi((unit() * 6.0) as i32);
            let sign = |v: f32, neg: bool| if neg { -v } else { v };
            let smalls = [
                0.0,
                -0.0,
                large * SECTOR_MARGIN,
                large * SECTOR_MARGIN * (1.0 + f32::EPSILON),
                large * SECTOR_MARGIN * (1.0 - f32::EPSILON),
                large * SECTOR_MARGIN * (1.0 + unit() * 0.01),
                large,
                large / (1.0 + SECTOR_MARGIN),
                large * (1.0 - SECTOR_MARGIN),
                large * (1.0 - unit().abs() * 1e-6),
                large * (1.0 - unit().abs() * 0.01),
            ];
            for small in smalls {
                for (a, b) in [(large, small), (small, large)] {
                    for (na, nb) in [(false, false), (false, true), (true, false), (true, true)] {
                        check(sign(a, na), sign(b, nb));
                    }
                }
            }
        }
        // the offsets of the default grid's cells from agents anywhere, heading anywhere,
        // axis-aligned headings included
        let l = layout();
        let features = Egocentric::new(l);
        for k in 0..2_000 {
            let (px, py) = ((unit() + 1.0) * 50.0, (unit() + 1.0) * 25.0);
            let theta = if k % 4 == 0 {
                (k / 4 % 8) as f32 * std::f32::consts::FRAC_PI_4
            } else {
                unit() * 4.0
            };
            let (c, s) = (theta.cos(), theta.sin());
            for (&x, &y) in features.cell_x.iter().zip(&features.cell_y) {
                let (dx, dy) = (x - px, y - py);
                check(dx * c + dy * s, dy * c - dx * s);
            }
        }
        // every sector is reached
        let all: Vec<usize> = (0..16)
            .map(|k| {
                let a = (k as f32 + 0.5) * std::f32::consts::PI / 8.0;
                sector(a.cos(), a.sin())
            })
            .collect();
        assert_eq!(all, [4, 4, 5, 5, 6, 6, 7, 7, 0, 0, 1, 1, 2, 2, 3, 3]);
        assert!(checked > 1_000_000);
    }

    #[test]
    fn the_bins_eight_at_a_time_are_the_bins_one_at_a_time() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut unit = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        // grids of 1 to 203 cells (whole and partial vectors and chunks)
        for (nx, ny) in [(20, 10), (7, 3), (1, 1), (29, 7), (8, 8), (13, 5)] {
            let l = FeatureLayout::new(150.0, 100.0, nx, ny, 5, 8).unwrap();
            let features = Egocentric::new(l);
            let cells = l.cells();
            for k in 0..400 {
                let (px, py) = ((unit() + 1.0) * 75.0, (unit() + 1.0) * 50.0);
                let theta = unit() * 4.0;
                let (c, s) = match k % 5 {
                    // headings along the axes and diagonals, unit and not, huge and tiny
                    0 => {
                        let d = std::f32::consts::FRAC_1_SQRT_2;
                        (
                            [1.0, 0.0, -1.0, d][k / 5 % 4],
                            [0.0, 1.0, 0.0, d][k / 5 % 4],
                        )
                    }
                    1 => (theta.cos() * 1e30, theta.sin() * 1e30),
                    2 => (theta.cos() * 1e-30, theta.sin() * 1e-30),
                    _ => (theta.cos(), theta.sin()),
                };
                // at a cell's centre now and then
                let (px, py) = if k % 7 == 0 {
                    (features.cell_x[k % cells], features.cell_y[k % cells])
                } else {
                    (px, py)
                };
                let mut fast = vec![0u8; cells];
                features.bins(px, py, c, s, 0, &mut fast);
                for (j, &b) in fast.iter().enumerate() {
                    let (x, y) = (features.cell_x[j], features.cell_y[j]);
                    let want = bin_of(px, py, c, s, x, y, &features.ring2);
                    assert_eq!(
                        usize::from(b),
                        want,
                        "cell {j} of {nx} x {ny}, pose {px} {py} {c} {s}"
                    );
                }
                // and from a chunk's start inside the grid
                if cells > 9 {
                    let mut part = vec![0u8; cells - 9];
                    features.bins(px, py, c, s, 9, &mut part);
                    assert_eq!(part, fast[9..]);
                }
            }
        }
    }

    #[test]
    fn bad_layouts_are_refused_with_the_field() {
        let bad = [
            FeatureLayout::new(f64::NAN, 50.0, 20, 10, 5, 8),
            FeatureLayout::new(100.0, -1.0, 20, 10, 5, 8),
            FeatureLayout::new(100.0, 50.0, 0, 10, 5, 8),
            FeatureLayout::new(100.0, 50.0, 1 << 20, 1 << 20, 5, 8),
            FeatureLayout::new(100.0, 50.0, 20, 10, 1000, 8),
        ];
        let words = [
            "width NaN",
            "height -1",
            "grid (0, 10)",
            "cells",
            "k (neighbour",
        ];
        for (result, word) in bad.into_iter().zip(words) {
            let message = result.unwrap_err().to_string();
            assert!(message.contains(word), "{message}");
        }
    }

    #[test]
    fn a_uniform_map_gives_its_eta_in_every_bin_with_cells() {
        let l = layout();
        let features = Egocentric::new(l);
        let mut out = vec![0.0; l.extra_dim()];
        features.row(&observation(&l, 50.0, 25.0, 0.3, 0.5), &mut out);
        let (mean, mass) = (&out[..BINS], &out[BINS..2 * BINS]);
        // every cell lies in one bin: the masses add up to BINS times the mean eta
        let total: f32 = mass.iter().sum();
        assert!((total - 0.5 * BINS as f32).abs() < 1e-4, "{total}");
        for &m in mean {
            assert!(m == 0.0 || m == 0.5, "{m}");
        }
        // the inner ring (15 m) holds cells in every sector around a central agent
        assert!(mean[..SECTORS].iter().all(|&m| m == 0.5));
    }

    #[test]
    fn walls_are_measured_along_the_rays_in_the_agents_frame() {
        let l = layout();
        let features = Egocentric::new(l);
        let mut out = vec![0.0; l.extra_dim()];
        // at (20, 25) facing +x: 80 m ahead (beyond the scale), 20 m behind,
        // 25 m to the left and right, 25 / cos 30 degrees at +-60 degrees
        features.row(&observation(&l, 20.0, 25.0, 0.0, 0.0), &mut out);
        let walls = &out[2 * BINS..2 * BINS + RAY_ANGLES.len()];
        let metres: Vec<f32> = walls.iter().map(|w| w * 50.0).collect();
        for (got, want) in metres
            .iter()
            .zip([50.0, 50.0, 50.0, 28.87, 28.87, 25.0, 25.0, 20.0])
        {
            assert!((got - want).abs() < 0.01, "{metres:?}");
        }
    }

    #[test]
    fn non_finite_or_misshapen_observations_are_refused() {
        let l = layout();
        let features = Egocentric::new(l);
        let mut obs = observation(&l, 20.0, 25.0, 0.0, 0.0);
        let mut out = vec![0.0; l.extra_dim()];
        assert!(features.rows(&obs[1..], &mut out).is_err());
        obs[7] = f32::NAN;
        let message = features.rows(&obs, &mut out).unwrap_err().to_string();
        assert!(
            message.contains("observation 0 entry 7 is NaN"),
            "{message}"
        );
    }

    #[test]
    fn the_first_entry_that_is_not_finite_is_named_wherever_it_lies() {
        // inside the 32-entry steps of the check and in the entries after them
        let (width, rows) = (37, 5);
        let obs: Vec<f32> = (0..width * rows).map(|i| i as f32 - 50.0).collect();
        assert_eq!(check_rows(&obs, width).unwrap(), rows);
        for at in [0, 31, 32, 100, 159, 160, 170, width * rows - 1] {
            for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                let mut o = obs.clone();
                o[at] = bad;
                if at + 3 < o.len() {
                    o[at + 3] = f32::NAN; // a later one is not named
                }
                let message = check_rows(&o, width).unwrap_err().to_string();
                let want = format!("observation {} entry {} is {bad};", at / width, at % width);
                assert!(message.contains(&want), "{message} / {want}");
            }
        }
        assert!(check_rows(&[f32::MAX, -f32::MAX, f32::MIN_POSITIVE], 3).is_ok());
    }

    #[test]
    fn a_batch_gives_each_row_its_own_features_in_any_order_and_size() {
        let l = layout();
        let features = Egocentric::new(l);
        let rows: Vec<Vec<f32>> = (0..150)
            .map(|r| {
                let mut o = observation(&l, r as f32 * 0.6, 40.0 - r as f32 * 0.2, r as f32, 0.0);
                for (j, v) in o[POSE_LEN..].iter_mut().enumerate() {
                    *v = ((r * 31 + j * 7) % 17) as f32 / 17.0;
                }
                o[2] = (r as f32).cos();
                o[3] = (r as f32).sin();
                o
            })
            .collect();
        let single: Vec<Vec<f32>> = rows
            .iter()
            .map(|o| {
                let mut f = vec![0.0; l.extra_dim()];
                features.row(o, &mut f);
                f
            })
            .collect();
        for size in [1, 5, 37, 64, 65, 150] {
            let order: Vec<usize> = (0..size).rev().collect();
            let flat: Vec<f32> = order.iter().flat_map(|&r| rows[r].clone()).collect();
            let mut out = vec![0.0; size * l.extra_dim()];
            features.rows(&flat, &mut out).unwrap();
            for (f, &r) in out.chunks_exact(l.extra_dim()).zip(&order) {
                let same = f
                    .iter()
                    .zip(&single[r])
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "row {r} in a batch of {size}");
            }
        }
    }
}
