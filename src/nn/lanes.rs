//! Branch-free f64 exp, expm1 and ln for loops the compiler vectorises.
//!
//! libm's `exp` and `ln` are calls, and a call in a loop body keeps the loop scalar. These are
//! written in plain arithmetic, bit manipulation and selects (no calls, no data-dependent
//! branches), so a loop over slices that inlines them compiles to SIMD code, with 8 lanes under
//! AVX-512 or 4 under AVX2. They are accurate to about an ulp (tests: 4 ulp against libm over
//! their domains) and cover a stated domain only; callers check their inputs and route the rest
//! to the scalar functions of [`super::ops::scalar`].
//!
//! - exp: Cody–Waite reduction `x = k ln 2 + r` (ln 2 in two parts, |r| ≤ ½ ln 2), the Taylor
//!   polynomial of e^r - 1 to degree 13 (remainder below 1e-17 relative), and 2^k built from its
//!   exponent bits in two halves so that results between 2^-1074 and 2^-1022 come out as the
//!   correctly scaled subnormals.
//! - ln: the exponent split off by integer arithmetic on the bits with the mantissa reduced to
//!   [√½, √2), then `ln(1 + f) = f - f²/2 + s (f²/2 + R(s²))` with `s = f/(2 + f)` and R the
//!   atanh series to s²⁰ (the scheme of fdlibm's log; remainder below 1e-18 relative).
//!   [`ln_plus`] takes a second, tiny addend so that log1p needs no division of its own.
//!
//! On them, branch-free versions of the scalar softplus-and-sigmoid, log1mexp-with-slope and
//! ψ-and-ψ′ (for arguments ≥ 2) that the fused Kumaraswamy kernel uses.

use super::ops::scalar;

/// 1.5 · 2^52: adding it rounds a float below 2^51 in magnitude to an integer, which then sits
/// in the low bits of the sum's representation.
const SHIFT: f64 = 6_755_399_441_055_744.0;
/// ln 2 in two parts: the high part has 21 trailing zero bits, so k · LN2_HI is exact for
/// |k| < 2^21 (fdlibm's split).
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
const LOG2_E: f64 = std::f64::consts::LOG2_E;
const LN_2: f64 = std::f64::consts::LN_2;
/// Beyond ±1400 exp is 0 or ∞ in any case; the clamp keeps k in range of the exponent bits.
const EXP_CLAMP: f64 = 1400.0;

/// `if c { a } else { b }` on values already computed: a select, not a branch.
#[inline(always)]
pub fn select(c: bool, a: f64, b: f64) -> f64 {
    if c {
        a
    } else {
        b
    }
}

/// 2^k for the integer k held in the low bits of `t = SHIFT + k`'s representation,
/// -1022 ≤ k ≤ 1023.
#[inline(always)]
fn pow2_of_shifted(t: f64) -> f64 {
    f64::from_bits(t.to_bits().wrapping_sub(SHIFT.to_bits()).wrapping_add(1023) << 52)
}

/// (r, k, 2^k₁, 2^k₂) with x = k ln 2 + r, |r| ≤ ½ ln 2 (plus rounding), k = k₁ + k₂.
#[inline(always)]
fn exp_reduce(x: f64) -> (f64, f64, f64, f64) {
    // NaN gives NaN or garbage: callers exclude it.
    let x = x.clamp(-EXP_CLAMP, EXP_CLAMP);
    let t = x * LOG2_E + SHIFT;
    let k = t - SHIFT;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // Half of k (rounded) and the rest, so that each power of two is a normal number.
    let t1 = k * 0.5 + SHIFT;
    let k1 = t1 - SHIFT;
    let t2 = (k - k1) + SHIFT;
    (r, k, pow2_of_shifted(t1), pow2_of_shifted(t2))
}

/// e^r - 1 for |r| ≤ ½ ln 2: Taylor to degree 13.
#[inline(always)]
fn expm1_reduced(r: f64) -> f64 {
    const C: [f64; 12] = [
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let mut p = C[11];
    for &c in C[..11].iter().rev() {
        p = p * r + c;
    }
    r + r * r * p
}

/// (e^x, e^x - 1) for x ≥ -1400 (or smaller: 0 and -1); e^x - 1 is accurate relative to itself
/// for x > -½ ln 2 · 3 (where k ∈ {-1, 0, 1}) and absolutely elsewhere.
#[inline(always)]
pub fn exp_expm1(x: f64) -> (f64, f64) {
    let (r, _, s1, s2) = exp_reduce(x);
    let q = expm1_reduced(r);
    let s = s1 * s2;
    ((1.0 + q) * s1 * s2, q * s + (s - 1.0))
}

/// e^x for any non-NaN x: 0 below about -745, ∞ above about 709.78, subnormals between.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let (r, _, s1, s2) = exp_reduce(x);
    (1.0 + expm1_reduced(r)) * s1 * s2
}

/// ln(u + c) = k ln 2 + ln(1 + f): (k, f) with 1 + f in [√½, √2).
#[inline(always)]
fn ln_reduce(u: f64, c: f64) -> (f64, f64) {
    const SQRT_HALF_BITS: u64 = 0x3fe6_a09e_667f_3bcd;
    const ONE_BITS: u64 = 0x3ff0_0000_0000_0000;
    let bits = u.to_bits();
    // The biased exponent of u / √½, so that the mantissa lands in [√½, √2).
    let biased = bits.wrapping_add(ONE_BITS - SQRT_HALF_BITS) >> 52;
    let z = f64::from_bits(bits.wrapping_sub((biased << 52).wrapping_sub(ONE_BITS)));
    // k = biased - 1023 as a float, without an integer-to-float conversion (none in AVX2).
    let k = f64::from_bits(0x4330_0000_0000_0000 | biased) - (4_503_599_627_370_496.0 + 1023.0);
    // 2^-k scales the addend to the mantissa's range (0 for k = 1024, where c is moot).
    let inv_scale = f64::from_bits(((2046 - biased as i64).max(0) as u64) << 52);
    (k, (z - 1.0) + c * inv_scale)
}

/// k ln 2 + ln(1 + f) given s = f/(2 + f).
#[inline(always)]
fn ln_finish(k: f64, f: f64, s: f64) -> f64 {
    const R: [f64; 10] = [
        2.0 / 3.0,
        2.0 / 5.0,
        2.0 / 7.0,
        2.0 / 9.0,
        2.0 / 11.0,
        2.0 / 13.0,
        2.0 / 15.0,
        2.0 / 17.0,
        2.0 / 19.0,
        2.0 / 21.0,
    ];
    let s2 = s * s;
    let mut p = R[9];
    for &r in R[..9].iter().rev() {
        p = p * s2 + r;
    }
    let hfsq = 0.5 * f * f;
    k * LN2_HI - ((hfsq - (s * (hfsq + s2 * p) + k * LN2_LO)) - f)
}

/// ln(u + c) for u a positive normal number and |c| at most about an ulp of u (c = 0 for the
/// plain ln). NaN, infinities, zero, negatives and subnormals give garbage, not NaN.
#[inline(always)]
pub fn ln_plus(u: f64, c: f64) -> f64 {
    let (k, f) = ln_reduce(u, c);
    ln_finish(k, f, f / (2.0 + f))
}

/// Two [`ln_plus`] sharing one division (s = f/(2 + f) is needed only to about an ulp: it
/// multiplies the series' O(f²) part).
#[inline(always)]
pub fn ln_plus2(u1: f64, c1: f64, u2: f64, c2: f64) -> (f64, f64) {
    let (k1, f1) = ln_reduce(u1, c1);
    let (k2, f2) = ln_reduce(u2, c2);
    let (d1, d2) = (2.0 + f1, 2.0 + f2);
    let w = 1.0 / (d1 * d2);
    (
        ln_finish(k1, f1, f1 * d2 * w),
        ln_finish(k2, f2, f2 * d1 * w),
    )
}

/// (1/a, 1/b) with one division, for a·b normal and finite.
#[inline(always)]
pub fn recip2(a: f64, b: f64) -> (f64, f64) {
    let w = 1.0 / (a * b);
    (b * w, a * w)
}

/// ln x for x a positive normal number.
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    ln_plus(x, 0.0)
}

/// (1 + x rounded, its rounding error): exact for -½ ≤ x ≤ 1 (Fast2Sum); for larger x the
/// error term is off by less than an ulp of 1 + x, which the ln does not see.
#[inline(always)]
fn one_plus(x: f64) -> (f64, f64) {
    let u = 1.0 + x;
    (u, x - (u - 1.0))
}

/// ln(1 + x) for x ≥ -½ (and 1 + x normal): 1 + x rounded, and its rounding error passed to
/// [`ln_plus`].
#[inline(always)]
pub fn log1p(x: f64) -> f64 {
    let (u, c) = one_plus(x);
    ln_plus(u, c)
}

/// Two [`log1p`] sharing one division.
#[inline(always)]
pub fn log1p2(x: f64, y: f64) -> (f64, f64) {
    let ((u1, c1), (u2, c2)) = (one_plus(x), one_plus(y));
    ln_plus2(u1, c1, u2, c2)
}

/// (softplus(x), sigmoid(x)) sharing one exponential, for finite x: the branch-free
/// [`scalar::softplus_sigmoid`].
#[inline(always)]
pub fn softplus_sigmoid(x: f64) -> (f64, f64) {
    let e = exp(-x.abs());
    let sp = x.max(0.0) + log1p(e);
    let sig = select(x >= 0.0, 1.0, e) / (1.0 + e);
    (sp, sig)
}

/// [`softplus_sigmoid`] of x and of y, with two divisions where it takes four.
#[inline(always)]
pub fn softplus_sigmoid2(x: f64, y: f64) -> ((f64, f64), (f64, f64)) {
    let (ex, ey) = (exp(-x.abs()), exp(-y.abs()));
    let (lx, ly) = log1p2(ex, ey);
    let (ix, iy) = recip2(1.0 + ex, 1.0 + ey);
    (
        (x.max(0.0) + lx, select(x >= 0.0, 1.0, ex) * ix),
        (y.max(0.0) + ly, select(y >= 0.0, 1.0, ey) * iy),
    )
}

/// (ln(1 - e^y), -e^y/(1 - e^y)) for y ≤ -`f64::MIN_POSITIVE` (y = -∞ included): the
/// branch-free [`scalar::log1mexp_with_slope`], both of its branches from one reduction and
/// one ln.
#[inline(always)]
pub fn log1mexp_with_slope(y: f64) -> (f64, f64) {
    let (ey, em) = exp_expm1(y);
    let near = y > -LN_2;
    // Near 0, 1 - e^y is -(e^y - 1), accurate to itself; further out 1 - e^y rounded, with its
    // rounding error (exact: Fast2Sum, e^y ≤ ½) passed to the ln.
    let u = 1.0 - ey;
    let c = -ey - (u - 1.0);
    let tail = ln_plus(select(near, -em, u), select(near, 0.0, c));
    let slope = select(near, em + 1.0, -ey) / select(near, em, u);
    (tail, slope)
}

/// (ψ(x), ψ'(x)) for finite x ≥ 2: the branch-free [`scalar::digamma_trigamma`], its
/// recurrence up to z ≥ 10 as eight masked steps (x ≥ 2 needs at most eight), so that the
/// sums are the scalar's to the bit.
#[inline(always)]
pub fn digamma_trigamma_from_2(x: f64) -> (f64, f64) {
    let mut z = x;
    let (mut n1, mut n2, mut d) = (0.0, 0.0, 1.0);
    for _ in 0..8 {
        let m = z < scalar::ASYMPTOTIC_FROM;
        n1 = select(m, n1 * z + d, n1);
        n2 = select(m, n2 * z * z + d * d, n2);
        d = select(m, d * z, d);
        z = select(m, z + 1.0, z);
    }
    let (zi, inv_d) = recip2(z, d);
    let (psi, psi1) = scalar::digamma_trigamma_asymptotic(zi, ln(z));
    (psi - n1 * inv_d, psi1 + n2 * inv_d * inv_d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// |got - want| in units of the last place of want.
    fn ulps(got: f64, want: f64) -> f64 {
        if got == want {
            return 0.0;
        }
        let ulp = if want == 0.0 || want.abs() < f64::MIN_POSITIVE {
            f64::from_bits(1)
        } else {
            let b = want.abs().to_bits();
            f64::from_bits(b + 1) - f64::from_bits(b)
        };
        (got - want).abs() / ulp
    }

    fn check(what: &str, xs: impl Iterator<Item = f64>, f: fn(f64) -> f64, g: fn(f64) -> f64) {
        let mut worst = (0.0, 0.0);
        for x in xs {
            let u = ulps(f(x), g(x));
            if u > worst.0 {
                worst = (u, x);
            }
        }
        assert!(worst.0 <= 4.0, "{what}: {} ulp at {:e}", worst.0, worst.1);
    }

    fn uniform(seed: u64, n: usize, lo: f64, hi: f64) -> impl Iterator<Item = f64> {
        let mut rng = Rng::seed_from(seed);
        (0..n).map(move |_| rng.uniform_range(lo, hi))
    }

    /// x spread over many binades, of both signs when `signed`.
    fn log_spread(seed: u64, n: usize, lo_exp: f64, hi_exp: f64) -> impl Iterator<Item = f64> {
        let mut rng = Rng::seed_from(seed);
        (0..n).map(move |_| 10f64.powf(rng.uniform_range(lo_exp, hi_exp)))
    }

    #[test]
    fn exp_within_a_few_ulp_of_libm() {
        check("exp", uniform(1, 200_000, -745.0, 709.7), exp, f64::exp);
        check("exp small", uniform(2, 100_000, -1.0, 1.0), exp, f64::exp);
        let edges = [0.0, -0.0, 1e-300, -1e-300, 709.78, -708.4, -745.1, -744.0];
        check("exp edges", edges.into_iter(), exp, f64::exp);
        assert_eq!(exp(-746.0), 0.0);
        assert_eq!(exp(-1e300), 0.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(710.0), f64::INFINITY);
        assert_eq!(exp(1e300), f64::INFINITY);
    }

    #[test]
    fn expm1_within_a_few_ulp_of_libm_near_zero() {
        let em1 = |x: f64| exp_expm1(x).1;
        let libm = |x: f64| x.exp_m1();
        check("expm1", uniform(3, 200_000, -1.0, 0.0), em1, libm);
        check(
            "expm1 tiny",
            log_spread(4, 50_000, -300.0, 0.0).map(|x| -x * 0.5),
            em1,
            libm,
        );
        check(
            "exp of exp_expm1",
            uniform(5, 50_000, -700.0, 700.0),
            |x| exp_expm1(x).0,
            f64::exp,
        );
    }

    #[test]
    fn ln_and_log1p_within_a_few_ulp_of_libm() {
        check("ln", log_spread(6, 200_000, -307.0, 308.0), ln, f64::ln);
        check("ln near 1", uniform(7, 200_000, 0.5, 2.0), ln, f64::ln);
        let edges = [
            1.0,
            f64::MIN_POSITIVE,
            f64::MAX,
            0.707_106_781_186_547_5,
            2.0,
        ];
        check("ln edges", edges.into_iter(), ln, f64::ln);
        check(
            "log1p",
            log_spread(8, 200_000, -300.0, 300.0),
            log1p,
            f64::ln_1p,
        );
        check(
            "log1p negative",
            uniform(9, 200_000, -0.5, 0.0),
            log1p,
            f64::ln_1p,
        );
        check(
            "log1p tiny negative",
            log_spread(10, 50_000, -300.0, -1.0).map(|x| -x),
            log1p,
            f64::ln_1p,
        );
        assert_eq!(log1p(0.0), 0.0);
        assert_eq!(log1p(1e-310), 1e-310);
    }

    /// |got - want| ≤ tol · max(|want|, tiny): relative, with subnormal results compared
    /// absolutely.
    fn assert_near(got: f64, want: f64, tol: f64, what: &str) {
        let err = (got - want).abs() / want.abs().max(1e-300);
        assert!(
            err <= tol || got == want,
            "{what}: {got:e} vs {want:e} ({err:.1e})"
        );
    }

    #[test]
    fn composites_match_the_scalar_functions() {
        let mut rng = Rng::seed_from(11);
        let mut xs: Vec<f64> = (0..50_000)
            .map(|_| rng.uniform_range(-60.0, 60.0))
            .collect();
        xs.extend([
            -999.0, -745.5, -708.0, -40.0, -1e-300, 0.0, 1e-300, 40.0, 999.0, 1e6,
        ]);
        for &x in &xs {
            let (s, g) = softplus_sigmoid(x);
            let (s0, g0) = scalar::softplus_sigmoid(x);
            assert_near(s, s0, 1e-15, &format!("softplus({x})"));
            assert_near(g, g0, 1e-15, &format!("sigmoid({x})"));
        }
        for w in xs.windows(2) {
            let ((s, g), (t, h)) = softplus_sigmoid2(w[0], w[1]);
            for (got, want, what) in [
                (s, scalar::softplus_sigmoid(w[0]).0, "softplus"),
                (g, scalar::softplus_sigmoid(w[0]).1, "sigmoid"),
                (t, scalar::softplus_sigmoid(w[1]).0, "softplus"),
                (h, scalar::softplus_sigmoid(w[1]).1, "sigmoid"),
            ] {
                assert_near(got, want, 1e-15, &format!("{what} of the pair {w:?}"));
            }
        }
        let mut ys: Vec<f64> = (0..50_000).map(|_| -rng.uniform_range(0.0, 3.0)).collect();
        ys.extend((0..50_000).map(|_| -(10f64.powf(rng.uniform_range(-307.0, 6.0)))));
        ys.extend([
            -LN_2,
            -LN_2 * (1.0 + 1e-16),
            -f64::MIN_POSITIVE,
            -745.0,
            -1e300,
        ]);
        ys.push(f64::NEG_INFINITY);
        for &y in &ys {
            let (t, d) = log1mexp_with_slope(y);
            let (t0, d0) = scalar::log1mexp_with_slope(y);
            assert_near(t, t0, 1e-15, &format!("log1mexp({y})"));
            assert_near(d, d0, 1e-15, &format!("slope of log1mexp({y})"));
        }
        let mut zs: Vec<f64> = (0..50_000).map(|_| rng.uniform_range(2.0, 12.0)).collect();
        zs.extend((0..10_000).map(|_| 10f64.powf(rng.uniform_range(0.31, 12.0))));
        zs.extend([2.0, 9.0, 9.999_999_999, 10.0, 1e300]);
        for &z in &zs {
            let (p, p1) = digamma_trigamma_from_2(z);
            let (q, q1) = scalar::digamma_trigamma(z);
            // ψ crosses 0 near 1.46, and ln z - Σ 1/z_k cancels near there: absolute below 1
            // (1/z and 1/d from one division cost an ulp or two).
            assert_near(p, q, 2e-15 * q.abs().max(1.0) / q.abs(), &format!("ψ({z})"));
            assert_near(p1, q1, 2e-15, &format!("ψ'({z})"));
        }
    }
}
