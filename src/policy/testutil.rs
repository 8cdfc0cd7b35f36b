//! Shared checks for the distribution tests: quadrature references, finite differences, a
//! Kolmogorov–Smirnov test and grids of extreme parameters.

use candle_core::{Device, Tensor, Var};

use super::quadrature::integrate;
use super::ActionDistribution;
use crate::rng::Rng;

/// α and β values the grids cover, up to 1000.
pub const GRID: &[f64] = &[1.0, 1.5, 2.0, 5.0, 50.0, 1000.0];

/// A `[1, 1]` f64 tensor.
pub fn t(v: f64) -> Tensor {
    Tensor::new(&[[v]], &Device::Cpu).unwrap()
}

pub fn var(v: f64) -> Var {
    Var::new(&[[v]], &Device::Cpu).unwrap()
}

pub fn scalar_of(x: &Tensor) -> f64 {
    x.flatten_all().unwrap().to_vec1::<f64>().unwrap()[0]
}

pub fn assert_rel(got: f64, want: f64, tol: f64) {
    let rel = (got - want).abs() / want.abs().max(1e-300);
    assert!(
        rel <= tol,
        "got {got:.17e}, want {want:.17e} (rel err {rel:.2e} > {tol:.0e})"
    );
}

/// |got - want| ≤ tol · max(1, |want|).
pub fn assert_close(got: f64, want: f64, tol: f64, what: &str) {
    let err = (got - want).abs() / want.abs().max(1.0);
    assert!(
        err <= tol,
        "{what}: got {got:.15e}, want {want:.15e} (err {err:.2e})"
    );
}

/// Break points for quadrature on (0, 1): clustered around the mode and at both ends, where
/// the densities on the grid concentrate.
fn breaks(mode: f64) -> Vec<f64> {
    let mut b = Vec::new();
    for k in 1..=12 {
        let d = 10f64.powi(-k);
        b.extend([d, 1.0 - d, mode - d, mode + d]);
    }
    b.push(mode);
    b.retain(|x| *x > 0.0 && *x < 1.0);
    b.sort_by(f64::total_cmp);
    b.dedup();
    b
}

/// ∫₀¹ f(x) dx.
pub fn integrate_x(mut f: impl FnMut(f64) -> f64, mode: f64) -> f64 {
    integrate(&mut f, 0.0, 1.0, &breaks(mode), 1e-12)
}

/// (∫ f, -∫ f ln f) over (0, 1) for a density given by its log.
pub fn mass_and_entropy(lnf: impl Fn(f64) -> f64, mode: f64) -> (f64, f64) {
    let mass = integrate_x(|x| lnf(x).exp(), mode);
    let h = integrate_x(
        |x| {
            let l = lnf(x);
            let f = l.exp();
            if f == 0.0 {
                0.0
            } else {
                -f * l
            }
        },
        mode,
    );
    (mass, h)
}

/// Draws n samples at raw heads (p0, p1) and returns x = (act + 1)/2.
pub fn draw_x(d: &dyn ActionDistribution, p0: f64, p1: f64, n: usize, seed: u64) -> Vec<f64> {
    let mut rng = Rng::seed_from(seed);
    let (mut a, mut l) = ([0.0], [0.0]);
    (0..n)
        .map(|_| {
            d.sample(&[p0], &[p1], &mut rng, &mut a, &mut l);
            assert!((-1.0..=1.0).contains(&a[0]) && l[0].is_finite());
            (a[0] + 1.0) / 2.0
        })
        .collect()
}

/// One-sample Kolmogorov–Smirnov test at the 0.1 % level (critical value 1.949/√n).
pub fn ks_test(xs: &[f64], cdf: impl Fn(f64) -> f64, what: &str) {
    let mut xs = xs.to_vec();
    xs.sort_by(f64::total_cmp);
    let n = xs.len() as f64;
    let d = xs
        .iter()
        .enumerate()
        .map(|(i, &x)| {
            let f = cdf(x);
            (f - i as f64 / n).abs().max(((i + 1) as f64 / n - f).abs())
        })
        .fold(0.0, f64::max);
    let crit = 1.949 / n.sqrt();
    assert!(d < crit, "{what}: KS statistic {d:.4} ≥ {crit:.4}");
}

/// ∂(log-prob) and ∂(entropy) with respect to both raw heads, against central differences.
pub fn check_gradients(d: &dyn ActionDistribution, heads: &[(f64, f64)], latents: &[f64]) {
    let h = 1e-6;
    for &(p0, p1) in heads {
        for &z in latents {
            let lp = |a: f64, b: f64| scalar_of(&d.log_prob(&t(a), &t(b), &t(z)).unwrap());
            let en = |a: f64, b: f64| scalar_of(&d.entropy(&t(a), &t(b)).unwrap());
            type F<'a> = &'a dyn Fn(f64, f64) -> f64;
            for (name, f, is_lp) in [("log_prob", &lp as F, true), ("entropy", &en as F, false)] {
                let (v0, v1) = (var(p0), var(p1));
                let y = if is_lp {
                    d.log_prob(v0.as_tensor(), v1.as_tensor(), &t(z)).unwrap()
                } else {
                    d.entropy(v0.as_tensor(), v1.as_tensor()).unwrap()
                };
                let g = y.sum_all().unwrap().backward().unwrap();
                let grads = [v0.as_tensor(), v1.as_tensor()]
                    .map(|v| g.get(v).map(scalar_of).unwrap_or(0.0));
                let fd = [
                    (f(p0 + h, p1) - f(p0 - h, p1)) / (2.0 * h),
                    (f(p0, p1 + h) - f(p0, p1 - h)) / (2.0 * h),
                ];
                for k in 0..2 {
                    assert!(
                        (grads[k] - fd[k]).abs() <= 1e-6 * fd[k].abs().max(1.0),
                        "{} {name} ∂/∂head{k} at ({p0}, {p1}), latent {z}: {} vs FD {}",
                        d.name(),
                        grads[k],
                        fd[k]
                    );
                }
            }
        }
    }
}

/// Log-probs, entropies and their gradients stay finite for extreme heads and for samples at
/// the ends of [-1, 1], given as their latents.
pub fn no_non_finite(d: &dyn ActionDistribution) {
    let heads = [-40.0f64, -10.0, 0.0, 3.0, 7.0, 999.0];
    let mut latents: Vec<f64> = [-1.0 + 1e-15, -0.999_999, 0.0, 0.999_999, 1.0 - 1e-15]
        .iter()
        .map(|&a| d.latent_of_action(a))
        .collect();
    latents.extend(match d.name() {
        "kumaraswamy" => vec![-745.0, -40.0, -1e-12, -1e-200],
        "beta" => vec![-700.0, 700.0],
        _ => vec![-50.0, 50.0],
    });
    let mut rng = Rng::seed_from(99);
    for &p0 in &heads {
        for &p1 in &heads {
            let p1 = if d.name() == "gaussian" {
                p1.clamp(-20.0, 2.0)
            } else {
                p1
            };
            let mut lat = latents.clone();
            let (mut a, mut l) = ([0.0], [0.0]);
            for _ in 0..20 {
                d.sample(&[p0], &[p1], &mut rng, &mut a, &mut l);
                assert!((-1.0..=1.0).contains(&a[0]), "{} sample {}", d.name(), a[0]);
                lat.push(l[0]);
            }
            for &z in &lat {
                let (v0, v1) = (var(p0), var(p1));
                let lp = d.log_prob(v0.as_tensor(), v1.as_tensor(), &t(z)).unwrap();
                let en = d.entropy(v0.as_tensor(), v1.as_tensor()).unwrap();
                let what = format!("{} at heads ({p0}, {p1}), latent {z}", d.name());
                assert!(
                    scalar_of(&lp).is_finite(),
                    "log-prob of {what}: {}",
                    scalar_of(&lp)
                );
                assert!(scalar_of(&en).is_finite(), "entropy of {what}");
                let g = (lp + en).unwrap().sum_all().unwrap().backward().unwrap();
                for v in [&v0, &v1] {
                    if let Some(gr) = g.get(v.as_tensor()) {
                        assert!(scalar_of(gr).is_finite(), "gradient of {what}");
                    }
                }
            }
        }
    }
}

/// The same seed gives the same samples; another seed gives others.
pub fn seeded_sampling_is_deterministic(d: &dyn ActionDistribution) {
    let p0 = [0.3, -1.0, 2.0];
    let p1 = [0.1, 0.5, -0.7];
    let run = |seed| {
        let mut rng = Rng::seed_from(seed);
        let (mut a, mut l) = ([0.0; 3], [0.0; 3]);
        let mut out = Vec::new();
        for _ in 0..50 {
            d.sample(&p0, &p1, &mut rng, &mut a, &mut l);
            out.extend_from_slice(&l);
        }
        out
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}
