//! Deterministic elementary functions for the hot path.
//!
//! `exp_neg(z) = exp(-z)` for `z >= 0` from plain IEEE arithmetic (Cody-Waite reduction and a
//! degree-13 Taylor polynomial in Estrin's scheme), so it gives the same bits on every machine and compiles to
//! straight-line code that the compiler can vectorise over a slice of energies. Results below
//! 2^-1022 (z > 708.39) are flushed to 0: next to the most likely control they weigh less
//! than 1e-307 and change no sum.

const LOG2E: f64 = std::f64::consts::LOG2_E;
/// fdlibm's split of ln 2: `LN2_HI` has trailing zero bits, so `k * LN2_HI` is exact.
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// 1.5 * 2^52: adding and subtracting it rounds to the nearest integer.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// `exp(-z)` for `z >= 0` (NaN for NaN input), relative error below 1e-15.
#[inline(always)]
pub fn exp_neg(z: f64) -> f64 {
    // Clamping first keeps every lane of a vectorised loop finite; the result is fixed below.
    let x = if z > 708.0 { -708.0 } else { -z };
    let kr = x * LOG2E + ROUND;
    let k = kr - ROUND;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // Taylor series of exp(r) for |r| <= ln2/2 + tiny: the degree-13 remainder is < 2e-18.
    // Estrin's scheme: the same polynomial as Horner's in a shallow tree of independent
    // products, which keeps the floating-point units busy instead of waiting on one chain.
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    // The leading 1 is added last, to a sum that is small next to it: one rounding.
    let q0 = r;
    let q1 = 0.5 + r * (1.0 / 6.0);
    let q2 = 1.0 / 24.0 + r * (1.0 / 120.0);
    let q3 = 1.0 / 720.0 + r * (1.0 / 5_040.0);
    let q4 = 1.0 / 40_320.0 + r * (1.0 / 362_880.0);
    let q5 = 1.0 / 3_628_800.0 + r * (1.0 / 39_916_800.0);
    let q6 = 1.0 / 479_001_600.0 + r * (1.0 / 6_227_020_800.0);
    let s0 = q0 + r2 * q1;
    let s1 = q2 + r2 * q3;
    let s2 = q4 + r2 * q5;
    let p = 1.0 + ((s0 + r4 * s1) + r8 * (s2 + r4 * q6));
    // 2^k from the low bits of kr (k is in [-1022, 0] here; two's complement wraps right).
    let kbits = kr.to_bits().wrapping_sub(ROUND.to_bits()) as i64;
    let scale = f64::from_bits(((kbits + 1023) as u64) << 52);
    if z > 708.0 {
        0.0
    } else {
        p * scale
    }
}

/// The sum of `xs` in four interleaved partial sums (a fixed order, so the same bits on every
/// run, without the latency chain of one running sum).
#[inline(always)]
pub fn fixed_order_sum(xs: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let chunks = xs.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..4 {
            acc[l] += c[l];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for &x in rest {
        s += x;
    }
    s
}

/// The least of `xs` (infinite when empty) in four interleaved partial minima.
#[inline(always)]
pub fn fixed_order_min(xs: &[f64]) -> f64 {
    let mut acc = [f64::INFINITY; 4];
    let chunks = xs.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..4 {
            acc[l] = if c[l] < acc[l] { c[l] } else { acc[l] };
        }
    }
    rest.iter()
        .chain(&acc)
        .fold(f64::INFINITY, |m, &x| if x < m { x } else { m })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn edges() {
        assert_eq!(exp_neg(0.0), 1.0);
        assert_eq!(exp_neg(800.0), 0.0);
        assert_eq!(exp_neg(f64::INFINITY), 0.0);
        assert!(exp_neg(f64::NAN).is_nan());
        assert!((exp_neg(1.0) - (-1.0f64).exp()).abs() < 1e-16);
    }

    proptest! {
        #[test]
        fn matches_libm(z in prop_oneof![0.0f64..1.0, 0.0f64..50.0, 0.0f64..708.0]) {
            let a = exp_neg(z);
            let b = libm::exp(-z);
            prop_assert!(((a - b) / b).abs() < 1e-15, "z {} {} vs {}", z, a, b);
        }
    }
}
