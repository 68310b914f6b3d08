//! `exp` of four non-positive arguments at once, written so the compiler vectorises it on any
//! x86-64 (SSE2) or aarch64 target: Cody–Waite range reduction `x = k ln2 + r`, `|r| <= ln2/2`,
//! a degree-11 polynomial of `e^r` ([`EXP_POLY`]), and `2^k`
//! assembled in the exponent bits. Accuracy: a few ulp (tested against `f64::exp`).
//!
//! Arguments below `-708` are clamped to `-708` (`e^-708 ~ 3e-308`): the kernel terms that
//! use this are multiplied by bounded weights, so the clamp changes a sum by less than `1e-300`.

/// The coefficients, highest degree first, of the degree-11 Chebyshev fit of `e^r` on
/// `|r| <= ln2 / 2` (mpmath `chebyfit`, 50 digits): relative error below `2e-17` with the
/// coefficients rounded to double, a sixth of an ulp. Two multiply-adds fewer than the
/// degree-13 Taylor polynomial, whose truncation error (`4e-18`) is of the same order.
pub(crate) const EXP_POLY: [f64; 12] = [
    2.511_003_760_596_377_7e-8,
    2.763_263_963_904_103e-7,
    2.755_724_091_857_897e-6,
    2.480_148_548_232_849_4e-5,
    1.984_126_989_004_711_3e-4,
    1.388_888_895_231_477_5e-3,
    8.333_333_333_319_601e-3,
    4.166_666_666_648_81e-2,
    1.666_666_666_666_668e-1,
    5.000_000_000_000_019e-1,
    1.0,
    1.0,
];

/// Rounds to the nearest integer (ties to even) for `|v| < 2^51` with two additions.
pub(crate) const ROUND: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
/// `ln 2` split so that `k LN2_HI` is exact for the `|k| <= 1022` of the reduction.
pub(crate) const LN2_HI: f64 = 0.693_145_751_953_125;
pub(crate) const LN2_LO: f64 = 1.428_606_820_309_417_2e-6;
/// The smallest argument: below it `exp` is clamped (or, flushed, `0`).
pub(crate) const MIN_ARG: f64 = -708.0;

/// `[e^x0, e^x1, e^x2, e^x3]` for `x <= 0` (see the module notes).
#[inline(always)]
pub(crate) fn exp4(x: [f64; 4]) -> [f64; 4] {
    let mut out = [0.0; 4];
    for l in 0..4 {
        let v = x[l].max(MIN_ARG);
        let t = v * std::f64::consts::LOG2_E + ROUND;
        let k = t - ROUND;
        // The low bits of t hold k as a two's-complement integer.
        let ki = t.to_bits().wrapping_sub(ROUND.to_bits()) as i64;
        let r = (v - k * LN2_HI) - k * LN2_LO;
        let mut p = EXP_POLY[0];
        for c in &EXP_POLY[1..] {
            p = p * r + c;
        }
        let scale = f64::from_bits(((ki + 1023) as u64) << 52);
        out[l] = p * scale;
    }
    out
}

/// Arguments below this give exactly `0` in [`exp4_flush`] and in the Gram columns of
/// [`crate::simd::scaled_exp_flush`]: `e^-72 = 5e-32`, about `eps^2`. Dropping kernel values
/// below `eps^2` of the signal variance perturbs `K` by at most `n eps^2 s2`, `1 / (n eps)`
/// (over `1e13` for `n < 1000`) below the rounding of its diagonal. Kept, they are harmless in
/// themselves, but the Cholesky factor of a Gram matrix that holds them decays through them
/// into subnormal numbers, on which floating-point units are an order of magnitude slower
/// (the README's timing notes say how much it cost). With the flush, the factor of a Gram
/// matrix stays in normal numbers.
pub(crate) const FLUSH_ARG: f64 = -72.0;

/// [`exp4`] with arguments below [`FLUSH_ARG`] giving exactly `0`.
#[inline(always)]
pub(crate) fn exp4_flush(x: [f64; 4]) -> [f64; 4] {
    let mut e = exp4(x);
    for l in 0..4 {
        if x[l] < FLUSH_ARG {
            e[l] = 0.0;
        }
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_libm_exp_to_a_few_ulp() {
        let mut worst: f64 = 0.0;
        let n = 200_000;
        for i in 0..n {
            let x = -700.0 * (i as f64) / (n as f64) - 1e-3 * ((i % 7) as f64);
            let e = exp4([x, x * 0.5, x * 1e-3, x * 1e-6]);
            for (v, a) in e.iter().zip([x, x * 0.5, x * 1e-3, x * 1e-6]) {
                let r = (v - a.exp()).abs() / a.exp();
                worst = worst.max(r);
            }
        }
        assert!(worst < 5.0 * f64::EPSILON, "worst relative error {worst:e}");
        assert_eq!(exp4([0.0; 4]), [1.0; 4]);
        assert!(exp4([-1e4; 4])[0] < 1e-300);
        assert_eq!(exp4_flush([-1e4, -708.5, -72.5, -1e300]), [0.0; 4]);
        assert_eq!(exp4_flush([-71.5; 4]), exp4([-71.5; 4]));
        assert_eq!(exp4_flush([-1.0; 4]), exp4([-1.0; 4]));
    }
}
