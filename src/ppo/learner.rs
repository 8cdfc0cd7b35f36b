//! The PPO learner: acting for rollouts and evaluation, and the clipped-surrogate update.
//!
//! [`Ppo::update`] reads as the algorithm: for each epoch, for each shuffled minibatch,
//! ratio, clipped policy loss, (optionally clipped) value loss, entropy bonus, one Adam step
//! after global-norm gradient clipping; early stop on `target_kl` as SB3 does it.

use candle_core::{DType, Device, Tensor, Var};

use super::adam::Adam;
use super::buffer::RolloutBuffer;
use crate::config::PpoConfig;
use crate::policy::network::{ActorCritic, NetSpec};
use crate::policy::{ActionDistribution, Deterministic};
use crate::rng::Rng;

/// What one update did, averaged over its minibatches (SB3's logger keys).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UpdateStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    pub explained_variance: f64,
    pub grad_norm: f64,
    /// Variance of the policy gradient across the update's minibatches: the per-coordinate
    /// sample variance of the actor's (unclipped) gradient, averaged over its parameters.
    pub grad_var: f64,
    pub epochs_done: usize,
    pub minibatches: usize,
}

/// A quantity that went non-finite, and where.
#[derive(Debug, thiserror::Error)]
pub enum UpdateError {
    #[error("non-finite {what} at epoch {epoch}, minibatch {minibatch}")]
    NonFinite {
        what: &'static str,
        epoch: usize,
        minibatch: usize,
    },
    #[error("non-finite parameter {name} after the update")]
    NonFiniteParameter { name: String },
    #[error(transparent)]
    Tensor(#[from] candle_core::Error),
}

/// What a batch of observations makes the policy do.
pub struct Acted {
    pub actions: Vec<f32>,
    pub latents: Vec<f64>,
    pub log_probs: Vec<f64>,
    pub values: Vec<f32>,
}

pub struct Ppo {
    pub net: ActorCritic,
    pub dist: Box<dyn ActionDistribution>,
    pub adam: Adam,
    /// The hyperparameters (the learning rates come per update, from the schedule).
    pub hyper: PpoConfig,
}

fn f32_tensor(x: &[f32], rows: usize) -> candle_core::Result<Tensor> {
    Tensor::from_slice(x, (rows, x.len() / rows.max(1)), &Device::Cpu)
}

impl Ppo {
    pub fn new(
        spec: NetSpec,
        dist: Box<dyn ActionDistribution>,
        hyper: PpoConfig,
        rng: &mut Rng,
    ) -> candle_core::Result<Self> {
        let net = ActorCritic::new(spec, rng)?;
        let sizes: Vec<usize> = net
            .params
            .vars
            .iter()
            .map(|(_, v)| v.elem_count())
            .collect();
        Ok(Ppo {
            net,
            dist,
            adam: Adam::new(&sizes),
            hyper,
        })
    }

    fn heads_f64(&self, obs: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
        let h = self.net.actor(obs)?;
        Ok((h.p0.to_dtype(DType::F64)?, h.p1.to_dtype(DType::F64)?))
    }

    /// Samples actions for `rows` observations, with their latents, log-probs (by the same
    /// code path as the update's) and values.
    pub fn act(&self, obs: &[f32], rows: usize, rng: &mut Rng) -> candle_core::Result<Acted> {
        let x = f32_tensor(obs, rows)?;
        let (p0, p1) = self.heads_f64(&x)?;
        let (v0, v1) = (
            p0.flatten_all()?.to_vec1::<f64>()?,
            p1.flatten_all()?.to_vec1::<f64>()?,
        );
        let n = v0.len();
        let (mut act, mut lat) = (vec![0.0; n], vec![0.0; n]);
        self.dist.sample(&v0, &v1, rng, &mut act, &mut lat);
        let latent = Tensor::from_slice(&lat, p0.shape(), &Device::Cpu)?;
        let (logp, _) = self.dist.log_prob_and_entropy(&p0, &p1, &latent)?;
        Ok(Acted {
            actions: act.iter().map(|&a| a as f32).collect(),
            latents: lat,
            log_probs: logp.to_vec1::<f64>()?,
            values: self.net.value(&x)?.to_vec1::<f32>()?,
        })
    }

    /// The deterministic (evaluation) actions.
    pub fn act_deterministic(
        &self,
        obs: &[f32],
        rows: usize,
        kind: Deterministic,
    ) -> candle_core::Result<Vec<f32>> {
        let x = f32_tensor(obs, rows)?;
        let (p0, p1) = self.heads_f64(&x)?;
        let (v0, v1) = (
            p0.flatten_all()?.to_vec1::<f64>()?,
            p1.flatten_all()?.to_vec1::<f64>()?,
        );
        let mut act = vec![0.0; v0.len()];
        self.dist.deterministic(&v0, &v1, kind, &mut act);
        Ok(act.iter().map(|&a| a as f32).collect())
    }

    /// State values of `rows` observations.
    pub fn values(&self, obs: &[f32], rows: usize) -> candle_core::Result<Vec<f32>> {
        self.net.value(&f32_tensor(obs, rows)?)?.to_vec1::<f32>()
    }

    /// One PPO update on a full buffer (GAE already computed), at learning rates
    /// `(actor_lr, critic_lr)`.
    pub fn update(
        &mut self,
        buf: &RolloutBuffer,
        lrs: (f64, f64),
        rng: &mut Rng,
    ) -> Result<UpdateStats, UpdateError> {
        let h = self.hyper.clone();
        let n = buf.len();
        let (od, ad) = (buf.obs_dim, buf.act_dim);
        let vars: Vec<&Var> = self.net.params.vars.iter().map(|(_, v)| v).collect();
        let lr_of: Vec<f64> = (0..vars.len())
            .map(|k| if k < self.net.n_actor { lrs.0 } else { lrs.1 })
            .collect();
        let mut stats = UpdateStats {
            explained_variance: buf.explained_variance(),
            ..UpdateStats::default()
        };
        let mut idx: Vec<usize> = (0..n).collect();
        let mut clip_fracs = Vec::new();
        let mut kls = Vec::new();
        let mut grad_var = GradVariance::default();
        'epochs: for epoch in 0..h.n_epochs {
            rng.shuffle(&mut idx);
            for (mb_i, mb) in idx.chunks(h.batch_size).enumerate() {
                let b = mb.len();
                let nonfinite = |what| UpdateError::NonFinite {
                    what,
                    epoch,
                    minibatch: mb_i,
                };
                // Gather the minibatch.
                let obs: Vec<f32> = mb
                    .iter()
                    .flat_map(|&k| buf.obs[k * od..(k + 1) * od].iter().copied())
                    .collect();
                let lat: Vec<f64> = mb
                    .iter()
                    .flat_map(|&k| buf.latents[k * ad..(k + 1) * ad].iter().copied())
                    .collect();
                let old_logp: Vec<f64> = mb.iter().map(|&k| buf.log_probs[k]).collect();
                let old_v: Vec<f32> = mb.iter().map(|&k| buf.values[k]).collect();
                let ret: Vec<f32> = mb.iter().map(|&k| buf.returns[k] as f32).collect();
                let mut adv: Vec<f64> = mb.iter().map(|&k| buf.advantages[k]).collect();
                if h.normalize_advantage && b > 1 {
                    let m = adv.iter().sum::<f64>() / b as f64;
                    // torch's std is the unbiased one
                    let s = (adv.iter().map(|a| (a - m) * (a - m)).sum::<f64>() / (b - 1) as f64)
                        .sqrt();
                    adv.iter_mut().for_each(|a| *a = (*a - m) / (s + 1e-8));
                }
                let dev = &Device::Cpu;
                let x = Tensor::from_vec(obs, (b, od), dev)?;
                let latent = Tensor::from_vec(lat, (b, ad), dev)?;
                let old_logp_t = Tensor::from_vec(old_logp, b, dev)?;
                let adv_t = Tensor::from_vec(adv, b, dev)?;

                // Policy: ratio, clipped surrogate, entropy.
                let (p0, p1) = self.heads_f64(&x)?;
                let (logp, entropy) = self.dist.log_prob_and_entropy(&p0, &p1, &latent)?;
                let log_ratio = (&logp - &old_logp_t)?;
                let ratio = log_ratio.exp()?;
                let surr1 = (&ratio * &adv_t)?;
                let surr2 = (ratio.clamp(1.0 - h.clip_range, 1.0 + h.clip_range)? * &adv_t)?;
                let policy_loss = surr1.minimum(&surr2)?.mean_all()?.neg()?;
                let entropy_mean = entropy.mean_all()?;

                // Value: optionally clipped around the rollout's values (SB3's clip_range_vf).
                let v = self.net.value(&x)?;
                let v_pred = match h.clip_range_vf {
                    Some(c) => {
                        let ov = Tensor::from_vec(old_v, b, dev)?;
                        (&ov + (&v - &ov)?.clamp(-c, c)?)?
                    }
                    None => v,
                };
                let ret_t = Tensor::from_vec(ret, b, dev)?;
                let value_loss = (ret_t - v_pred)?.sqr()?.mean_all()?;

                // Diagnostics, before the step (SB3 checks target_kl here).
                let lr_v = log_ratio.to_vec1::<f64>()?;
                let approx_kl = lr_v.iter().map(|l| (l.exp() - 1.0) - l).sum::<f64>() / b as f64;
                let clipped = lr_v
                    .iter()
                    .filter(|l| (l.exp() - 1.0).abs() > h.clip_range)
                    .count();
                clip_fracs.push(clipped as f64 / b as f64);
                kls.push(approx_kl);
                if let Some(t) = h.target_kl {
                    if approx_kl > 1.5 * t {
                        break 'epochs;
                    }
                }

                let loss = ((&policy_loss - (&entropy_mean * h.ent_coef)?)?
                    + (value_loss.to_dtype(DType::F64)? * h.vf_coef)?)?;
                let (pl, vl, en) = (
                    policy_loss.to_scalar::<f64>()?,
                    value_loss.to_scalar::<f32>()? as f64,
                    entropy_mean.to_scalar::<f64>()?,
                );
                if !pl.is_finite() {
                    return Err(nonfinite("policy loss"));
                }
                if !vl.is_finite() {
                    return Err(nonfinite("value loss"));
                }
                if !en.is_finite() {
                    return Err(nonfinite("entropy"));
                }
                let grads = loss.backward()?;
                let mut g: Vec<Vec<f32>> = Vec::with_capacity(vars.len());
                for var in &vars {
                    g.push(match grads.get(var.as_tensor()) {
                        Some(t) => t.flatten_all()?.to_vec1::<f32>()?,
                        None => vec![0.0; var.elem_count()],
                    });
                }
                // Global-norm clipping over actor and critic together (torch's clip_grad_norm_).
                let norm = g
                    .iter()
                    .flatten()
                    .map(|&x| (x as f64) * (x as f64))
                    .sum::<f64>()
                    .sqrt();
                if !norm.is_finite() {
                    return Err(nonfinite("gradient"));
                }
                grad_var.push(&g[..self.net.n_actor]);
                let coef = (h.max_grad_norm / (norm + 1e-6)).min(1.0) as f32;
                if coef < 1.0 {
                    g.iter_mut().flatten().for_each(|x| *x *= coef);
                }
                self.adam.step(&vars, &g, &lr_of)?;
                stats.policy_loss += pl;
                stats.value_loss += vl;
                stats.entropy += en;
                stats.grad_norm += norm;
                stats.minibatches += 1;
            }
            stats.epochs_done = epoch + 1;
        }
        let m = stats.minibatches.max(1) as f64;
        stats.policy_loss /= m;
        stats.value_loss /= m;
        stats.entropy /= m;
        stats.grad_norm /= m;
        stats.approx_kl = mean(&kls);
        stats.grad_var = grad_var.mean_variance();
        stats.clip_fraction = mean(&clip_fracs);
        for (name, var) in &self.net.params.vars {
            let s = var.sqr()?.sum_all()?.to_scalar::<f32>()?;
            if !s.is_finite() {
                return Err(UpdateError::NonFiniteParameter { name: name.clone() });
            }
        }
        Ok(stats)
    }
}

fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        f64::NAN
    } else {
        x.iter().sum::<f64>() / x.len() as f64
    }
}

/// Welford's running mean and variance of a flattened gradient, one coordinate at a time.
#[derive(Default)]
struct GradVariance {
    n: usize,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl GradVariance {
    fn push(&mut self, grads: &[Vec<f32>]) {
        let flat = grads.iter().flatten();
        if self.mean.is_empty() {
            let len = grads.iter().map(Vec::len).sum();
            (self.mean, self.m2) = (vec![0.0; len], vec![0.0; len]);
        }
        self.n += 1;
        let n = self.n as f64;
        for ((m, m2), &x) in self.mean.iter_mut().zip(&mut self.m2).zip(flat) {
            let d = x as f64 - *m;
            *m += d / n;
            *m2 += d * (x as f64 - *m);
        }
    }

    /// Mean over coordinates of the unbiased variance; NaN with fewer than two minibatches.
    fn mean_variance(&self) -> f64 {
        if self.n < 2 || self.m2.is_empty() {
            return f64::NAN;
        }
        self.m2.iter().sum::<f64>() / ((self.n - 1) as f64 * self.m2.len() as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::GradVariance;

    #[test]
    fn grad_variance_is_the_mean_per_coordinate_sample_variance() {
        // Coordinate 0: 1, 3, 5 → variance 4; coordinate 1: 2, 2, 8 → variance 12. Mean 8.
        let mut g = GradVariance::default();
        for (a, b) in [(1.0, 2.0), (3.0, 2.0), (5.0, 8.0)] {
            g.push(&[vec![a], vec![b]]);
        }
        assert!((g.mean_variance() - 8.0).abs() < 1e-12);
        let mut one = GradVariance::default();
        one.push(&[vec![1.0]]);
        assert!(one.mean_variance().is_nan());
    }
}
