//! The Parzen estimators of TPE: a weighted mixture of product kernels, one kernel per
//! observation plus a prior kernel, as Optuna 5's `_ParzenEstimator` builds them.
//!
//! Numerical dimensions work in a transformed space: log for log-scale domains, bounds widened
//! by half a step for stepped ones. Kernels are normals truncated to those bounds; a stepped
//! value's probability is the normal mass over its grid cell. Categorical kernels put
//! `prior_weight / n_kernels` on every choice plus 1 on the observed one, normalised.

use super::space::Distribution;
use crate::rng::Rng;

const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// Φ(a), the standard normal CDF.
fn ndtr(a: f64) -> f64 {
    0.5 * libm::erfc(-a / std::f64::consts::SQRT_2)
}

/// ln Φ(a), accurate far into both tails (the asymptotic series below -20).
fn log_ndtr(a: f64) -> f64 {
    if a > 6.0 {
        return -ndtr(-a);
    }
    if a > -20.0 {
        return ndtr(a).ln();
    }
    let lhs = -0.5 * a * a - (-a).ln() - LN_SQRT_2PI;
    // 1 - 1/a² + 3/a⁴ - 15/a⁶ + ...
    let (mut term, mut sum) = (1.0_f64, 1.0_f64);
    let a2 = a * a;
    for k in 1..20 {
        term *= -((2 * k - 1) as f64) / a2;
        sum += term;
        if term.abs() < 1e-17 {
            break;
        }
    }
    lhs + sum.ln()
}

/// ln(exp(lp) - exp(lq)) for lp ≥ lq.
fn log_diff(lp: f64, lq: f64) -> f64 {
    lp + (-(lq - lp).exp()).ln_1p()
}

/// ln of the standard normal mass on [a, b], stable in either tail.
pub(crate) fn log_gauss_mass(a: f64, b: f64) -> f64 {
    if b <= 0.0 {
        log_diff(log_ndtr(b), log_ndtr(a))
    } else if a > 0.0 {
        log_diff(log_ndtr(-a), log_ndtr(-b))
    } else {
        (-ndtr(a) - ndtr(-b)).ln_1p()
    }
}

/// One dimension's kernels.
#[derive(Clone, Debug)]
enum Kernels {
    /// `probs[k][c]`: kernel k's probability of choice c.
    Categorical { probs: Vec<Vec<f64>> },
    Numerical {
        mu: Vec<f64>,
        sigma: Vec<f64>,
        /// Bounds in the transformed space (log, widened by step/2).
        lo: f64,
        hi: f64,
        /// ln of each kernel's mass inside [lo, hi].
        ln_mass: Vec<f64>,
        low: f64,
        high: f64,
        step: f64,
        log: bool,
    },
}

/// A Parzen estimator over some dimensions of the space.
#[derive(Clone, Debug)]
pub struct Mixture {
    weights: Vec<f64>,
    ln_weights: Vec<f64>,
    dims: Vec<Kernels>,
}

/// Optuna's default observation weights: 1 below 25 observations, else a linear ramp from 1/n
/// to 1 over the oldest n - 25 and 1 for the newest 25.
pub fn default_weights(n: usize) -> Vec<f64> {
    if n < 25 {
        return vec![1.0; n];
    }
    let m = n - 25;
    let start = 1.0 / n as f64;
    let mut w: Vec<f64> = (0..m)
        .map(|i| {
            if m == 1 {
                start
            } else {
                start + (1.0 - start) * i as f64 / (m - 1) as f64
            }
        })
        .collect();
    w.extend(std::iter::repeat_n(1.0, 25));
    w
}

impl Mixture {
    /// `obs[i][d]`: observation i (oldest first) in internal representation, dimension d.
    pub fn new(obs: &[Vec<f64>], dists: &[&Distribution], prior_weight: f64) -> Self {
        let n = obs.len();
        let mut weights = default_weights(n);
        weights.push(if n == 0 { 1.0 } else { prior_weight });
        let total: f64 = weights.iter().sum();
        weights.iter_mut().for_each(|w| *w /= total);
        let dims = dists
            .iter()
            .enumerate()
            .map(|(d, dist)| {
                let col: Vec<f64> = obs.iter().map(|o| o[d]).collect();
                kernels(&col, dist, prior_weight)
            })
            .collect();
        Mixture {
            ln_weights: weights.iter().map(|w| w.ln()).collect(),
            weights,
            dims,
        }
    }

    /// `n` candidates in internal representation.
    pub fn sample(&self, rng: &mut Rng, n: usize) -> Vec<Vec<f64>> {
        (0..n)
            .map(|_| {
                let k = pick(&self.weights, rng.uniform());
                self.dims.iter().map(|d| sample_dim(d, k, rng)).collect()
            })
            .collect()
    }

    /// ln of the mixture density at `x` (in the transformed space, without the log Jacobian,
    /// which cancels in ln l - ln g).
    pub fn log_pdf(&self, x: &[f64]) -> f64 {
        let terms: Vec<f64> = (0..self.weights.len())
            .map(|k| {
                self.ln_weights[k]
                    + self
                        .dims
                        .iter()
                        .zip(x)
                        .map(|(d, &xi)| log_pdf_dim(d, k, xi))
                        .sum::<f64>()
            })
            .collect();
        let max = terms.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        if max == f64::NEG_INFINITY {
            return max;
        }
        max + terms.iter().map(|t| (t - max).exp()).sum::<f64>().ln()
    }
}

/// The index whose cumulative weight first exceeds `u`.
fn pick(weights: &[f64], u: f64) -> usize {
    let mut acc = 0.0;
    for (i, w) in weights.iter().enumerate() {
        acc += w;
        if u < acc {
            return i;
        }
    }
    weights.len() - 1
}

fn kernels(obs: &[f64], dist: &Distribution, prior_weight: f64) -> Kernels {
    if let Distribution::Categorical { choices } = dist {
        let c = choices.len();
        if obs.is_empty() {
            return Kernels::Categorical {
                probs: vec![vec![1.0 / c as f64; c]],
            };
        }
        let n_kernels = obs.len() + 1;
        let mut probs = vec![vec![prior_weight / n_kernels as f64; c]; n_kernels];
        for (row, &o) in probs.iter_mut().zip(obs) {
            row[o as usize] += 1.0;
        }
        for row in &mut probs {
            let s: f64 = row.iter().sum();
            if s > 0.0 {
                row.iter_mut().for_each(|p| *p /= s);
            }
        }
        return Kernels::Categorical { probs };
    }
    let (low, high, step) = dist.bounds().unwrap_or((0.0, 1.0, 0.0));
    let log = dist.is_log();
    let t = |v: f64| if log { v.ln() } else { v };
    let (lo, hi) = (t(low - step / 2.0), t(high + step / 2.0));
    let mut mu: Vec<f64> = obs.iter().map(|&o| t(o)).collect();
    let mut sigma = sigmas(&mu, lo, hi);
    mu.push(0.5 * (lo + hi));
    sigma.push(hi - lo);
    let ln_mass = mu
        .iter()
        .zip(&sigma)
        .map(|(m, s)| log_gauss_mass((lo - m) / s, (hi - m) / s))
        .collect();
    Kernels::Numerical {
        mu,
        sigma,
        lo,
        hi,
        ln_mass,
        low,
        high,
        step,
        log,
    }
}

/// Kernel widths: the distance to the farther neighbour (the bounds count as neighbours, except
/// that the outermost observations use their inner neighbour), clipped to
/// [range / min(100, n + 2), range] (the "magic clip").
fn sigmas(mu: &[f64], lo: f64, hi: f64) -> Vec<f64> {
    let n = mu.len();
    if n == 0 {
        return Vec::new();
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| mu[a].total_cmp(&mu[b]));
    let mut s = Vec::with_capacity(n + 2);
    s.push(lo);
    s.extend(order.iter().map(|&i| mu[i]));
    s.push(hi);
    let mut sorted_sigma: Vec<f64> = (1..=n)
        .map(|i| (s[i] - s[i - 1]).max(s[i + 1] - s[i]))
        .collect();
    if n >= 2 {
        sorted_sigma[0] = s[2] - s[1];
        sorted_sigma[n - 1] = s[n] - s[n - 1];
    }
    let range = hi - lo;
    let min = range / f64::min(100.0, n as f64 + 2.0);
    let mut out = vec![0.0; n];
    for (rank, &i) in order.iter().enumerate() {
        out[i] = sorted_sigma[rank].clamp(min, range);
    }
    out
}

fn sample_dim(d: &Kernels, k: usize, rng: &mut Rng) -> f64 {
    match d {
        Kernels::Categorical { probs } => pick(&probs[k], rng.uniform()) as f64,
        Kernels::Numerical {
            mu,
            sigma,
            lo,
            hi,
            low,
            high,
            step,
            log,
            ..
        } => {
            let x = truncated_normal(mu[k], sigma[k], *lo, *hi, rng);
            let x = if *log { x.exp() } else { x };
            if *step > 0.0 {
                (low + ((x - low) / step).round_ties_even() * step).clamp(*low, *high)
            } else {
                x
            }
        }
    }
}

/// A normal draw truncated to [lo, hi] by rejection. Every kernel here is centred inside the
/// bounds with a width at most the range, so at least 34 % of draws are accepted; Optuna draws
/// by inverting the CDF, which gives the same distribution.
fn truncated_normal(mu: f64, sigma: f64, lo: f64, hi: f64, rng: &mut Rng) -> f64 {
    for _ in 0..10_000 {
        let x = mu + sigma * rng.normal();
        if (lo..=hi).contains(&x) {
            return x;
        }
    }
    mu.clamp(lo, hi)
}

fn log_pdf_dim(d: &Kernels, k: usize, x: f64) -> f64 {
    match d {
        Kernels::Categorical { probs } => probs[k]
            .get(x as usize)
            .map_or(f64::NEG_INFINITY, |p| p.ln()),
        Kernels::Numerical {
            mu,
            sigma,
            lo,
            hi,
            ln_mass,
            step,
            log,
            ..
        } => {
            let t = |v: f64| if *log { v.ln() } else { v };
            let (m, s) = (mu[k], sigma[k]);
            if *step > 0.0 {
                let a = (t(x - step / 2.0) - m) / s;
                let b = (t(x + step / 2.0) - m) / s;
                log_gauss_mass(a, b) - ln_mass[k]
            } else {
                let tx = t(x);
                if tx < *lo || tx > *hi {
                    return f64::NEG_INFINITY;
                }
                let z = (tx - m) / s;
                -0.5 * z * z - LN_SQRT_2PI - s.ln() - ln_mass[k]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_tail_masses_match_scipy() {
        // Python's math.erfc (the C library's): ln(erfc(30/√2)/2) = -454.3212439563431,
        // ln(erfc(5/√2)/2) = -15.064998393988724, ln(erfc(8/√2)/2) = -35.013437159914545,
        // erfc(-1/√2)/2 - erfc(1/√2)/2 = 0.6826894921370859.
        assert!((log_ndtr(-30.0) + 454.321_243_956_343_1).abs() < 1e-9);
        assert!((log_ndtr(-5.0) + 15.064_998_393_988_724).abs() < 1e-12);
        assert!((log_gauss_mass(-1.0, 1.0).exp() - 0.682_689_492_137_085_9).abs() < 1e-14);
        assert!((log_gauss_mass(8.0, 50.0) + 35.013_437_159_914_545).abs() < 1e-9);
        assert!((log_gauss_mass(-50.0, -8.0) + 35.013_437_159_914_545).abs() < 1e-9);
    }

    #[test]
    fn weights_ramp_as_optuna() {
        assert_eq!(default_weights(3), vec![1.0; 3]);
        let w = default_weights(30);
        assert_eq!(w.len(), 30);
        // numpy.linspace(1/30, 1, 5) = [0.0333.., 0.275, 0.5166.., 0.7583.., 1.0]
        assert!((w[0] - 1.0 / 30.0).abs() < 1e-15);
        assert!((w[1] - 0.275).abs() < 1e-12);
        assert!((w[4] - 1.0).abs() < 1e-15);
        assert_eq!(default_weights(26)[0], 1.0 / 26.0);
    }

    #[test]
    fn kernel_widths_follow_neighbours_and_magic_clip() {
        // Optuna: observations [0.1, 0.2, 0.9] on [0, 1]: sorted with endpoints
        // [0, .1, .2, .9, 1]; widths max(left, right) = [.1, .7, .7], ends use the inner
        // neighbour: [.1, .7, .7]; clip to [1/5, 1] -> [.2, .7, .7].
        let s = sigmas(&[0.9, 0.1, 0.2], 0.0, 1.0);
        let want = [0.7, 0.2, 0.7];
        for (a, b) in s.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{s:?}");
        }
        // One observation: the farther bound.
        assert_eq!(sigmas(&[0.25], 0.0, 1.0), vec![0.75]);
    }

    #[test]
    fn categorical_kernels_as_optuna() {
        let d = Distribution::Categorical {
            choices: vec![1.into(), 2.into(), 3.into()],
        };
        let m = Mixture::new(&[vec![0.0], vec![2.0]], &[&d], 1.0);
        // Kernel rows: 1/3 each plus 1 on the observed one, normalised: (4/3, 1/3, 1/3)/2.
        // Weights (1, 1, prior 1)/3. p(0) = (2/3 + 1/6 + 1/3) / 3 = 7/18.
        assert!((m.log_pdf(&[0.0]).exp() - 7.0 / 18.0).abs() < 1e-12);
        assert!((m.log_pdf(&[1.0]).exp() - 4.0 / 18.0).abs() < 1e-12);
    }

    #[test]
    fn stepped_and_log_samples_land_on_the_grid_and_in_bounds() {
        let d = Distribution::Int {
            low: 1,
            high: 9,
            log: false,
            step: 2,
        };
        let l = Distribution::Float {
            low: 1e-5,
            high: 1.0,
            log: true,
            step: None,
        };
        let m = Mixture::new(&[vec![3.0, 1e-3], vec![9.0, 0.5]], &[&d, &l], 1.0);
        let mut rng = Rng::seed_from(1);
        let mut total = 0.0;
        for c in m.sample(&mut rng, 2000) {
            assert!([1.0, 3.0, 5.0, 7.0, 9.0].contains(&c[0]), "{c:?}");
            assert!((1e-5..=1.0).contains(&c[1]));
            total += m.log_pdf(&c).exp();
        }
        assert!(total.is_finite());
        // The grid masses of a stepped dimension sum to one.
        let d1 = Mixture::new(&[vec![3.0], vec![9.0]], &[&d], 1.0);
        let s: f64 = [1.0, 3.0, 5.0, 7.0, 9.0]
            .iter()
            .map(|&x| d1.log_pdf(&[x]).exp())
            .sum();
        assert!((s - 1.0).abs() < 1e-12, "{s}");
    }
}
