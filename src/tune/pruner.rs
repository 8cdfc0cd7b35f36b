//! Median pruning, as Optuna's MedianPruner (its PercentilePruner at 50).
//!
//! A trial reports an intermediate value per validation evaluation (step 1, 2, ...). Once
//! `n_startup_trials` trials are complete, from step `n_warmup_steps` on and at every
//! `interval_steps`-th step after it, the trial is stopped when its best value so far is worse
//! than the median of the complete trials' values at the same step (with at least
//! `n_min_trials` of them reporting that step). A trial whose values are all NaN is pruned.

use std::collections::BTreeMap;

use super::space::{Direction, PrunerConfig};

/// Intermediate values of one trial, by step.
pub type Curve = BTreeMap<u64, f64>;

#[derive(Clone, Debug, PartialEq)]
pub struct MedianPruner {
    pub direction: Direction,
    pub n_startup_trials: usize,
    pub n_warmup_steps: u64,
    pub interval_steps: u64,
    pub n_min_trials: usize,
}

/// RL-zoo's warm-up: a third of the run's evaluations.
pub fn default_warmup(n_evaluations: u64) -> u64 {
    n_evaluations / 3
}

impl MedianPruner {
    pub fn new(c: &PrunerConfig, direction: Direction, n_evaluations: u64) -> Self {
        MedianPruner {
            direction,
            n_startup_trials: c.n_startup_trials,
            n_warmup_steps: c
                .n_warmup_steps
                .unwrap_or_else(|| default_warmup(n_evaluations)),
            interval_steps: c.interval_steps.max(1),
            n_min_trials: c.n_min_trials.max(1),
        }
    }

    /// Whether the trial with intermediate values `mine` should stop now, given the
    /// intermediate values of the study's complete trials.
    pub fn should_prune(&self, completed: &[&Curve], mine: &Curve) -> bool {
        if completed.is_empty() || completed.len() < self.n_startup_trials {
            return false;
        }
        let Some((&step, _)) = mine.last_key_value() else {
            return false;
        };
        if step < self.n_warmup_steps {
            return false;
        }
        if !self.first_in_interval(step, mine) {
            return false;
        }
        let finite: Vec<f64> = mine.values().copied().filter(|v| !v.is_nan()).collect();
        if finite.is_empty() {
            return true;
        }
        let best = match self.direction {
            Direction::Maximize => finite.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            Direction::Minimize => finite.iter().cloned().fold(f64::INFINITY, f64::min),
        };
        let at_step: Vec<f64> = completed
            .iter()
            .filter_map(|c| c.get(&step).copied())
            .collect();
        if at_step.len() < self.n_min_trials {
            return false;
        }
        let Some(median) = median(&at_step) else {
            return false;
        };
        self.direction.better(median, best)
    }

    /// True when no earlier report falls in the current pruning interval (Optuna checks each
    /// interval once, at its first reported step).
    fn first_in_interval(&self, step: u64, mine: &Curve) -> bool {
        let w = self.n_warmup_steps;
        let nearest_lower = (step - w) / self.interval_steps * self.interval_steps + w;
        let second_last = mine.keys().rev().find(|&&s| s != step).copied();
        second_last.is_none_or(|s| s < nearest_lower)
    }
}

/// The median of the non-NaN values (numpy's nanpercentile at 50), `None` if there are none.
pub fn median(xs: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(v: &[(u64, f64)]) -> Curve {
        v.iter().copied().collect()
    }

    fn pruner(startup: usize, warmup: u64, interval: u64) -> MedianPruner {
        MedianPruner {
            direction: Direction::Maximize,
            n_startup_trials: startup,
            n_warmup_steps: warmup,
            interval_steps: interval,
            n_min_trials: 1,
        }
    }

    #[test]
    fn prunes_below_the_median_at_the_same_step() {
        // Complete trials at step 2: 10, 20, 30, 40 -> median 25.
        let done: Vec<Curve> = [10.0, 20.0, 30.0, 40.0]
            .iter()
            .map(|&v| curve(&[(1, 0.0), (2, v)]))
            .collect();
        let refs: Vec<&Curve> = done.iter().collect();
        let p = pruner(4, 0, 1);
        // Best so far 24 < 25: pruned; 26: kept; best-so-far uses earlier steps too.
        assert!(p.should_prune(&refs, &curve(&[(1, 5.0), (2, 24.0)])));
        assert!(!p.should_prune(&refs, &curve(&[(1, 5.0), (2, 26.0)])));
        assert!(!p.should_prune(&refs, &curve(&[(1, 27.0), (2, 3.0)])));
        // Minimising, the same numbers flip.
        let q = MedianPruner {
            direction: Direction::Minimize,
            ..p.clone()
        };
        assert!(!q.should_prune(&refs, &curve(&[(2, 24.0)])));
        assert!(q.should_prune(&refs, &curve(&[(2, 26.0)])));
        // All NaN: pruned. No complete trial reported this step: kept.
        assert!(p.should_prune(&refs, &curve(&[(2, f64::NAN)])));
        assert!(!p.should_prune(&refs, &curve(&[(3, -100.0)])));
    }

    #[test]
    fn startup_warmup_and_interval() {
        let done: Vec<Curve> = (0..5)
            .map(|i| (1..=9).map(|s| (s, 10.0 + i as f64)).collect())
            .collect();
        let refs: Vec<&Curve> = done.iter().collect();
        let bad = |last: u64| -> Curve { (1..=last).map(|s| (s, 0.0)).collect() };
        // 5 complete, n_startup 6: never.
        assert!(!pruner(6, 0, 1).should_prune(&refs, &bad(4)));
        // Warm-up 3: steps 1, 2 are free, step 3 prunes.
        let p = pruner(5, 3, 1);
        assert!(!p.should_prune(&refs, &bad(2)));
        assert!(p.should_prune(&refs, &bad(3)));
        // Interval 3 after warm-up 3: checks at steps 3, 6, 9; a trial reporting every step
        // is checked at 3 and 6 but not at 4, 5 or 7.
        let p = pruner(5, 3, 3);
        let checked: Vec<u64> = (1..=8)
            .filter(|&s| p.should_prune(&refs, &bad(s)))
            .collect();
        assert_eq!(checked, [3, 6]);
        // A trial that skipped step 6 is checked at its first report in that interval, 7.
        let mut c = bad(5);
        c.insert(7, 0.0);
        assert!(p.should_prune(&refs, &c));
        assert_eq!(default_warmup(10), 3);
        assert_eq!(median(&[3.0, f64::NAN, 1.0, 2.0]), Some(2.0));
    }
}
