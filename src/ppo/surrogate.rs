//! PPO's clipped surrogate, `-mean(min(r·A, clamp(r, 1 - ε, 1 + ε)·A))` with
//! `r = exp(log π - log π_old)`, as one candle op on the log-probabilities.
//!
//! Written as tensor ops (sub, exp, two muls, clamp, minimum, mean, neg), the loss and its
//! backward pass were some 35 small tensors per minibatch, each allocated, filled and walked by
//! candle's graph: a visible share of an update with 64-wide networks and 64-row minibatches.
//! Both passes here do candle's arithmetic element by element, in its order, down to the zeros
//! it adds gradients to, so the loss and the gradient handed on to the log-probabilities are the
//! bits the tensor ops gave; `the_op_is_the_tensor_ops_to_the_bit` holds it to them, ties and
//! clipped ratios included.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

use crate::nn::dense::contiguous;

/// The surrogate of one minibatch, given its rollout log-probabilities and advantages.
pub struct Surrogate {
    pub old_log_prob: Vec<f64>,
    pub advantage: Vec<f64>,
    /// `1 - clip_range` and `1 + clip_range`.
    pub lo: f64,
    pub hi: f64,
}

/// One sample's forward values.
struct Terms {
    ratio: f64,
    surr1: f64,
    /// The ratio raised to `lo`, then capped at `hi`.
    raised: f64,
    clamped: f64,
    surr2: f64,
    min: f64,
}

impl Surrogate {
    /// Sample `i` with log-probability `logp`, as candle's ops compute it.
    #[inline]
    fn terms(&self, i: usize, logp: f64) -> Terms {
        let ratio = (logp - self.old_log_prob[i]).exp();
        let a = self.advantage[i];
        let surr1 = ratio * a;
        // candle's clamp is maximum then minimum, each `if v1 < v2 { v2 } else { v1 }` (and >).
        let raised = if ratio < self.lo { self.lo } else { ratio };
        let clamped = if raised > self.hi { self.hi } else { raised };
        let surr2 = clamped * a;
        let min = if surr1 > surr2 { surr2 } else { surr1 };
        Terms {
            ratio,
            surr1,
            raised,
            clamped,
            surr2,
            min,
        }
    }

    /// The gradient candle's minimum and maximum give their left operand: `1{out = lhs} · g /
    /// (1{out = rhs} + 1)`, half each on a tie.
    #[inline]
    fn left_share(out: f64, lhs: f64, rhs: f64, g: f64) -> f64 {
        let mask = |x: f64| if out == x { 1.0 } else { 0.0 };
        (mask(lhs) * g) / (mask(rhs) + 1.0)
    }

    /// `d loss / d logp` for sample `i`, with `g` the loss's own gradient.
    #[inline]
    fn gradient(&self, i: usize, logp: f64, g: f64, inv_n: f64) -> f64 {
        let t = self.terms(i, logp);
        let a = self.advantage[i];
        // neg, then mean_all's affine (x / n), then sum_all's broadcast, each added to zeros.
        let per_sample = 0.0 + (0.0 + ((0.0 - g) * inv_n + 0.0));
        let g_surr1 = 0.0 + Self::left_share(t.min, t.surr1, t.surr2, per_sample);
        let g_surr2 = 0.0 + Self::left_share(t.min, t.surr2, t.surr1, per_sample);
        let g_clamped = 0.0 + g_surr2 * a;
        let g_raised = 0.0 + Self::left_share(t.clamped, t.raised, self.hi, g_clamped);
        let from_clamp = Self::left_share(t.raised, t.ratio, self.lo, g_raised);
        // Two terms onto a zero: their order cannot change the sum.
        let g_ratio = (0.0 + g_surr1 * a) + from_clamp;
        0.0 + g_ratio * t.ratio
    }

    fn check(&self, n: usize) -> Result<()> {
        if n == self.advantage.len() && n == self.old_log_prob.len() && n > 0 {
            Ok(())
        } else {
            Err(candle_core::Error::Msg(format!(
                "surrogate: {n} log-probabilities for {} advantages",
                self.advantage.len()
            )))
        }
    }
}

impl CustomOp1 for Surrogate {
    fn name(&self) -> &'static str {
        "ppo_surrogate"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let logp = contiguous::<f64>(storage, layout, self.name())?;
        self.check(logp.len())?;
        // sum_all adds in order from zero; mean_all is x · (1/n) + 0; then neg.
        let mut sum = 0.0;
        for (i, &l) in logp.iter().enumerate() {
            sum += self.terms(i, l).min;
        }
        let mean = sum * (1.0 / logp.len() as f64) + 0.0;
        Ok((CpuStorage::F64(vec![-mean]), Shape::from(())))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let g = grad_res.to_scalar::<f64>()?;
        let logp = arg.to_vec1::<f64>()?;
        self.check(logp.len())?;
        let inv_n = 1.0 / logp.len() as f64;
        let grad: Vec<f64> = logp
            .iter()
            .enumerate()
            .map(|(i, &l)| self.gradient(i, l, g, inv_n))
            .collect();
        Ok(Some(Tensor::from_vec(grad, arg.shape(), arg.device())?))
    }
}

/// The surrogate loss of log-probabilities `logp` (a rank-1 f64 tensor): a scalar.
pub fn surrogate(logp: &Tensor, op: Surrogate) -> Result<Tensor> {
    logp.apply_op1(op)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// The loss as the learner wrote it before, in candle's tensor ops.
    fn by_tensor_ops(logp: &Tensor, old: &[f64], adv: &[f64], clip: f64) -> Result<Tensor> {
        let dev = &Device::Cpu;
        let old = Tensor::from_slice(old, old.len(), dev)?;
        let adv = Tensor::from_slice(adv, adv.len(), dev)?;
        let ratio = (logp - &old)?.exp()?;
        let surr1 = (&ratio * &adv)?;
        let surr2 = (ratio.clamp(1.0 - clip, 1.0 + clip)? * &adv)?;
        surr1.minimum(&surr2)?.mean_all()?.neg()
    }

    #[test]
    fn the_op_is_the_tensor_ops_to_the_bit() {
        // 1 - ε is then exp(-0.25) exactly (Sterbenz), a ratio a sample can hit.
        let clip = 1.0 - (-0.25f64).exp();
        let mut rng = crate::rng::Rng::seed_from(11);
        let n = 67;
        let mut old: Vec<f64> = (0..n).map(|_| rng.uniform_range(-3.0, 0.0)).collect();
        let mut adv: Vec<f64> = (0..n).map(|_| rng.uniform_range(-2.0, 2.0)).collect();
        let mut logp: Vec<f64> = old
            .iter()
            .map(|o| o + rng.uniform_range(-0.5, 0.5))
            .collect();
        // Ties: zero advantages, a ratio of exactly 1 and one of exactly 1 - ε, beside the
        // ratios inside the range, where surr1 = surr2, and those clipped.
        adv[0] = 0.0;
        adv[1] = -0.0;
        (logp[2], old[2]) = (-1.0, -1.0);
        (logp[3], old[3]) = (-0.25, 0.0);
        assert_eq!((logp[3] - old[3]).exp(), 1.0 - clip);
        for upstream in [1.0, -0.37, 2.5] {
            let x = Var::from_vec(logp.clone(), n, &Device::Cpu).unwrap();
            let reference = by_tensor_ops(x.as_tensor(), &old, &adv, clip).unwrap();
            let op = Surrogate {
                old_log_prob: old.clone(),
                advantage: adv.clone(),
                lo: 1.0 - clip,
                hi: 1.0 + clip,
            };
            let fused = surrogate(x.as_tensor(), op).unwrap();
            let bits = |t: &Tensor| t.to_scalar::<f64>().unwrap().to_bits();
            assert_eq!(bits(&reference), bits(&fused));
            let grad = |loss: Tensor| -> Vec<u64> {
                let g = (loss * upstream).unwrap().backward().unwrap();
                let d = g.get(x.as_tensor()).unwrap().to_vec1::<f64>().unwrap();
                d.iter().map(|v| v.to_bits()).collect()
            };
            assert_eq!(grad(reference), grad(fused), "upstream {upstream}");
        }
    }

    #[test]
    fn a_minibatch_of_the_wrong_size_is_refused() {
        let x = Tensor::new(&[0.0f64, 0.0], &Device::Cpu).unwrap();
        let op = Surrogate {
            old_log_prob: vec![0.0],
            advantage: vec![1.0],
            lo: 0.8,
            hi: 1.2,
        };
        assert!(surrogate(&x, op).is_err());
    }
}
