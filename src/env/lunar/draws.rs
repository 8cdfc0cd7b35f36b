//! Where the environment's random numbers come from.
//!
//! Every random number the lander uses is one `uniform(lo, hi)` call, in Gymnasium's order
//! (12 terrain heights, the initial force x then y, the wind and torque indices if wind is on,
//! then two dispersions per step including the one inside reset). Replaying a recorded
//! Gymnasium episode is then a list of those values handed back in order.

use crate::env::EnvError;
use crate::rng::Rng;

/// The source of the lander's random draws.
#[derive(Clone, Debug)]
pub enum Draws {
    /// Fresh draws from the project's seeded generator.
    Seeded(Rng),
    /// Values recorded elsewhere (e.g. from Gymnasium), returned verbatim in order; each is
    /// already in the units of its call (`uniform(0, H/2)` returns a height in metres).
    Recorded { values: Vec<f64>, next: usize },
}

impl Draws {
    pub fn recorded(values: Vec<f64>) -> Self {
        Draws::Recorded { values, next: 0 }
    }

    /// Reseeds a seeded source; a recorded one ignores seeds (its values are the episode).
    pub(crate) fn reseed(&mut self, seed: u64) {
        if let Draws::Seeded(rng) = self {
            *rng = Rng::seed_from(seed);
        }
    }

    /// One draw uniform in `[lo, hi)`.
    #[inline]
    pub(crate) fn uniform(&mut self, lo: f64, hi: f64) -> Result<f64, EnvError> {
        match self {
            Draws::Seeded(rng) => Ok(rng.uniform_range(lo, hi)),
            Draws::Recorded { values, next } => {
                let v = values.get(*next).copied().ok_or_else(|| {
                    EnvError::Config(format!(
                        "the recorded draws ran out after {} values",
                        values.len()
                    ))
                })?;
                *next += 1;
                Ok(v)
            }
        }
    }

    /// An integer uniform in `lo..hi` (numpy's `integers(lo, hi)`).
    pub(crate) fn integer(&mut self, lo: i64, hi: i64) -> Result<i64, EnvError> {
        Ok(self.uniform(lo as f64, hi as f64)?.floor() as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recorded_draws_come_back_in_order_then_run_out() {
        let mut d = Draws::recorded(vec![0.5, -0.25]);
        assert_eq!(d.uniform(-1.0, 1.0), Ok(0.5));
        assert_eq!(d.uniform(0.0, 6.0), Ok(-0.25));
        assert!(d.uniform(0.0, 1.0).is_err());
    }

    #[test]
    fn seeded_draws_stay_in_range_and_repeat_after_reseed() {
        let mut d = Draws::Seeded(Rng::seed_from(1));
        let a: Vec<f64> = (0..100).map(|_| d.uniform(-2.0, 3.0).unwrap()).collect();
        assert!(a.iter().all(|v| (-2.0..3.0).contains(v)));
        d.reseed(1);
        let b: Vec<f64> = (0..100).map(|_| d.uniform(-2.0, 3.0).unwrap()).collect();
        assert_eq!(a, b);
        let i = d.integer(-9999, 9999).unwrap();
        assert!((-9999..9999).contains(&i));
    }
}
