//! `tanh` of eight float32 at once with the bits of `libm::tanhf` (the scalar
//! reference of the learned actors) for every input: the same float32
//! operations, each separately rounded, in the same order, with every branch of
//! `tanhf` and of the `expm1f` it calls evaluated for all lanes and each lane's
//! own branch selected. A lane holding a NaN sends the eight to `libm::tanhf`.
//! The tests compare the two over every one of the 2^32 float32 (run with
//! `--ignored` in release mode) and over a sample of them in every test run.

/// `libm::tanhf` of each entry, with AVX2 eight at a time where the CPU has it.
#[cfg(test)]
pub(crate) fn tanh_lanes(v: &mut [f32; 8]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX and AVX2, checked just above.
        unsafe { *v = avx2::store(avx2::tanh(avx2::load(v))) };
        return;
    }
    v.iter_mut().for_each(|a| *a = libm::tanhf(*a));
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2 {
    use std::arch::x86_64::*;

    // the constants of libm's expm1f.rs, by their bits: ln 2 in two parts, 1 / ln 2 and
    // the two coefficients of its rational approximation
    pub(super) const LN2_HI: f32 = f32::from_bits(0x3f31_7180); // 6.9313812256e-01
    pub(super) const LN2_LO: f32 = f32::from_bits(0x3717_f7d1); // 9.0580006145e-06
    pub(super) const INV_LN2: f32 = f32::from_bits(0x3fb8_aa3b); // 1.4426950216e+00
    pub(super) const Q1: f32 = f32::from_bits(0xbd08_8868); // -3.3333212137e-2
    pub(super) const Q2: f32 = f32::from_bits(0x3acf_3010); // 1.5807170421e-3

    #[inline]
    #[target_feature(enable = "avx,avx2")]
    pub(crate) fn load(v: &[f32; 8]) -> __m256 {
        // SAFETY: `v` holds the 8 float32 an unaligned 256-bit load reads.
        unsafe { _mm256_loadu_ps(v.as_ptr()) }
    }

    #[inline]
    #[target_feature(enable = "avx,avx2")]
    pub(crate) fn store(v: __m256) -> [f32; 8] {
        let mut out = [0.0; 8];
        // SAFETY: `out` has room for the 8 float32 an unaligned 256-bit store writes.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), v) };
        out
    }

    #[inline]
    #[target_feature(enable = "avx,avx2")]
    fn splat(v: f32) -> __m256 {
        _mm256_set1_ps(v)
    }

    #[inline]
    #[target_feature(enable = "avx,avx2")]
    fn int(v: u32) -> __m256i {
        _mm256_set1_epi32(v as i32)
    }

    /// Lanes where `a > b`, as signed 32-bit integers (every bit pattern compared
    /// here is at most `0x7fffffff`, so this is the unsigned comparison of libm).
    #[inline]
    #[target_feature(enable = "avx,avx2")]
    fn above(a: __m256i, b: __m256i) -> __m256 {
        _mm256_castsi256_ps(_mm256_cmpgt_epi32(a, b))
    }

    /// `if mask { yes } else { no }`, lane by lane.
    #[inline]
    #[target_feature(enable = "avx,avx2")]
    fn select(mask: __m256, yes: __m256, no: __m256) -> __m256 {
        _mm256_blendv_ps(no, yes, mask)
    }

    #[inline]
    #[target_feature(enable = "avx,avx2")]
    fn select_i(mask: __m256, yes: __m256i, no: __m256i) -> __m256i {
        let (yes, no) = (_mm256_castsi256_ps(yes), _mm256_castsi256_ps(no));
        _mm256_castps_si256(_mm256_blendv_ps(no, yes, mask))
    }

    /// `2^k` for each integer lane, built as libm builds it: `(0x7f + k) << 23`.
    #[inline]
    #[target_feature(enable = "avx,avx2")]
    fn power_of_two(k: __m256i) -> __m256 {
        _mm256_castsi256_ps(_mm256_slli_epi32(_mm256_add_epi32(int(0x7f), k), 23))
    }

    /// `libm::expm1f` of the lanes of `x` whose magnitude is in `[2^-126, 20]`
    /// (the arguments `tanhf` passes for the inputs [`tanh`] takes in vector);
    /// other lanes are left undefined.
    #[inline]
    #[target_feature(enable = "avx,avx2")]
    fn expm1(x: __m256) -> __m256 {
        let (add, sub, mul, div) = (_mm256_add_ps, _mm256_sub_ps, _mm256_mul_ps, _mm256_div_ps);
        let hx = _mm256_and_si256(_mm256_castps_si256(x), int(0x7fff_ffff));
        let sign = _mm256_castsi256_ps(_mm256_srai_epi32(_mm256_castps_si256(x), 31));
        // (|x| >= 27 ln 2 only returns early for NaN, x < 0 or x > log(FLT_MAX): not here)
        // argument reduction: |x| > 0.5 ln 2, and |x| < 1.5 ln 2 or not
        let reduce = above(hx, int(0x3eb1_7218));
        let near = above(int(0x3F85_1592), hx);
        let near_hi = select(sign, add(x, splat(LN2_HI)), sub(x, splat(LN2_HI)));
        let near_lo = select(sign, splat(-LN2_LO), splat(LN2_LO));
        let near_k = select_i(sign, int(-1i32 as u32), int(1));
        let half = select(sign, splat(-0.5), splat(0.5));
        let far_k = _mm256_cvttps_epi32(add(mul(splat(INV_LN2), x), half));
        let t = _mm256_cvtepi32_ps(far_k);
        let far_hi = sub(x, mul(t, splat(LN2_HI)));
        let far_lo = mul(t, splat(LN2_LO));
        let hi = select(near, near_hi, far_hi);
        let lo = select(near, near_lo, far_lo);
        let reduced = sub(hi, lo);
        let k = select_i(reduce, select_i(near, near_k, far_k), int(0));
        let c = select(reduce, sub(sub(hi, reduced), lo), _mm256_setzero_ps());
        // (|x| < 2^-25 returns x as it is)
        let tiny = above(int(0x3300_0000), hx);
        let input = x;
        let x = select(reduce, reduced, x);
        // x is now in the primary range
        let hfx = mul(splat(0.5), x);
        let hxs = mul(x, hfx);
        let r1 = add(splat(1.0), mul(hxs, add(splat(Q1), mul(hxs, splat(Q2)))));
        let t = sub(splat(3.0), mul(r1, hfx));
        let e = mul(hxs, div(sub(r1, t), sub(splat(6.0), mul(x, t))));
        let k_zero = x_sub_mul(x, e, hxs);
        let e = sub(sub(mul(x, sub(e, c)), c), hxs);
        let k_minus_one = sub(mul(splat(0.5), sub(x, e)), splat(0.5));
        let k_one = select(
            _mm256_cmp_ps::<_CMP_LT_OQ>(x, splat(-0.25)),
            mul(splat(-2.0), sub(e, add(x, splat(0.5)))),
            add(splat(1.0), mul(splat(2.0), sub(x, e))),
        );
        let twopk = power_of_two(k);
        let uf = power_of_two(_mm256_sub_epi32(_mm256_setzero_si256(), k));
        let k_other = select(
            above(int(23), k),
            mul(add(sub(x, e), sub(splat(1.0), uf)), twopk),
            mul(add(sub(x, add(e, uf)), splat(1.0)), twopk),
        );
        let is = |v: i32| _mm256_castsi256_ps(_mm256_cmpeq_epi32(k, int(v as u32)));
        let out = select(is(1), k_one, k_other);
        let out = select(is(-1), k_minus_one, out);
        let out = select(is(0), k_zero, out);
        select(tiny, input, out)
    }

    /// `x - (x * e - hxs)`, expm1f's result for `k = 0`.
    #[inline]
    #[target_feature(enable = "avx,avx2")]
    fn x_sub_mul(x: __m256, e: __m256, hxs: __m256) -> __m256 {
        _mm256_sub_ps(x, _mm256_sub_ps(_mm256_mul_ps(x, e), hxs))
    }

    /// `libm::tanhf` of each lane, bit for bit.
    #[inline]
    #[target_feature(enable = "avx,avx2")]
    pub(crate) fn tanh(v: __m256) -> __m256 {
        let (add, sub, mul, div) = (_mm256_add_ps, _mm256_sub_ps, _mm256_mul_ps, _mm256_div_ps);
        let w = _mm256_and_si256(_mm256_castps_si256(v), int(0x7fff_ffff));
        if _mm256_movemask_ps(above(w, int(0x7f80_0000))) != 0 {
            // a NaN: its payload as libm passes it on
            return load(&store(v).map(libm::tanhf));
        }
        let x = _mm256_castsi256_ps(w);
        // |x| > log(3) / 2, |x| > log(5/3) / 2, |x| > 10, |x| subnormal
        let big = above(w, int(0x3f0c_9f54));
        let middle = above(w, int(0x3e82_c578));
        let huge = above(w, int(0x4120_0000));
        let subnormal = above(int(0x0080_0000), w);
        let t = expm1(select(middle, mul(splat(2.0), x), mul(splat(-2.0), x)));
        let negated = _mm256_xor_ps(t, splat(-0.0));
        let numerator = select(big, splat(2.0), select(middle, t, negated));
        let q = div(numerator, add(t, splat(2.0)));
        let tt = select(big, sub(splat(1.0), q), q);
        // 1 + 0 / x is 1 for every |x| > 10, infinity included
        let tt = select(huge, splat(1.0), tt);
        let tt = select(subnormal, x, tt);
        _mm256_xor_ps(tt, _mm256_and_ps(v, splat(-0.0)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Compares `tanh_lanes` with `libm::tanhf` on the bit patterns `first, first + step, ...`
    /// up to `last`; returns how many it checked.
    fn check(first: u64, last: u64, step: u64) -> u64 {
        let mut checked = 0;
        let mut bits = first;
        while bits <= last {
            let mut v = [0.0f32; 8];
            for (l, a) in v.iter_mut().enumerate() {
                *a = f32::from_bits((bits + l as u64 * step).min(last) as u32);
            }
            let want = v.map(libm::tanhf);
            tanh_lanes(&mut v);
            for (l, (got, want)) in v.iter().zip(want).enumerate() {
                let input = (bits + l as u64 * step).min(last) as u32;
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "tanh({:e} = {input:#010x}): {got:e}, libm {want:e}",
                    f32::from_bits(input)
                );
            }
            checked += 8;
            bits += 8 * step;
        }
        checked
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_constants_are_libms() {
        use avx2::*;
        let decimal: [f32; 5] = [
            "6.9313812256e-01",
            "9.0580006145e-06",
            "1.4426950216e+00",
            "-3.3333212137e-2",
            "1.5807170421e-3",
        ]
        .map(|s| s.parse().unwrap());
        assert_eq!([LN2_HI, LN2_LO, INV_LN2, Q1, Q2], decimal);
    }

    #[test]
    fn tanh_lanes_gives_libms_bits_on_a_sample_of_every_float() {
        // every 4093rd bit pattern, both signs, NaNs and infinities included
        assert!(check(0, u32::MAX as u64, 4093) > 1_000_000);
        // every pattern near each threshold of tanhf and expm1f (of x and of 2|x|)
        let edges = [
            0x0080_0000u32,
            0x3e82_c578,
            0x3f0c_9f54,
            0x4120_0000,
            0x7f80_0000,
            0x3300_0000,
            0x3eb1_7218,
            0x3F85_1592,
            0x4195_b844,
        ];
        for edge in edges {
            for sign in [0, 0x8000_0000u32] {
                // as an input, and as the input whose double is the threshold
                for e in [edge, edge.saturating_sub(0x0080_0000)] {
                    let centre = u64::from(e | sign);
                    check(centre.saturating_sub(20_000), centre + 20_000, 1);
                }
            }
        }
        // the range actors meet most: |x| in [1e-3, 12], every 211th pattern
        let (low, high) = (1e-3f32.to_bits() as u64, 12f32.to_bits() as u64);
        for sign in [0, 0x8000_0000u64] {
            check(low | sign, high | sign, 211);
        }
    }

    /// All 2^32 float32: `cargo test --release -p coopsearch-core --lib
    /// learned::tanh -- --ignored` (about a minute).
    #[test]
    #[ignore = "all 2^32 floats: run in release mode with --ignored"]
    fn tanh_lanes_gives_libms_bits_for_every_float() {
        assert_eq!(check(0, u32::MAX as u64, 1), 1 << 32);
    }
}
