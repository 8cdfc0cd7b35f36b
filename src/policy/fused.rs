//! Fused log-prob + entropy kernels: one pass over the elements computes both values, and the
//! backward pass applies their closed-form partial derivatives with respect to the raw heads.
//!
//! The families' tensor formulas (`log_prob`, `entropy`) compose a dozen candle ops each, and
//! every op walks the whole batch and allocates; PPO evaluates log-prob and entropy together on
//! every minibatch, so [`ActionDistribution::log_prob_and_entropy`] runs these kernels instead.
//! The composed formulas stay as the readable reference the kernels are tested against.
//!
//! [`ActionDistribution::log_prob_and_entropy`]: super::ActionDistribution::log_prob_and_entropy

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor, D};

use crate::nn::ops::scalar::{
    digamma_trigamma, ln_gamma_digamma_trigamma, log1mexp_with_slope, log1p, softplus_sigmoid,
};
use crate::nn::ops::{EULER_GAMMA, HALF_LN_2PI, LN_2};

/// Log-prob and entropy of one element, with their partials with respect to the two raw heads.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Elem {
    pub log_prob: f64,
    pub entropy: f64,
    pub d_log_prob: [f64; 2],
    pub d_entropy: [f64; 2],
}

/// A family's per-element math in closed form.
pub trait Kernel: Copy + Send + Sync + 'static {
    const NAME: &'static str;
    fn eval(p0: f64, p1: f64, latent: f64) -> Elem;
}

/// The squashed Gaussian with heads (μ, ln σ) and latent u; entropy of u.
#[derive(Clone, Copy, Debug)]
pub struct GaussianKernel;

impl Kernel for GaussianKernel {
    const NAME: &'static str = "gaussian_logp_entropy";
    #[inline]
    fn eval(mu: f64, log_std: f64, u: f64) -> Elem {
        let inv_std = (-log_std).exp();
        let z = (u - mu) * inv_std;
        let (sp, _) = softplus_sigmoid(-2.0 * u);
        let jac = 2.0 * (LN_2 - u - sp);
        Elem {
            log_prob: -0.5 * z * z - log_std - HALF_LN_2PI - jac,
            entropy: log_std + 0.5 + HALF_LN_2PI,
            d_log_prob: [z * inv_std, z * z - 1.0],
            d_entropy: [0.0, 1.0],
        }
    }
}

/// Kumaraswamy with heads z_a, z_b (a, b = 1 + softplus) and latent ln x; action space.
#[derive(Clone, Copy, Debug)]
pub struct KumaraswamyKernel;

impl Kernel for KumaraswamyKernel {
    const NAME: &'static str = "kumaraswamy_logp_entropy";
    #[inline]
    fn eval(za: f64, zb: f64, lx: f64) -> Elem {
        let (sa, dsa) = softplus_sigmoid(za);
        let (sb, dsb) = softplus_sigmoid(zb);
        let (a, b) = (1.0 + sa, 1.0 + sb);
        let (ln_a, ln_b) = (log1p(sa), log1p(sb));
        let (inv_a, inv_b) = (1.0 / a, 1.0 / b);
        let (tail, slope) = log1mexp_with_slope(a * lx);
        let (psi, psi1) = digamma_trigamma(b + 1.0);
        let psi_g = psi + EULER_GAMMA;
        let log_prob = ln_a + ln_b + sa * lx + sb * tail - LN_2;
        let entropy = sb * inv_b + sa * inv_a * psi_g - ln_a - ln_b + LN_2;
        Elem {
            log_prob,
            entropy,
            d_log_prob: [(inv_a + lx + sb * slope * lx) * dsa, (inv_b + tail) * dsb],
            d_entropy: [
                (inv_a * inv_a * psi_g - inv_a) * dsa,
                (inv_b * inv_b + sa * inv_a * psi1 - inv_b) * dsb,
            ],
        }
    }
}

/// Beta with heads z_a, z_b (a, b = 1 + softplus) and latent logit t; action space.
#[derive(Clone, Copy, Debug)]
pub struct BetaKernel;

impl Kernel for BetaKernel {
    const NAME: &'static str = "beta_logp_entropy";
    #[inline]
    fn eval(za: f64, zb: f64, t: f64) -> Elem {
        let (sa, dsa) = softplus_sigmoid(za);
        let (sb, dsb) = softplus_sigmoid(zb);
        let (a, b) = (1.0 + sa, 1.0 + sb);
        let ln_x = -softplus_sigmoid(-t).0;
        let ln_1mx = -softplus_sigmoid(t).0;
        let (lg_a, psi_a, psi1_a) = ln_gamma_digamma_trigamma(a);
        let (lg_b, psi_b, psi1_b) = ln_gamma_digamma_trigamma(b);
        let (lg_ab, psi_ab, psi1_ab) = ln_gamma_digamma_trigamma(a + b);
        let ln_beta = lg_a + lg_b - lg_ab;
        Elem {
            log_prob: sa * ln_x + sb * ln_1mx - ln_beta - LN_2,
            entropy: ln_beta - sa * psi_a - sb * psi_b + (sa + sb) * psi_ab + LN_2,
            d_log_prob: [
                (ln_x - psi_a + psi_ab) * dsa,
                (ln_1mx - psi_b + psi_ab) * dsb,
            ],
            d_entropy: [
                (-sa * psi1_a + (sa + sb) * psi1_ab) * dsa,
                (-sb * psi1_b + (sa + sb) * psi1_ab) * dsb,
            ],
        }
    }
}

/// The fused op: inputs (p0, p1, latent) of one shape, output `[2, ...shape]` holding the
/// log-probs then the entropies.
struct Fused<K>(K);

fn f64_slice<'a>(s: &'a CpuStorage, l: &Layout, name: &'static str) -> Result<&'a [f64]> {
    match (s, l.contiguous_offsets()) {
        (CpuStorage::F64(v), Some((start, end))) => Ok(&v[start..end]),
        (CpuStorage::F64(_), None) => Err(candle_core::Error::RequiresContiguous { op: name }),
        (other, _) => Err(candle_core::Error::UnsupportedDTypeForOp(
            candle_core::backend::BackendStorage::dtype(other),
            name,
        )),
    }
}

impl<K: Kernel> CustomOp3 for Fused<K> {
    fn name(&self) -> &'static str {
        K::NAME
    }

    fn cpu_fwd(
        &self,
        s0: &CpuStorage,
        l0: &Layout,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (p0, p1, lat) = (
            f64_slice(s0, l0, K::NAME)?,
            f64_slice(s1, l1, K::NAME)?,
            f64_slice(s2, l2, K::NAME)?,
        );
        if p0.len() != p1.len() || p0.len() != lat.len() {
            return Err(candle_core::Error::ShapeMismatchBinaryOp {
                lhs: l0.shape().clone(),
                rhs: l2.shape().clone(),
                op: K::NAME,
            });
        }
        let n = p0.len();
        let mut out = vec![0.0; 2 * n];
        let (lp, en) = out.split_at_mut(n);
        for i in 0..n {
            let e = K::eval(p0[i], p1[i], lat[i]);
            lp[i] = e.log_prob;
            en[i] = e.entropy;
        }
        let mut dims = vec![2];
        dims.extend_from_slice(l0.shape().dims());
        Ok((CpuStorage::F64(out), Shape::from(dims)))
    }

    fn bwd(
        &self,
        p0: &Tensor,
        p1: &Tensor,
        lat: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let v0 = p0.flatten_all()?.to_vec1::<f64>()?;
        let v1 = p1.flatten_all()?.to_vec1::<f64>()?;
        let vl = lat.flatten_all()?.to_vec1::<f64>()?;
        let g = grad.flatten_all()?.to_vec1::<f64>()?;
        let n = v0.len();
        let (g_lp, g_en) = g.split_at(n);
        let mut d0 = vec![0.0; n];
        let mut d1 = vec![0.0; n];
        for i in 0..n {
            let e = K::eval(v0[i], v1[i], vl[i]);
            d0[i] = g_lp[i] * e.d_log_prob[0] + g_en[i] * e.d_entropy[0];
            d1[i] = g_lp[i] * e.d_log_prob[1] + g_en[i] * e.d_entropy[1];
        }
        let dev = p0.device();
        Ok((
            Some(Tensor::from_vec(d0, p0.shape(), dev)?),
            Some(Tensor::from_vec(d1, p1.shape(), dev)?),
            None,
        ))
    }
}

/// Log-prob and entropy summed over the action dimensions (`[batch]` each), fused.
pub fn log_prob_and_entropy<K: Kernel>(
    kernel: K,
    p0: &Tensor,
    p1: &Tensor,
    latent: &Tensor,
) -> Result<(Tensor, Tensor)> {
    let both =
        p0.contiguous()?
            .apply_op3(&p1.contiguous()?, &latent.contiguous()?, Fused(kernel))?;
    // [2, batch, d] → sum over d → [2, batch]
    let summed = both.sum(D::Minus1)?;
    Ok((summed.get(0)?, summed.get(1)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{by_name, FAMILIES};
    use crate::rng::Rng;
    use candle_core::{Device, Var};

    /// The fused kernels give the composed formulas' values and gradients.
    #[test]
    fn fused_matches_composed_values_and_gradients() {
        let dev = Device::Cpu;
        let mut rng = Rng::seed_from(4);
        for name in FAMILIES {
            let d = by_name(name).unwrap();
            let (b, k) = (37, 3);
            let n = b * k;
            let p0: Vec<f64> = (0..n).map(|_| rng.uniform_range(-6.0, 6.0)).collect();
            let p1: Vec<f64> = (0..n).map(|_| rng.uniform_range(-4.0, 3.0)).collect();
            let (mut act, mut lat) = (vec![0.0; n], vec![0.0; n]);
            d.sample(&p0, &p1, &mut rng, &mut act, &mut lat);
            let v0 = Var::from_tensor(&Tensor::from_slice(&p0, (b, k), &dev).unwrap()).unwrap();
            let v1 = Var::from_tensor(&Tensor::from_slice(&p1, (b, k), &dev).unwrap()).unwrap();
            let latent = Tensor::from_slice(&lat, (b, k), &dev).unwrap();
            let w = Tensor::from_slice(
                &(0..b).map(|i| 0.3 + i as f64 * 0.1).collect::<Vec<_>>(),
                b,
                &dev,
            )
            .unwrap();
            let (x0, x1) = (v0.as_tensor(), v1.as_tensor());
            let composed = (
                d.log_prob(x0, x1, &latent).unwrap(),
                d.entropy(x0, x1).unwrap(),
            );
            let fused = d.log_prob_and_entropy(x0, x1, &latent).unwrap();
            let mut grads = Vec::new();
            for (lp, en) in [composed, fused] {
                let loss = ((&lp * &w).unwrap().sum_all().unwrap()
                    + (&en * 0.7).unwrap().sum_all().unwrap())
                .unwrap();
                let g = loss.backward().unwrap();
                let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f64>().unwrap();
                grads.push((
                    lp.to_vec1::<f64>().unwrap(),
                    en.to_vec1::<f64>().unwrap(),
                    flat(g.get(x0).unwrap()),
                    flat(g.get(x1).unwrap()),
                ));
            }
            let (c, f) = (&grads[0], &grads[1]);
            let close = |x: &[f64], y: &[f64], what: &str| {
                for (i, (a, b)) in x.iter().zip(y).enumerate() {
                    assert!(
                        (a - b).abs() <= 1e-10 * b.abs().max(1.0),
                        "{name} {what}[{i}]: {a} vs {b}"
                    );
                }
            };
            close(&f.0, &c.0, "log_prob");
            close(&f.1, &c.1, "entropy");
            close(&f.2, &c.2, "d/dp0");
            close(&f.3, &c.3, "d/dp1");
        }
    }
}
