//! Across-seed statistics: mean, sample standard deviation, the Student-t 95% confidence
//! interval of the mean, the interquartile mean (IQM) with its stratified percentile bootstrap
//! interval, and the probability of improvement with its bootstrap interval.
//!
//! The IQM and the probability of improvement follow Agarwal et al. 2021 ("Deep RL at the edge
//! of the statistical precipice", the `rliable` library): the IQM is scipy's
//! `trim_mean(x, 0.25)`, which drops `floor(0.25 n)` values from each end; the bootstrap
//! resamples runs with replacement *within* each stratum (task), so every resample keeps each
//! task's number of runs; the interval is the percentile interval of the resampled statistic
//! (numpy's default linear quantile). Resampling draws from the project's own seeded
//! [`Rng`], so an interval is the same for the same seed.
//!
//! Everything here is a pure function of slices; an empty input gives NaN, never a panic.
//!
//! ```
//! use crane_rl::eval::stats;
//! let x = [1.0, 2.0, 3.0, 4.0];
//! assert_eq!(stats::mean(&x), 2.5);
//! let (lo, hi) = stats::ci95_mean(&x);
//! assert!(lo < 2.5 && 2.5 < hi);
//! ```

use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::rng::Rng;

/// Resamples the bootstrap draws unless a caller says otherwise (rliable uses 2000 for its
/// stratified intervals as well).
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// Seed of the bootstrap stream unless a caller says otherwise.
pub const BOOTSTRAP_SEED: u64 = 0x5EED_B007;

/// Arithmetic mean; NaN for an empty slice.
pub fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    x.iter().sum::<f64>() / x.len() as f64
}

/// Sample standard deviation (divisor n - 1, numpy's `std(ddof=1)`); NaN for fewer than two
/// values.
pub fn std(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return f64::NAN;
    }
    let m = mean(x);
    let ss: f64 = x.iter().map(|v| (v - m).powi(2)).sum();
    (ss / (x.len() - 1) as f64).sqrt()
}

/// Quantile of Student's t with `dof` degrees of freedom at probability `p` (scipy's
/// `t.ppf(p, dof)`); NaN when `p` is outside (0, 1) or `dof` is not positive.
pub fn t_ppf(p: f64, dof: f64) -> f64 {
    if !(p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    match StudentsT::new(0.0, 1.0, dof) {
        Ok(t) => t.inverse_cdf(p),
        Err(_) => f64::NAN,
    }
}

/// 95% confidence interval of the mean, `mean ± t.ppf(0.975, n-1) · std / sqrt(n)`. For n < 2
/// both bounds are NaN: one seed says nothing about the spread.
pub fn ci95_mean(x: &[f64]) -> (f64, f64) {
    let n = x.len();
    if n < 2 {
        return (f64::NAN, f64::NAN);
    }
    let half = t_ppf(0.975, (n - 1) as f64) * std(x) / (n as f64).sqrt();
    let m = mean(x);
    (m - half, m + half)
}

/// Interquartile mean: the mean of what is left after dropping `floor(0.25 n)` of the smallest
/// and of the largest values (scipy's `trim_mean(x, 0.25)`). NaN for an empty slice or when a
/// value is NaN.
pub fn iqm(x: &[f64]) -> f64 {
    if x.is_empty() || x.iter().any(|v| v.is_nan()) {
        return f64::NAN;
    }
    let mut s = x.to_vec();
    s.sort_by(f64::total_cmp);
    let cut = s.len() / 4;
    mean(&s[cut..s.len() - cut])
}

/// The `q`-quantile (0 ≤ q ≤ 1) of `x` with linear interpolation between order statistics
/// (numpy's default `percentile`, Hyndman–Fan type 7). NaN for an empty slice.
pub fn quantile(x: &[f64], q: f64) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let mut s = x.to_vec();
    s.sort_by(f64::total_cmp);
    let h = (s.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(s.len() - 1);
    s[lo] + (h - lo as f64) * (s[hi] - s[lo])
}

/// Probability of improvement P(X > Y): the Mann–Whitney U statistic of `x` against `y`
/// divided by n·m, a tie counting one half. NaN when either side is empty.
pub fn prob_improvement(x: &[f64], y: &[f64]) -> f64 {
    if x.is_empty() || y.is_empty() {
        return f64::NAN;
    }
    let mut u = 0.0;
    for a in x {
        for b in y {
            u += if a > b {
                1.0
            } else if a == b {
                0.5
            } else {
                0.0
            };
        }
    }
    u / (x.len() * y.len()) as f64
}

/// Probability of improvement over several tasks: the mean over strata of
/// [`prob_improvement`]`(x[k], y[k])` (rliable's average over tasks).
pub fn prob_improvement_strata(x: &[Vec<f64>], y: &[Vec<f64>]) -> f64 {
    if x.is_empty() || x.len() != y.len() {
        return f64::NAN;
    }
    let p: Vec<f64> = x
        .iter()
        .zip(y)
        .map(|(a, b)| prob_improvement(a, b))
        .collect();
    mean(&p)
}

/// One stratified resample: each stratum replaced by as many draws, with replacement, from
/// itself.
fn resample(strata: &[Vec<f64>], rng: &mut Rng) -> Vec<Vec<f64>> {
    strata
        .iter()
        .map(|s| (0..s.len()).map(|_| s[rng.below(s.len())]).collect())
        .collect()
}

/// A 95% percentile interval (2.5% and 97.5% quantiles) of the bootstrap replicates.
fn percentile_interval(reps: &[f64]) -> (f64, f64) {
    if reps.iter().any(|v| v.is_nan()) {
        return (f64::NAN, f64::NAN);
    }
    (quantile(reps, 0.025), quantile(reps, 0.975))
}

/// `b` replicates of `stat` on stratified resamples of `strata`, drawn from `Rng::seed_from(seed)`.
pub fn bootstrap_replicates(
    strata: &[Vec<f64>],
    stat: &dyn Fn(&[Vec<f64>]) -> f64,
    b: usize,
    seed: u64,
) -> Vec<f64> {
    let mut rng = Rng::seed_from(seed);
    (0..b).map(|_| stat(&resample(strata, &mut rng))).collect()
}

/// IQM of all runs of all strata pooled (rliable's aggregate IQM).
pub fn iqm_strata(strata: &[Vec<f64>]) -> f64 {
    let all: Vec<f64> = strata.iter().flatten().copied().collect();
    iqm(&all)
}

/// Stratified percentile bootstrap 95% interval of the pooled IQM ([`iqm_strata`]), `b`
/// resamples seeded by `seed`. NaN bounds when a stratum is empty or there are none.
pub fn iqm_ci95(strata: &[Vec<f64>], b: usize, seed: u64) -> (f64, f64) {
    if strata.is_empty() || strata.iter().any(|s| s.is_empty()) || b == 0 {
        return (f64::NAN, f64::NAN);
    }
    percentile_interval(&bootstrap_replicates(strata, &iqm_strata, b, seed))
}

/// Stratified percentile bootstrap 95% interval of [`prob_improvement_strata`]: the runs of
/// `x` and of `y` are resampled independently within each stratum, `b` times, from one stream
/// seeded by `seed`.
pub fn prob_improvement_ci95(x: &[Vec<f64>], y: &[Vec<f64>], b: usize, seed: u64) -> (f64, f64) {
    let empty = |s: &[Vec<f64>]| s.is_empty() || s.iter().any(|v| v.is_empty());
    if empty(x) || empty(y) || x.len() != y.len() || b == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mut rng = Rng::seed_from(seed);
    let reps: Vec<f64> = (0..b)
        .map(|_| {
            let rx = resample(x, &mut rng);
            let ry = resample(y, &mut rng);
            prob_improvement_strata(&rx, &ry)
        })
        .collect();
    percentile_interval(&reps)
}

/// The across-seed summary of one metric, as summary.csv and the report tables print it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    /// Values that entered (NaNs, e.g. the completion time of a seed with no success, are
    /// left out).
    pub n: usize,
    pub mean: f64,
    pub std: f64,
    pub ci95_low: f64,
    pub ci95_high: f64,
    pub iqm: f64,
    pub iqm_low: f64,
    pub iqm_high: f64,
}

/// [`Summary`] of the non-NaN values of `x` (one value per seed, one stratum): mean, sample
/// std, Student-t 95% CI, IQM with its percentile bootstrap interval over
/// [`BOOTSTRAP_RESAMPLES`] resamples seeded by [`BOOTSTRAP_SEED`]. Every writer of these
/// numbers calls this function, so summary.csv and the report agree.
pub fn summarize(x: &[f64]) -> Summary {
    let v: Vec<f64> = x.iter().copied().filter(|v| !v.is_nan()).collect();
    let (ci95_low, ci95_high) = ci95_mean(&v);
    let strata = [v];
    let (iqm_low, iqm_high) = iqm_ci95(&strata, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED);
    let v = &strata[0];
    Summary {
        n: v.len(),
        mean: mean(v),
        std: std(v),
        ci95_low,
        ci95_high,
        iqm: iqm(v),
        iqm_low,
        iqm_high,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // The fixed inputs of the scipy references below.
    const X: [f64; 10] = [
        244.9, 231.2, 250.3, 198.7, 262.1, 240.0, 255.5, 143.0, 238.4, 249.9,
    ];
    const Y: [f64; 7] = [219.8, 233.0, 205.1, 240.0, 190.2, 226.7, 240.0];

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1.0)
    }

    #[test]
    fn mean_std_match_numpy() {
        // X.mean(), X.std(ddof=1) with numpy 2.4.6 -> 231.4, 35.60876920709904
        assert!(close(mean(&X), 231.4, 1e-14));
        assert!(close(std(&X), 35.60876920709904, 1e-13));
        assert!(mean(&[]).is_nan());
        assert!(std(&[3.0]).is_nan());
    }

    #[test]
    fn t_quantiles_match_scipy() {
        // scipy 1.17.1: [stats.t.ppf(p, d) for p, d in
        //   [(0.975, 1), (0.975, 2), (0.975, 9), (0.975, 24), (0.025, 9), (0.995, 4), (0.6, 3.5)]]
        let cases = [
            (0.975, 1.0, 12.706204736174694),
            (0.975, 2.0, 4.302652729749462),
            (0.975, 9.0, 2.262157162798205),
            (0.975, 24.0, 2.0638985616280245),
            (0.025, 9.0, -2.2621571627982053),
            (0.995, 4.0, 4.604094871349992),
            (0.6, 3.5, 0.27326545405577973),
        ];
        for (p, d, want) in cases {
            let got = t_ppf(p, d);
            assert!(
                close(got, want, 1e-9),
                "t.ppf({p}, {d}) = {got}, scipy {want}"
            );
        }
        assert!(t_ppf(1.0, 3.0).is_nan());
        assert!(t_ppf(0.5, 0.0).is_nan());
    }

    #[test]
    fn ci95_matches_scipy_t_interval() {
        // stats.t.interval(0.95, len(X)-1, loc=X.mean(), scale=stats.sem(X))
        //   -> (205.92702103458618, 256.87297896541384); the same for Y
        //   -> (204.84215243855792, 239.38641899001348)
        let (lo, hi) = ci95_mean(&X);
        assert!(close(lo, 205.92702103458618, 1e-10) && close(hi, 256.87297896541384, 1e-10));
        let (lo, hi) = ci95_mean(&Y);
        assert!(close(lo, 204.84215243855792, 1e-10) && close(hi, 239.38641899001348, 1e-10));
        let (lo, hi) = ci95_mean(&[5.0]);
        assert!(lo.is_nan() && hi.is_nan());
    }

    #[test]
    fn iqm_matches_scipy_trim_mean() {
        // [stats.trim_mean(X[:n], 0.25) for n in (1, 2, 3, 4, 5, 7, 10)], stats.trim_mean(Y, 0.25):
        // n = 1..3 cut nothing (int(0.25 n) = 0), n = 4..7 cut one from each end, 10 cuts two.
        let cases = [
            (1, 244.9),
            (2, 238.05),
            (3, 242.13333333333335),
            (4, 238.05),
            (5, 242.13333333333335),
            (7, 244.38000000000002),
            (10, 242.45000000000002),
        ];
        for (n, want) in cases {
            assert!(
                close(iqm(&X[..n]), want, 1e-13),
                "n = {n}: {}",
                iqm(&X[..n])
            );
        }
        assert!(close(iqm(&Y), 224.92, 1e-13));
        assert!(iqm(&[]).is_nan());
    }

    #[test]
    fn quantile_matches_numpy_percentile() {
        // np.percentile(X, 2.5), np.percentile(X, 97.5), np.percentile(Y, 50)
        //   -> 155.5325, 260.615, 226.7
        assert!(close(quantile(&X, 0.025), 155.5325, 1e-12));
        assert!(close(quantile(&X, 0.975), 260.615, 1e-12));
        assert!(close(quantile(&Y, 0.5), 226.7, 1e-12));
    }

    #[test]
    fn prob_improvement_matches_mann_whitney() {
        // X and Y share the value 240.0 (one tie in X, two in Y).
        // u = stats.mannwhitneyu(X, Y); u.statistic / (10 * 7) -> 51.0 / 70 = 0.7285714285714285
        // stats.mannwhitneyu(Y, X).statistic -> 19.0, 19 / 70 = 0.2714285714285714
        assert!(close(prob_improvement(&X, &Y), 0.7285714285714285, 1e-14));
        assert!(close(prob_improvement(&Y, &X), 0.2714285714285714, 1e-14));
        assert_eq!(prob_improvement(&[1.0], &[1.0]), 0.5);
        assert!(prob_improvement(&[], &Y).is_nan());
    }

    #[test]
    fn bootstrap_is_deterministic_for_a_seed_and_brackets_the_estimate() {
        let strata = vec![X.to_vec(), Y.to_vec()];
        let a = iqm_ci95(&strata, 500, 7);
        assert_eq!(a, iqm_ci95(&strata, 500, 7));
        assert_ne!(a, iqm_ci95(&strata, 500, 8));
        let point = iqm_strata(&strata);
        assert!(a.0 < point && point < a.1, "{a:?} vs {point}");
        let p = prob_improvement_ci95(&[X.to_vec()], &[Y.to_vec()], 500, 7);
        assert_eq!(
            p,
            prob_improvement_ci95(&[X.to_vec()], &[Y.to_vec()], 500, 7)
        );
        assert!(
            p.0 < 0.7285714285714285 && 0.7285714285714285 < p.1,
            "{p:?}"
        );
        assert!(p.0 >= 0.0 && p.1 <= 1.0);
        assert!(iqm_ci95(&[vec![]], 100, 1).0.is_nan());
    }

    #[test]
    fn summarize_drops_nan_and_matches_the_parts() {
        let mut x = X.to_vec();
        x.push(f64::NAN);
        let s = summarize(&x);
        assert_eq!(s.n, 10);
        assert_eq!((s.mean, s.std, s.iqm), (mean(&X), std(&X), iqm(&X)));
        assert_eq!((s.ci95_low, s.ci95_high), ci95_mean(&X));
        let ci = iqm_ci95(&[X.to_vec()], BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED);
        assert_eq!((s.iqm_low, s.iqm_high), ci);
        let one = summarize(&[3.0]);
        assert_eq!((one.n, one.mean, one.iqm), (1, 3.0, 3.0));
        assert!(one.std.is_nan() && one.ci95_low.is_nan());
        assert_eq!((one.iqm_low, one.iqm_high), (3.0, 3.0));
        assert_eq!(summarize(&[]).n, 0);
    }

    #[test]
    fn resampling_stays_within_each_stratum() {
        // Stratum sizes 3 and 5 with values far apart: a resample that mixed strata would move
        // the pooled mean past these bounds; a stratified one keeps 3 lows and 5 highs.
        let strata = vec![vec![0.0, 0.5, 1.0], vec![100.0, 100.5, 101.0, 100.2, 100.7]];
        let reps = bootstrap_replicates(&strata, &|s| mean(&s.concat()), 300, 3);
        for r in reps {
            assert!((500.0 / 8.0..=508.0 / 8.0).contains(&r), "{r}");
        }
    }

    /// A 95% interval of stratified samples from a bootstrap seed.
    type Interval = dyn Fn(&[Vec<f64>], u64) -> (f64, f64);

    /// Fraction of `reps` samples of size `n` whose 95% interval contains `truth`.
    fn coverage(
        reps: usize,
        n: usize,
        truth: f64,
        draw: &dyn Fn(&mut Rng) -> f64,
        interval: &Interval,
    ) -> f64 {
        let mut rng = Rng::seed_from(2021);
        let mut hit = 0;
        for r in 0..reps {
            let sample: Vec<f64> = (0..n).map(|_| draw(&mut rng)).collect();
            let (lo, hi) = interval(&[sample], r as u64);
            hit += usize::from(lo <= truth && truth <= hi);
        }
        hit as f64 / reps as f64
    }

    #[test]
    fn bootstrap_covers_true_mean_and_iqm_at_about_the_nominal_rate() {
        // The percentile interval of the mean of N(10, 2^2) samples of 20.
        let mean_ci = |s: &[Vec<f64>], seed| {
            percentile_interval(&bootstrap_replicates(s, &|r| mean(&r[0]), 400, seed))
        };
        let c = coverage(200, 20, 10.0, &|r| 10.0 + 2.0 * r.normal(), &mean_ci);
        assert!((0.88..=0.99).contains(&c), "mean coverage {c}");
        // The IQM interval on a skewed population, Exp(1), whose interquartile mean is
        // 2 * integral of x e^-x over [ln 4/3, ln 4]; scipy:
        // integrate.quad(lambda x: x*np.exp(-x), *stats.expon.ppf([.25, .75]))[0] / 0.5
        //   -> 0.7383759281177261
        let iqm_ci = |s: &[Vec<f64>], seed| iqm_ci95(s, 400, seed);
        let c = coverage(
            200,
            20,
            0.7383759281177261,
            &|r| -r.uniform_open().ln(),
            &iqm_ci,
        );
        assert!((0.88..=0.99).contains(&c), "IQM coverage {c}");
    }
}
