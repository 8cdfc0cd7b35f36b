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
    let second: &[f64] = if d.name() == "gaussian" {
        GAUSSIAN_LOG_STD_HEADS
    } else {
        &heads
    };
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
        for &p1 in second {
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

/// As [`draw_x`], each sample made from one draw of the family's held noise.
pub fn draw_x_from_noise(
    d: &dyn ActionDistribution,
    p0: f64,
    p1: f64,
    n: usize,
    seed: u64,
) -> Vec<f64> {
    let mut rng = Rng::seed_from(seed);
    let (mut a, mut l) = ([0.0], [0.0]);
    (0..n)
        .map(|_| {
            let e = d.draw_noise(&mut rng);
            d.sample_from_noise(&[p0], &[p1], &[e], &mut a, &mut l);
            assert!((-1.0..=1.0).contains(&a[0]) && l[0].is_finite());
            (a[0] + 1.0) / 2.0
        })
        .collect()
}

/// For a family that keeps the default `sample`: it is `draw_noise` then `sample_from_noise`,
/// the same bits in the same stream order.
pub fn held_noise_is_sampling(d: &dyn ActionDistribution) {
    let p0 = [0.3, -1.0, 2.0];
    let p1 = [0.1, 0.5, -0.7];
    let (mut a, mut l) = ([0.0; 3], [0.0; 3]);
    let (mut a2, mut l2) = ([0.0; 3], [0.0; 3]);
    let (mut r1, mut r2) = (Rng::seed_from(9), Rng::seed_from(9));
    for _ in 0..50 {
        d.sample(&p0, &p1, &mut r1, &mut a, &mut l);
        let noise: Vec<f64> = (0..3).map(|_| d.draw_noise(&mut r2)).collect();
        d.sample_from_noise(&p0, &p1, &noise, &mut a2, &mut l2);
        assert_eq!((a, l), (a2, l2));
    }
}

/// Raw heads the training-path grids cover: far past anything a network emits.
pub const EXTREME_HEADS: &[f64] = &[-999.0, -40.0, -10.0, 0.0, 3.0, 7.0, 40.0, 999.0];

/// Raw ln σ heads for the squashed Gaussian, inside and far outside the range the family
/// clamps ln σ to: beyond about ±354, `exp(∓2 ln σ)` over- or underflows, and `exp(ln σ)` beyond
/// 709.
pub const GAUSSIAN_LOG_STD_HEADS: &[f64] = &[
    -999.0, -400.0, -40.0, -20.0, -3.0, 0.0, 2.0, 20.0, 40.0, 400.0, 999.0,
];

/// The second heads a family's grid uses.
pub fn second_heads(d: &dyn ActionDistribution) -> &'static [f64] {
    if d.name() == "gaussian" {
        GAUSSIAN_LOG_STD_HEADS
    } else {
        EXTREME_HEADS
    }
}

/// The latent of x = (act + 1)/2 given x and 1 - x (each exact where it is small), written
/// independently of the families' `latent_of_action`.
pub fn latent_of_x(d: &dyn ActionDistribution, x: f64, one_minus_x: f64) -> f64 {
    let (ln_x, ln_1mx) = if x < 0.5 {
        (x.ln(), (-x).ln_1p())
    } else {
        ((-one_minus_x).ln_1p(), one_minus_x.ln())
    };
    match d.name() {
        "kumaraswamy" => ln_x,
        "beta" => ln_x - ln_1mx,
        _ => 0.5 * (ln_x - ln_1mx),
    }
}

/// (x, 1 - x) at the ends of (0, 1) and inside: 1e-300 is far below f32's range, and 1 - 1e-16
/// is closer to 1 than f64 can hold as x itself.
pub const ENDS_OF_UNIT: &[(f64, f64)] = &[
    (1e-300, 1.0),
    (1e-12, 1.0 - 1e-12),
    (0.3, 0.7),
    (1.0 - 1e-12, 1e-12),
    (1.0, 1e-16),
];

/// Through the training path ([`super::evaluate`], the fused kernels where a family has one):
/// log-probs, entropies and the gradients of both are free of NaN and infinity at
/// [`EXTREME_HEADS`] and latents at the ends of (0, 1), and at samples drawn there.
pub fn training_path_is_finite(d: &dyn ActionDistribution) {
    let mut rng = Rng::seed_from(7);
    for &p0 in EXTREME_HEADS {
        for &p1 in second_heads(d) {
            let mut lat: Vec<f64> = ENDS_OF_UNIT
                .iter()
                .map(|&(x, y)| latent_of_x(d, x, y))
                .collect();
            let (mut a, mut l) = ([0.0], [0.0]);
            for _ in 0..20 {
                d.sample(&[p0], &[p1], &mut rng, &mut a, &mut l);
                lat.push(l[0]);
            }
            let n = lat.len();
            let dev = Device::Cpu;
            let v0 = Var::from_tensor(&Tensor::full(p0, (n, 1), &dev).unwrap()).unwrap();
            let v1 = Var::from_tensor(&Tensor::full(p1, (n, 1), &dev).unwrap()).unwrap();
            let latent = Tensor::from_slice(&lat, (n, 1), &dev).unwrap();
            let (lp, en) = d
                .log_prob_and_entropy(v0.as_tensor(), v1.as_tensor(), &latent)
                .unwrap();
            let what = |k: usize| format!("{} heads ({p0}, {p1}) latent {}", d.name(), lat[k]);
            for (k, (l, e)) in lp
                .to_vec1::<f64>()
                .unwrap()
                .iter()
                .zip(en.to_vec1::<f64>().unwrap())
                .enumerate()
            {
                assert!(l.is_finite() && e.is_finite(), "{}: {l}, {e}", what(k));
            }
            let g = (lp + en).unwrap().sum_all().unwrap().backward().unwrap();
            for v in [&v0, &v1] {
                let Some(gr) = g.get(v.as_tensor()) else {
                    continue;
                };
                let gr = gr.flatten_all().unwrap().to_vec1::<f64>().unwrap();
                for (k, x) in gr.iter().enumerate() {
                    assert!(x.is_finite(), "gradient at {}: {x}", what(k));
                }
            }
        }
    }
}

/// ln π(act) and the entropy at one latent, through the training path.
pub fn training_log_prob(d: &dyn ActionDistribution, p0: f64, p1: f64, latent: f64) -> (f64, f64) {
    let (lp, en) = super::evaluate(d, &[p0], &[p1], &[latent]).unwrap();
    (lp[0], en[0])
}

/// Raw heads of the quadrature grids (α, β from 1 to 1000).
pub const QUADRATURE_HEADS: &[f64] = &[-999.0, -10.0, 0.0, 3.0, 999.0];

/// For an (α, β) family over [`QUADRATURE_HEADS`]², through the training path: the density of
/// x (the action's plus ln 2) integrates to 1, its mean is the closed form `mean_x`, and the
/// entropy the loss uses is −∫ f ln f of that same density (minus ln 2).
pub fn training_path_quadrature_ab(
    d: &dyn ActionDistribution,
    mean_x: fn(f64, f64) -> f64,
    mode_x: fn(f64, f64) -> f64,
) {
    use crate::nn::ops::LN_2;
    for &p0 in QUADRATURE_HEADS {
        for &p1 in QUADRATURE_HEADS {
            let (a, b) = super::alpha_beta(p0, p1);
            let mode = Some(mode_x(a, b)).filter(|m| !m.is_nan()).unwrap_or(0.5);
            let lnf = |x: f64| training_log_prob(d, p0, p1, latent_of_x(d, x, 1.0 - x)).0 + LN_2;
            let (mass, h) = mass_and_entropy(lnf, mode);
            let mean = integrate_x(|x| x * lnf(x).exp(), mode);
            let entropy = training_log_prob(d, p0, p1, latent_of_x(d, 0.5, 0.5)).1 - LN_2;
            let what = format!("{} heads ({p0}, {p1}), α = {a}, β = {b}", d.name());
            assert_close(mass, 1.0, 1e-9, &format!("∫ f of {what}"));
            assert_close(mean, mean_x(a, b), 1e-9, &format!("E[x] of {what}"));
            assert_close(entropy, h, 1e-8, &format!("H of {what}"));
        }
    }
}

/// The checks every family passes through the trait alone: log-probs, entropies and their
/// gradients finite on the grids (the composed path and the training path), seeded sampling
/// repeatable, and held noise drawn from the same law as fresh draws.
pub fn family_conformance(d: &dyn ActionDistribution) {
    no_non_finite(d);
    seeded_sampling_is_deterministic(d);
    held_draws_follow_fresh_draws(d);
    training_path_is_finite(d);
}

/// Two-sample Kolmogorov–Smirnov test at the 0.1 % level (critical value 1.949 √((n + m)/(nm))):
/// `sample` and `draw_noise` + `sample_from_noise` give the same distribution of actions.
pub fn held_draws_follow_fresh_draws(d: &dyn ActionDistribution) {
    for (p0, p1) in [(0.3, 0.1), (-1.0, 0.5), (2.0, -0.7)] {
        let mut fresh = draw_x(d, p0, p1, 20_000, 31);
        let mut held = draw_x_from_noise(d, p0, p1, 20_000, 32);
        fresh.sort_by(f64::total_cmp);
        held.sort_by(f64::total_cmp);
        let (n, m) = (fresh.len() as f64, held.len() as f64);
        let (mut i, mut j, mut stat) = (0, 0, 0.0f64);
        while i < fresh.len() && j < held.len() {
            let x = fresh[i].min(held[j]);
            while i < fresh.len() && fresh[i] <= x {
                i += 1;
            }
            while j < held.len() && held[j] <= x {
                j += 1;
            }
            stat = stat.max((i as f64 / n - j as f64 / m).abs());
        }
        let crit = 1.949 * ((n + m) / (n * m)).sqrt();
        let what = format!("{} heads ({p0}, {p1}): held against fresh draws", d.name());
        assert!(stat < crit, "{what}: KS statistic {stat:.4} ≥ {crit:.4}");
    }
}

/// A family on x = (act + 1)/2 with shapes α, β ≥ 1 (the Kumaraswamy and the Beta), and the
/// references its shape functions are checked against, written independently of them.
pub struct ShapeReference {
    pub family: &'static dyn ActionDistribution,
    /// ln f(x) at natural parameters (α, β): the reference density.
    pub ln_pdf: fn(f64, f64, f64) -> f64,
    /// The reference CDF.
    pub cdf: fn(f64, f64, f64) -> f64,
    /// The family's ln f at (α - 1, β - 1) and its latent.
    pub log_pdf_x: fn(&Tensor, &Tensor, &Tensor) -> candle_core::Result<Tensor>,
    /// The family's entropy of x at (α - 1, β - 1).
    pub entropy_x: fn(&Tensor, &Tensor) -> candle_core::Result<Tensor>,
    pub mean_x: fn(f64, f64) -> f64,
    pub mode_x: fn(f64, f64) -> f64,
    pub median_x: fn(f64, f64) -> f64,
    /// How close the family's ln f comes to the reference's, as in [`assert_close`].
    pub ln_pdf_tol: f64,
    /// The seed of the draws compared with the CDF.
    pub seed: u64,
}

/// Raw heads (z_α, z_β) that make natural parameters (α, β).
pub fn shape_heads(a: f64, b: f64) -> (f64, f64) {
    use crate::nn::ops::scalar::softplus_inv;
    (softplus_inv(a - 1.0), softplus_inv(b - 1.0))
}

/// The conformance suite of an (α, β) family: density, entropy, samples, moments and the
/// training path, each against its reference.
pub fn shape_conformance(r: &ShapeReference) {
    family_conformance(r.family);
    shape_density_and_entropy(r);
    shape_samples(r);
    shape_moments(r);
    training_path_quadrature_ab(r.family, r.mean_x, r.mode_x);
}

/// Over [`GRID`]²: ln f against the reference at points up to 1e-9 from either end, and the
/// entropy against −∫ f ln f of the reference density (which integrates to 1).
fn shape_density_and_entropy(r: &ShapeReference) {
    let d = r.family;
    for &a in GRID {
        for &b in GRID {
            let (sa, sb) = (t(a - 1.0), t(b - 1.0));
            for &x in &[1e-9f64, 0.01, 0.3, 0.7, 0.99, 1.0 - 1e-9] {
                let latent = t(latent_of_x(d, x, 1.0 - x));
                let got = scalar_of(&(r.log_pdf_x)(&sa, &sb, &latent).unwrap());
                let what = format!("{} ln f({a}, {b}; {x})", d.name());
                assert_close(got, (r.ln_pdf)(a, b, x), r.ln_pdf_tol, &what);
            }
            let m = (r.mode_x)(a, b);
            let lnf = |x: f64| (r.ln_pdf)(a, b, x);
            let (mass, h) = mass_and_entropy(lnf, if m.is_nan() { 0.5 } else { m });
            assert_close(mass, 1.0, 1e-8, &format!("{} ∫ f({a}, {b})", d.name()));
            let got = scalar_of(&(r.entropy_x)(&sa, &sb).unwrap());
            assert_close(got, h, 1e-8, &format!("{} H({a}, {b})", d.name()));
        }
    }
}

/// Fresh and held draws both follow the reference CDF, from flat to very peaked shapes.
fn shape_samples(r: &ShapeReference) {
    let d = r.family;
    for (a, b) in [
        (1.0, 1.0),
        (2.0, 5.0),
        (50.0, 1.5),
        (1.2, 300.0),
        (1000.0, 1000.0),
    ] {
        let (za, zb) = shape_heads(a, b);
        let cdf = |x| (r.cdf)(a, b, x);
        let what = format!("{}({a}, {b})", d.name());
        ks_test(&draw_x(d, za, zb, 20_000, r.seed), cdf, &what);
        let held = draw_x_from_noise(d, za, zb, 20_000, r.seed);
        ks_test(&held, cdf, &format!("{what}, held noise"));
    }
}

/// The mean is ∫ x f, the median holds half the mass, the mode is where the reference density
/// peaks; α = β = 1 has no mode.
fn shape_moments(r: &ShapeReference) {
    let name = r.family.name();
    for (a, b) in [(2.0, 5.0), (1.5, 1.5), (50.0, 1.5), (3.0, 300.0)] {
        let f = |x: f64| (r.ln_pdf)(a, b, x);
        let mode = (r.mode_x)(a, b);
        let mean = integrate_x(|x| x * f(x).exp(), mode);
        assert_close(
            (r.mean_x)(a, b),
            mean,
            1e-9,
            &format!("{name} mean({a}, {b})"),
        );
        let median = (r.median_x)(a, b);
        let below = integrate_x(|x| if x < median { f(x).exp() } else { 0.0 }, median);
        assert_close(
            below,
            0.5,
            1e-7,
            &format!("{name} mass below the median({a}, {b})"),
        );
        let peak = f(mode) > f(mode * (1.0 - 1e-4)) && f(mode) > f(mode + (1.0 - mode) * 1e-4);
        assert!(
            peak,
            "{name} mode({a}, {b}) = {mode} is not the density's peak"
        );
    }
    assert!((r.mode_x)(1.0, 1.0).is_nan());
}
