//! Collecting one rollout of `n_steps` × `n_envs` transitions from a [`VecEnv`].

use super::buffer::RolloutBuffer;
use super::learner::{Acted, Ppo};
use super::normalize::{Normalizers, ObsNormalizer};
use crate::env::{EpisodeEnd, VecEnv};
use crate::error::{Error, Result};
use crate::rng::Rng;

/// The state a rollout continues from: the current (normalised) observations of every env,
/// and, when the noise is held (`ppo.noise_hold` > 1), each env's noise and its age in steps.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RolloutState {
    pub obs: Vec<f32>,
    pub noise: Vec<f64>,
    pub noise_age: Vec<u64>,
}

impl RolloutState {
    pub fn new(obs: Vec<f32>) -> Self {
        RolloutState {
            obs,
            ..Self::default()
        }
    }

    /// Fresh noise for every env whose hold has run out (all of them at the first call), in
    /// env order.
    fn refresh_noise(&mut self, ppo: &Ppo, n: usize, ad: usize, rng: &mut Rng) {
        let hold = ppo.hyper.noise_hold as u64;
        self.noise.resize(n * ad, 0.0);
        self.noise_age.resize(n, 0);
        for (row, age) in self.noise.chunks_mut(ad).zip(&self.noise_age) {
            if age % hold == 0 {
                for x in row.iter_mut() {
                    *x = ppo.dist.draw_noise(rng);
                }
            }
        }
    }

    /// One step older; an env whose episode ended starts its next one with fresh noise.
    fn age_noise(&mut self, dones: &[bool]) {
        for (age, &done) in self.noise_age.iter_mut().zip(dones) {
            *age = if done { 0 } else { *age + 1 };
        }
    }
}

/// Episodes that ended during the rollout, and how long acting and stepping took.
#[derive(Debug, Default)]
pub struct RolloutStats {
    pub ends: Vec<EpisodeEnd>,
    pub policy_s: f64,
    pub env_s: f64,
}

/// Fills `buf` with one rollout and computes its advantages.
pub fn collect_rollout(
    ppo: &Ppo,
    venv: &mut VecEnv,
    state: &mut RolloutState,
    buf: &mut RolloutBuffer,
    norm: &mut Normalizers,
    rng: &mut Rng,
) -> Result<RolloutStats> {
    let n = venv.num_envs();
    let mut stats = RolloutStats::default();
    let mut next = vec![0.0f32; n * venv.obs_dim()];
    let (mut rewards, mut term, mut trunc) = (vec![0.0f32; n], vec![false; n], vec![false; n]);
    let mut dones = vec![false; n];
    let mut ends = Vec::new();
    buf.clear();
    for _ in 0..buf.n_steps {
        let t0 = std::time::Instant::now();
        let acted = act(ppo, state, n, venv.act_dim(), rng)?;
        let t1 = std::time::Instant::now();
        ends.clear();
        venv.step(
            &acted.actions,
            &mut next,
            &mut rewards,
            &mut term,
            &mut trunc,
            &mut ends,
        )?;
        let t2 = std::time::Instant::now();
        for i in 0..n {
            dones[i] = term[i] || trunc[i];
        }
        state.age_noise(&dones);
        norm.reward.apply(&mut rewards, &dones);
        // SB3's VecNormalize order: fold the new observations into the statistics, then
        // normalise them and the final observations of the episodes that just ended.
        norm.obs.apply(&mut next, true);
        bootstrap_time_limits(ppo, &ends, &norm.obs, &mut rewards)?;
        push(buf, &state.obs, &acted, &rewards, &dones);
        std::mem::swap(&mut state.obs, &mut next);
        stats.ends.append(&mut ends);
        let t3 = std::time::Instant::now();
        stats.policy_s += (t1 - t0).as_secs_f64() + (t3 - t2).as_secs_f64();
        stats.env_s += (t2 - t1).as_secs_f64();
    }
    let last = ppo.values(&state.obs, n)?;
    buf.compute_gae(&last, ppo.hyper.gamma, ppo.hyper.gae_lambda);
    if buf.values.iter().any(|v| !v.is_finite()) {
        return Err(Error::Runtime(
            "the critic produced a non-finite value during the rollout".into(),
        ));
    }
    Ok(stats)
}

/// One step's actions for every env (from held noise when `ppo.noise_hold` > 1), refused if
/// the actor or the critic gave a non-finite number.
fn act(ppo: &Ppo, state: &mut RolloutState, n: usize, ad: usize, rng: &mut Rng) -> Result<Acted> {
    let acted = if ppo.hyper.noise_hold > 1 {
        state.refresh_noise(ppo, n, ad, rng);
        ppo.act_with_noise(&state.obs, n, &state.noise)?
    } else {
        ppo.act(&state.obs, n, rng)?
    };
    if let Some(i) = acted.values.iter().position(|v| !v.is_finite()) {
        return Err(Error::Runtime(format!(
            "non-finite value {} from the critic (env {i})",
            acted.values[i]
        )));
    }
    if let Some(i) = acted.actions.iter().position(|a| !a.is_finite()) {
        return Err(Error::Runtime(format!(
            "non-finite action from the actor (component {i})"
        )));
    }
    Ok(acted)
}

/// Appends one step of every env to the buffer: the observations acted on, what the policy
/// made of them, and the rewards and ends that followed.
fn push(buf: &mut RolloutBuffer, obs: &[f32], acted: &Acted, rewards: &[f32], dones: &[bool]) {
    buf.obs.extend_from_slice(obs);
    buf.latents.extend_from_slice(&acted.latents);
    buf.log_probs.extend_from_slice(&acted.log_probs);
    buf.values.extend_from_slice(&acted.values);
    buf.rewards.extend_from_slice(rewards);
    buf.dones.extend_from_slice(dones);
}

/// A time limit is not a terminal state: an episode cut by it gets `γ V(final observation)`
/// added to its last reward, as SB3 does.
fn bootstrap_time_limits(
    ppo: &Ppo,
    ends: &[EpisodeEnd],
    obs_norm: &ObsNormalizer,
    rewards: &mut [f32],
) -> Result<()> {
    let cut: Vec<&EpisodeEnd> = ends
        .iter()
        .filter(|e| e.truncated && !e.terminated)
        .collect();
    if cut.is_empty() {
        return Ok(());
    }
    let mut fo: Vec<f32> = cut
        .iter()
        .flat_map(|e| e.final_obs.iter().copied())
        .collect();
    obs_norm.normalize(&mut fo);
    let v = ppo.values(&fo, cut.len())?;
    for (e, v) in cut.iter().zip(v) {
        rewards[e.env] += (ppo.hyper.gamma * v as f64) as f32;
    }
    Ok(())
}
