//! Sine and cosine of several angles at once, for the arm's joint angles in the forward
//! kinematics (every tick, and the simulator's arm every step).
//!
//! Why by hand: the scalar `sin_cos` (glibc's, or libm's through simba in `no_std`) was
//! ~210 instructions an angle on the tick (callgrind, tick bench: 7 calls, 6 % of a tick),
//! with branches per call that keep seven independent angles from sharing vector lanes. No
//! crate does this on stable Rust in `no_std`: libm (musl's kernels) is scalar with the same
//! branches, and SLEEF's Rust ports need nightly `core::simd`. This one is branch-free per
//! lane, so the compiler evaluates the lanes side by side:
//! - argument reduction r = x - k pi/2, k = nearest integer to x 2/pi, with pi/2 split in
//!   three (Cody-Waite: the first two parts have 33 significant bits, so k times each is
//!   exact for |k| < 2^20; the parts were computed with mpmath at 300 bits, and leave a
//!   remainder of 1e-37);
//! - sin r and cos r on |r| <= pi/4 by their Taylor series to r^17 and r^16 (the first term
//!   left out is below 1e-18 of the result, i.e. far below an ulp), by Horner;
//! - the quadrant k mod 4 selects and signs them.
//!
//! Lanes with |x| >= [`FAST_LIMIT`] or not finite take the scalar `sin_cos` instead (a
//! joint angle never does; a lane's branch is taken only then). Accuracy against the scalar
//! functions, over 2e6 angles in +-2 pi and +-FAST_LIMIT (the unit test, which asserts 2):
//! at most 1.42 eps max(|v|, 1/2) for each value v, i.e. 1.4 ulp where |v| >= 1/2 and
//! 7.8e-17 absolute below (near a zero of sin or cos, where the reduction's absolute error
//! sets it).
#[allow(unused_imports)] // sin_cos in no_std builds (libm through simba)
use nalgebra::ComplexField;

/// Below this |x| the lanes take the fast path (k < 2^20 by a wide margin).
pub const FAST_LIMIT: f64 = 1.0e5;

/// First 33 bits of pi/2.
const PIO2_1: f64 = f64::from_bits(0x3ff9_21fb_5440_0000);
/// The next 33 bits.
const PIO2_2: f64 = f64::from_bits(0x3dd0_b461_1a60_0000);
/// The rest, to 53 bits.
const PIO2_3: f64 = f64::from_bits(0x3ba3_198a_2e03_7073);
/// 2/pi, rounded.
const FRAC_2_PI: f64 = f64::from_bits(0x3fe4_5f30_6dc9_c883);
/// 1.5 * 2^52: adding and subtracting it rounds |y| < 2^51 to the nearest integer (ties to
/// even), and leaves that integer in the sum's low mantissa bits.
const ROUNDER: f64 = 6_755_399_441_055_744.0;

/// Lanes of [`sin_cos8`]: one AVX-512 register, two AVX2 ones.
const LANES: usize = 8;

/// sin and cos of each of `x`: `(sin x_i, cos x_i)`.
#[inline]
pub fn sin_cos_lanes<const N: usize>(x: &[f64; N]) -> [(f64, f64); N] {
    let mut out = [(0.0, 0.0); N];
    for (xs, os) in x.chunks(LANES).zip(out.chunks_mut(LANES)) {
        let mut lanes = [0.0; LANES];
        lanes[..xs.len()].copy_from_slice(xs);
        let (sn, cs) = sin_cos8(&lanes);
        for (i, o) in os.iter_mut().enumerate() {
            *o = (sn[i], cs[i]);
        }
    }
    for (o, &xi) in out.iter_mut().zip(x.iter()) {
        // Also NaN (fails every comparison): hence `!(.. < ..)`, not `>=`.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(xi.abs() < FAST_LIMIT) {
            *o = xi.sin_cos();
        }
    }
    out
}

/// sin and cos of one angle by the same kernel ([`sin_cos_lanes`]: a few dozen vector
/// instructions for |x| < FAST_LIMIT, where the scalar `sin_cos` took ~210).
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    sin_cos_lanes(&[x])[0]
}

/// The fast path on eight lanes, each stage a loop over the lanes (so that it vectorises),
/// returned as (sines, cosines). Garbage, not a trap, for |x| >= FAST_LIMIT or NaN: the
/// caller overwrites those lanes.
#[inline(always)]
fn sin_cos8(x: &[f64; LANES]) -> ([f64; LANES], [f64; LANES]) {
    let (mut r, mut quadrant) = ([0.0; LANES], [0u64; LANES]);
    for i in 0..LANES {
        let big = x[i] * FRAC_2_PI + ROUNDER;
        let k = big - ROUNDER;
        quadrant[i] = big.to_bits() & 3;
        r[i] = ((x[i] - k * PIO2_1) - k * PIO2_2) - k * PIO2_3;
    }
    let (mut sn, mut cs) = ([0.0; LANES], [0.0; LANES]);
    for i in 0..LANES {
        let r = r[i];
        let r2 = r * r;
        // Taylor coefficients (-1)^n / (2n+1)! and (-1)^n / (2n)!.
        let ps = -1.0 / 6.0
            + r2 * (1.0 / 120.0
                + r2 * (-1.0 / 5040.0
                    + r2 * (1.0 / 362_880.0
                        + r2 * (-1.0 / 39_916_800.0
                            + r2 * (1.0 / 6_227_020_800.0
                                + r2 * (-1.0 / 1_307_674_368_000.0
                                    + r2 * (1.0 / 355_687_428_096_000.0)))))));
        let pc = 1.0 / 24.0
            + r2 * (-1.0 / 720.0
                + r2 * (1.0 / 40_320.0
                    + r2 * (-1.0 / 3_628_800.0
                        + r2 * (1.0 / 479_001_600.0
                            + r2 * (-1.0 / 87_178_291_200.0
                                + r2 * (1.0 / 20_922_789_888_000.0))))));
        let s = r + r * (r2 * ps);
        let c = (1.0 - 0.5 * r2) + (r2 * r2) * pc;
        // Quadrant n: (sin, cos) = (s, c), (c, -s), (-s, -c), (-c, s).
        let q = quadrant[i];
        let (sv, cv) = if q & 1 == 1 { (c, s) } else { (s, c) };
        sn[i] = if q & 2 == 2 { -sv } else { sv };
        cs[i] = if (q + 1) & 2 == 2 { -cv } else { cv };
    }
    (sn, cs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in ulps between two finite doubles of the same sign (or both near zero).
    fn ulps(a: f64, b: f64) -> f64 {
        if a == b {
            return 0.0;
        }
        let scale = a.abs().max(b.abs());
        // An ulp of the larger magnitude; near a zero of sin or cos the absolute error
        // counts against an ulp of 1 ulp(x) scale instead (the reduced argument's error).
        let ulp = |v: f64| f64::from_bits(v.abs().to_bits() + 1) - v.abs();
        (a - b).abs() / ulp(scale).max(f64::EPSILON * 1e-3)
    }

    /// Within 2 eps max(|v|, 1/2) of the scalar sin_cos on 2e6 angles (a joint's range
    /// densely, and up to +-FAST_LIMIT; 1.42 measured), exact where it must be, and the
    /// scalar function's outside the fast range (infinities, NaN, huge angles).
    #[test]
    fn lanes_match_the_scalar_functions() {
        let mut rnd = crate::uniform_pm1(0x9b05_688c_2b3e_6c1f);
        let (mut worst_s, mut worst_c) = (0.0f64, 0.0f64);
        for n in 0..250_000 {
            let range = if n % 2 == 0 {
                2.0 * core::f64::consts::PI
            } else {
                FAST_LIMIT
            };
            let x: [f64; 8] = core::array::from_fn(|_| rnd() * range);
            let got = sin_cos_lanes(&x);
            for (i, &xi) in x.iter().enumerate() {
                let (s, c) = xi.sin_cos();
                // Near a zero the result's own ulp is tiny: measure against the error the
                // reduction may leave, an ulp of 1 (|sin| and |cos| <= 1).
                let es = (got[i].0 - s).abs() / (f64::EPSILON * s.abs().max(0.5));
                let ec = (got[i].1 - c).abs() / (f64::EPSILON * c.abs().max(0.5));
                worst_s = worst_s.max(es);
                worst_c = worst_c.max(ec);
                assert!(
                    es <= 2.0 && ec <= 2.0,
                    "x = {xi:e}: {:?} vs {:?}",
                    got[i],
                    (s, c)
                );
            }
        }
        assert!(
            worst_s > 0.0 && worst_c > 0.0,
            "never differed: {worst_s} {worst_c}"
        );
        // Exact values and the special lanes.
        let x = [
            0.0,
            -0.0,
            f64::INFINITY,
            f64::NAN,
            1e300,
            -FAST_LIMIT,
            1e-300,
            1.5,
        ];
        let got = sin_cos_lanes(&x);
        assert_eq!(got[0], (0.0, 1.0));
        // sin(-0) is 0 by value (its sign is not kept: nothing downstream tells them apart).
        assert_eq!(got[1], (0.0, 1.0));
        assert!(got[2].0.is_nan() && got[2].1.is_nan());
        assert!(got[3].0.is_nan() && got[3].1.is_nan());
        assert_eq!(got[4], 1e300f64.sin_cos());
        assert_eq!(got[5], (-FAST_LIMIT).sin_cos());
        assert_eq!(got[6], (1e-300, 1.0));
        assert!(ulps(got[7].0, 1.5f64.sin()) <= 2.0 && ulps(got[7].1, 1.5f64.cos()) <= 2.0);
    }
}
