//! The project's own seeded random number generator.
//!
//! candle's CPU RNG cannot be seeded, so every random draw in crane-rl (environment resets,
//! dispersions, policy sampling, minibatch shuffling, weight initialisation) comes from a
//! [`Rng`]: xoshiro256++ seeded through SplitMix64. Its whole state is four words, which a
//! checkpoint stores, so a resumed run continues the same stream.
//!
//! ```
//! use crane_rl::rng::Rng;
//! use rand::RngExt;
//! let mut a = Rng::seed_from(7);
//! let mut b = Rng::seed_from(7);
//! assert_eq!(a.random::<u64>(), b.random::<u64>());
//! ```

use std::convert::Infallible;

/// xoshiro256++ (Blackman & Vigna), a small fast generator with a 2^256 - 1 period.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rng {
    s: [u64; 4],
}

/// One step of SplitMix64, used to expand a seed and to derive child seeds.
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed derived deterministically from a parent seed and a stream index (env i of a run,
/// evaluation episode j, ...). Distinct indices give statistically independent streams.
/// The top 53 bits of `bits` as a point of (0, 1): the cell centre `(k + 0.5) / 2^53`. The last
/// cell's centre rounds to exactly 1.0 in f64, so it is pulled down to the largest double
/// below 1 (every other value is unchanged).
#[inline]
pub fn open_unit(bits: u64) -> f64 {
    const BELOW_ONE: f64 = 1.0 - f64::EPSILON / 2.0;
    (((bits >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)).min(BELOW_ONE)
}

pub fn derive_seed(parent: u64, index: u64) -> u64 {
    let mut s = parent ^ index.wrapping_mul(0xD1B5_4A32_D192_ED03);
    splitmix64(&mut s);
    splitmix64(&mut s)
}

impl Rng {
    /// A generator whose whole stream is fixed by `seed`.
    pub fn seed_from(seed: u64) -> Self {
        let mut sm = seed;
        let s = [
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
        ];
        Rng { s }
    }

    /// The full state, for checkpoints.
    pub fn state(&self) -> [u64; 4] {
        self.s
    }

    /// Restores a state taken with [`Rng::state`]. An all-zero state is invalid for xoshiro and
    /// is refused.
    pub fn from_state(s: [u64; 4]) -> Option<Self> {
        if s == [0; 4] {
            None
        } else {
            Some(Rng { s })
        }
    }

    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in (0, 1): never 0, so `ln u` is finite, and never 1, so `ln(1 - u)` is too.
    #[inline]
    pub fn uniform_open(&mut self) -> f64 {
        open_unit(self.next_u64())
    }

    /// Uniform in [lo, hi).
    #[inline]
    pub fn uniform_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// A standard normal draw (polar Box–Muller without caching, so the stream position depends
    /// only on the number of calls).
    pub fn normal(&mut self) -> f64 {
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                return u * (-2.0 * s.ln() / s).sqrt();
            }
        }
    }

    /// ln of a Gamma(shape, 1) draw, by Marsaglia–Tsang; for shape < 1 the boost
    /// `G(a) = G(a+1) U^{1/a}` is applied in log space so tiny shapes do not underflow.
    pub fn ln_gamma_draw(&mut self, shape: f64) -> f64 {
        if shape < 1.0 {
            let ln_u = self.uniform_open().ln();
            return self.ln_gamma_draw(shape + 1.0) + ln_u / shape;
        }
        let d = shape - 1.0 / 3.0;
        let c = 1.0 / (9.0 * d).sqrt();
        loop {
            let x = self.normal();
            let v = 1.0 + c * x;
            if v <= 0.0 {
                continue;
            }
            let v3 = v * v * v;
            let u = self.uniform_open();
            if u.ln() < 0.5 * x * x + d - d * v3 + d * v3.ln() {
                return d.ln() + v3.ln();
            }
        }
    }

    /// A uniform index in 0..n (Lemire's multiply-shift; n > 0).
    #[inline]
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, xs: &mut [T]) {
        for i in (1..xs.len()).rev() {
            let j = self.below(i + 1);
            xs.swap(i, j);
        }
    }
}

impl rand_core::TryRng for Rng {
    type Error = Infallible;
    fn try_next_u32(&mut self) -> Result<u32, Infallible> {
        Ok((self.next_u64() >> 32) as u32)
    }
    fn try_next_u64(&mut self) -> Result<u64, Infallible> {
        Ok(self.next_u64())
    }
    fn try_fill_bytes(&mut self, dst: &mut [u8]) -> Result<(), Infallible> {
        for chunk in dst.chunks_mut(8) {
            let w = self.next_u64().to_le_bytes();
            chunk.copy_from_slice(&w[..chunk.len()]);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_stream() {
        // xoshiro256++ reference: state [1, 2, 3, 4] gives 41943041, 58720359, 3588806011781223.
        let mut r = Rng::from_state([1, 2, 3, 4]).unwrap();
        assert_eq!(r.next_u64(), 41943041);
        assert_eq!(r.next_u64(), 58720359);
        assert_eq!(r.next_u64(), 3588806011781223);
    }

    #[test]
    fn same_seed_same_stream_and_state_roundtrip() {
        let mut a = Rng::seed_from(42);
        let mut b = Rng::seed_from(42);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let mut c = Rng::from_state(a.state()).unwrap();
        assert_eq!(a.uniform(), c.uniform());
        assert_ne!(Rng::seed_from(1).next_u64(), Rng::seed_from(2).next_u64());
        assert!(Rng::from_state([0; 4]).is_none());
    }

    #[test]
    fn moments_of_normal_and_gamma() {
        let mut r = Rng::seed_from(3);
        let n = 200_000;
        let (mut m, mut v) = (0.0, 0.0);
        for _ in 0..n {
            let x = r.normal();
            m += x;
            v += x * x;
        }
        m /= n as f64;
        v = v / n as f64 - m * m;
        assert!(m.abs() < 0.01, "normal mean {m}");
        assert!((v - 1.0).abs() < 0.01, "normal var {v}");
        for &k in &[0.3, 1.0, 2.5, 40.0] {
            let mut s = 0.0;
            for _ in 0..n {
                s += r.ln_gamma_draw(k).exp();
            }
            let mean = s / n as f64;
            assert!(
                (mean - k).abs() < 0.02 * k.max(1.0),
                "gamma({k}) mean {mean}"
            );
        }
    }

    #[test]
    fn uniform_open_never_reaches_either_end() {
        for bits in [0, 1, 1 << 11, u64::MAX - (1 << 11), u64::MAX - 1, u64::MAX] {
            let u = open_unit(bits);
            assert!(u > 0.0 && u < 1.0, "bits {bits:#x} gave {u}");
            assert!((1.0 - u).ln().is_finite() && u.ln().is_finite());
        }
        // Unchanged below the top cell: the stream's values are what they always were.
        assert_eq!(open_unit(1 << 11), 1.5 / (1u64 << 53) as f64);
    }
}
