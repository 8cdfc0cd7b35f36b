//! The rollout buffer and generalised advantage estimation.
//!
//! Layout: step-major, `[n_steps, n_envs, ...]`, flat. `dones[t, i]` says env i's episode ended
//! at step t (terminated or truncated); a truncated episode's bootstrap `γ V(final obs)` has
//! already been added to its reward, as SB3 does, so GAE treats every end alike.

#[derive(Clone, Debug, Default)]
pub struct RolloutBuffer {
    pub n_steps: usize,
    pub n_envs: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub obs: Vec<f32>,
    pub latents: Vec<f64>,
    pub log_probs: Vec<f64>,
    pub values: Vec<f32>,
    pub rewards: Vec<f32>,
    pub dones: Vec<bool>,
    pub advantages: Vec<f64>,
    pub returns: Vec<f64>,
}

impl RolloutBuffer {
    pub fn new(n_steps: usize, n_envs: usize, obs_dim: usize, act_dim: usize) -> Self {
        let n = n_steps * n_envs;
        RolloutBuffer {
            n_steps,
            n_envs,
            obs_dim,
            act_dim,
            obs: Vec::with_capacity(n * obs_dim),
            latents: Vec::with_capacity(n * act_dim),
            log_probs: Vec::with_capacity(n),
            values: Vec::with_capacity(n),
            rewards: Vec::with_capacity(n),
            dones: Vec::with_capacity(n),
            advantages: Vec::new(),
            returns: Vec::new(),
        }
    }

    /// Bytes the buffer holds when full, with GAE computed (None if that overflows u64):
    /// per transition an f32 observation, f64 latents, f64 log-prob, f32 value and reward, a
    /// done flag, f64 advantage and return.
    pub fn bytes(n_steps: usize, n_envs: usize, obs_dim: usize, act_dim: usize) -> Option<u64> {
        let per = 4 * obs_dim as u64 + 8 * act_dim as u64 + 8 + 4 + 4 + 1 + 8 + 8;
        (n_steps as u64)
            .checked_mul(n_envs as u64)?
            .checked_mul(per)
    }

    pub fn clear(&mut self) {
        self.obs.clear();
        self.latents.clear();
        self.log_probs.clear();
        self.values.clear();
        self.rewards.clear();
        self.dones.clear();
    }

    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// GAE(γ, λ) advantages and λ-returns (`advantage + value`), from the values of the
    /// observations that follow the last step.
    pub fn compute_gae(&mut self, last_values: &[f32], gamma: f64, gae_lambda: f64) {
        let (t_max, n) = (self.n_steps, self.n_envs);
        self.advantages = vec![0.0; t_max * n];
        for (i, &last_value) in last_values.iter().enumerate().take(n) {
            let mut last_gae = 0.0;
            for t in (0..t_max).rev() {
                let k = t * n + i;
                let next_value = if t + 1 == t_max {
                    last_value as f64
                } else {
                    self.values[k + n] as f64
                };
                let not_done = if self.dones[k] { 0.0 } else { 1.0 };
                let delta =
                    self.rewards[k] as f64 + gamma * next_value * not_done - self.values[k] as f64;
                last_gae = delta + gamma * gae_lambda * not_done * last_gae;
                self.advantages[k] = last_gae;
            }
        }
        self.returns = self
            .advantages
            .iter()
            .zip(&self.values)
            .map(|(a, &v)| a + v as f64)
            .collect();
    }

    /// 1 - Var(returns - values) / Var(returns) (NaN when the returns do not vary).
    pub fn explained_variance(&self) -> f64 {
        let var = |x: &mut dyn Iterator<Item = f64>| {
            let v: Vec<f64> = x.collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            v.iter().map(|a| (a - m) * (a - m)).sum::<f64>() / v.len() as f64
        };
        let vy = var(&mut self.returns.iter().copied());
        let vr = var(&mut self
            .returns
            .iter()
            .zip(&self.values)
            .map(|(r, &v)| r - v as f64));
        if vy == 0.0 {
            f64::NAN
        } else {
            1.0 - vr / vy
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// GAE against the direct sum Σ (γλ)^l δ_{t+l}, cut at episode ends.
    #[test]
    fn gae_matches_the_definition() {
        let (t_max, n) = (7, 2);
        let mut b = RolloutBuffer::new(t_max, n, 1, 1);
        let rewards = [
            1.0, -0.5, 2.0, 0.0, 3.0, 1.5, -1.0, 0.5, 2.5, 0.0, 1.0, -2.0, 0.7, 0.1,
        ];
        let values = [
            0.3, 0.1, -0.2, 0.4, 1.0, 0.0, 0.5, 0.2, -0.1, 0.3, 0.6, 0.9, 0.2, 0.4,
        ];
        let dones = [
            false, false, false, true, true, false, false, false, false, false, false, true, false,
            false,
        ];
        b.rewards = rewards.to_vec();
        b.values = values.to_vec();
        b.dones = dones.to_vec();
        let last = [0.8f32, -0.3];
        let (g, l) = (0.9, 0.8);
        b.compute_gae(&last, g, l);
        for (i, &last_i) in last.iter().enumerate() {
            for t in 0..t_max {
                let mut adv = 0.0;
                let mut w = 1.0;
                for u in t..t_max {
                    let k = u * n + i;
                    let next = if u + 1 == t_max {
                        last_i as f64
                    } else {
                        values[k + n] as f64
                    };
                    let nd = if dones[k] { 0.0 } else { 1.0 };
                    adv += w * (rewards[k] as f64 + g * next * nd - values[k] as f64);
                    if dones[k] {
                        break;
                    }
                    w *= g * l;
                }
                let k = t * n + i;
                assert!((b.advantages[k] - adv).abs() < 1e-6, "t {t} env {i}");
                assert!((b.returns[k] - (adv + values[k] as f64)).abs() < 1e-6);
            }
        }
        assert!(b.explained_variance().is_finite());
    }
}
