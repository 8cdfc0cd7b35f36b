//! The Tree-structured Parzen Estimator, as Optuna 5's TPESampler (single objective).
//!
//! After `n_startup_trials` complete or pruned trials sampled at random, the finished trials are
//! split into a good group of γ(n) = min(⌈0.1 n⌉, 25) and the rest; each group becomes a
//! Parzen mixture ([`super::parzen::Mixture`]), 24 candidates are drawn from the good one l(x)
//! and the one maximising ln l(x) - ln g(x) is proposed. Pruned trials fill the good group
//! only when fewer complete trials than γ(n) exist, the ones that got furthest first. With
//! the constant liar, trials still running join the bad group, so parallel workers spread out.
//! Multivariate (Optuna 5's default) draws all dimensions of a candidate from one kernel;
//! otherwise each parameter is sampled on its own.

use super::parzen::Mixture;
use super::space::{Direction, Distribution, Param, TuneConfig};
use crate::rng::Rng;

/// A trial's state as the sampler sees it (failed and waiting trials are left out).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seen {
    Complete,
    Pruned,
    Running,
}

/// A past or running trial.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    pub number: u64,
    pub state: Seen,
    /// The objective of a complete trial.
    pub value: f64,
    /// The last reported (step, value), used to rank pruned trials.
    pub last_intermediate: Option<(u64, f64)>,
    /// Internal values, `None` where the trial lacks the parameter.
    pub params: Vec<Option<f64>>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct TpeSampler {
    pub direction: Direction,
    pub n_startup_trials: usize,
    pub n_ei_candidates: usize,
    pub multivariate: bool,
    pub constant_liar: bool,
    pub prior_weight: f64,
}

/// Optuna's default γ.
pub fn gamma(n: usize) -> usize {
    n.div_ceil(10).min(25)
}

impl TpeSampler {
    pub fn new(t: &TuneConfig) -> Self {
        TpeSampler {
            direction: t.direction,
            n_startup_trials: t.n_startup_trials,
            n_ei_candidates: t.n_ei_candidates,
            multivariate: t.multivariate,
            constant_liar: t.constant_liar,
            prior_weight: 1.0,
        }
    }

    /// A new point for a trial, given every other trial of the study.
    pub fn sample(&self, space: &[Param], history: &[Observation], rng: &mut Rng) -> Vec<f64> {
        let finished = history.iter().filter(|o| o.state != Seen::Running).count();
        if finished < self.n_startup_trials {
            return super::random::sample(space, rng);
        }
        let used: Vec<&Observation> = history
            .iter()
            .filter(|o| self.constant_liar || o.state != Seen::Running)
            .collect();
        let (below, above) = self.split(&used, gamma(finished));
        if self.multivariate {
            let all: Vec<usize> = (0..space.len()).collect();
            self.sample_dims(space, &all, &below, &above, rng)
        } else {
            (0..space.len())
                .map(|d| self.sample_dims(space, &[d], &below, &above, rng)[0])
                .collect()
        }
    }

    /// The good and the bad group, each in trial-number order.
    fn split<'a>(
        &self,
        trials: &[&'a Observation],
        n_below: usize,
    ) -> (Vec<&'a Observation>, Vec<&'a Observation>) {
        let by = |s: Seen| trials.iter().copied().filter(move |o| o.state == s);
        let mut complete: Vec<&Observation> = by(Seen::Complete).collect();
        let sign = match self.direction {
            Direction::Minimize => 1.0,
            Direction::Maximize => -1.0,
        };
        complete.sort_by(|a, b| (sign * a.value).total_cmp(&(sign * b.value)));
        let k = n_below.min(complete.len());
        let mut below: Vec<&Observation> = complete[..k].to_vec();
        let mut above: Vec<&Observation> = complete[k..].to_vec();
        // Pruned trials: furthest step first, then best last value (NaN last).
        let score = |o: &Observation| match o.last_intermediate {
            Some((step, v)) if v.is_nan() => (-(step as f64), f64::INFINITY),
            Some((step, v)) => (-(step as f64), sign * v),
            None => (1.0, 0.0),
        };
        let mut pruned: Vec<&Observation> = by(Seen::Pruned).collect();
        pruned.sort_by(|a, b| {
            let (sa, sb) = (score(a), score(b));
            sa.0.total_cmp(&sb.0).then(sa.1.total_cmp(&sb.1))
        });
        let kp = (n_below - k).min(pruned.len());
        below.extend_from_slice(&pruned[..kp]);
        above.extend_from_slice(&pruned[kp..]);
        above.extend(by(Seen::Running));
        below.sort_by_key(|o| o.number);
        above.sort_by_key(|o| o.number);
        (below, above)
    }

    /// Samples the dimensions `dims` jointly: candidates from l, the best by ln l - ln g.
    fn sample_dims(
        &self,
        space: &[Param],
        dims: &[usize],
        below: &[&Observation],
        above: &[&Observation],
        rng: &mut Rng,
    ) -> Vec<f64> {
        let dists: Vec<&Distribution> = dims.iter().map(|&d| &space[d].dist).collect();
        let obs = |group: &[&Observation]| -> Vec<Vec<f64>> {
            group
                .iter()
                .filter_map(|o| {
                    dims.iter()
                        .map(|&d| o.params.get(d).copied().flatten())
                        .collect::<Option<Vec<f64>>>()
                })
                .filter(|x| x.iter().zip(&dists).all(|(v, d)| d.contains(*v)))
                .collect()
        };
        let l = Mixture::new(&obs(below), &dists, self.prior_weight);
        let g = Mixture::new(&obs(above), &dists, self.prior_weight);
        let candidates = l.sample(rng, self.n_ei_candidates);
        let mut best = 0;
        let mut best_acq = f64::NEG_INFINITY;
        for (i, c) in candidates.iter().enumerate() {
            let acq = l.log_pdf(c) - g.log_pdf(c);
            // np.argmax: the first maximum; NaN counts as the maximum.
            if acq > best_acq || (acq.is_nan() && !best_acq.is_nan()) {
                best = i;
                best_acq = acq;
            }
        }
        candidates.into_iter().nth(best).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests;
