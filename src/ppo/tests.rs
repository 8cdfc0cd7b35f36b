//! Small hand-computed cases for the rollout and the update: each number below was worked out
//! on paper from the definitions (SB3's `collect_rollouts` and `PPO.train`), so a change of
//! sign, a missing bootstrap or a skipped clip shows up as a wrong number.

use candle_core::{Device, Tensor};

use super::normalize::{Normalizers, ObsNormalizer, RewardScaler};
use super::rollout::{collect_rollout, RolloutState};
use super::{Ppo, RolloutBuffer};
use crate::config::PpoConfig;
use crate::env::{BoxSpace, Env, EnvError, Info, ResetOptions, Step, VecEnv};
use crate::policy::network::{Activation, LogStd, NetSpec};
use crate::rng::Rng;

/// Observation = steps taken so far, reward 1 a step; the episode ends at step 2, terminated
/// or truncated.
struct TwoSteps {
    t: u32,
    truncate: bool,
    obs_space: BoxSpace,
    act_space: BoxSpace,
}

impl TwoSteps {
    fn boxed(truncate: bool) -> Box<dyn Env> {
        Box::new(TwoSteps {
            t: 0,
            truncate,
            obs_space: BoxSpace::uniform(1, 0.0, 2.0),
            act_space: BoxSpace::uniform(1, -1.0, 1.0),
        })
    }
}

impl Env for TwoSteps {
    fn id(&self) -> &'static str {
        "two-steps"
    }
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }
    fn reset(&mut self, _: Option<u64>, _: &ResetOptions) -> Result<Vec<f32>, EnvError> {
        self.t = 0;
        Ok(vec![0.0])
    }
    fn step(&mut self, _: &[f32]) -> Result<Step, EnvError> {
        self.t += 1;
        let end = self.t == 2;
        Ok(Step {
            obs: vec![self.t as f32],
            reward: 1.0,
            terminated: end && !self.truncate,
            truncated: end && self.truncate,
            info: Info::default(),
        })
    }
}

/// A Gaussian policy on 1-d observations whose critic is exactly `V(obs) = w·obs + b`.
fn linear_critic_ppo(hyper: PpoConfig, w: f32, b: f32) -> Ppo {
    let spec = NetSpec {
        obs_dim: 1,
        act_dim: 1,
        actor_hidden: vec![],
        critic_hidden: vec![],
        activation: Activation::Tanh,
        log_std: Some((LogStd::StateIndependent, 0.0)),
    };
    let dist = crate::policy::by_name("gaussian").unwrap();
    let ppo = Ppo::new(spec, dist, hyper, &mut Rng::seed_from(1)).unwrap();
    let set = |name: &str, v: f32| {
        let var = ppo.net.params.get(name).unwrap();
        var.set(&Tensor::full(v, var.shape(), &Device::Cpu).unwrap())
            .unwrap();
    };
    set("critic.value.weight", w);
    set("critic.value.bias", b);
    ppo
}

fn hyper(n_steps: usize, n_envs: usize) -> PpoConfig {
    PpoConfig {
        n_steps,
        n_envs,
        batch_size: n_steps * n_envs,
        gamma: 0.5,
        gae_lambda: 1.0,
        ..PpoConfig::default()
    }
}

#[test]
fn a_time_limit_is_bootstrapped_and_a_terminal_state_is_not() {
    // Env 0 terminates at step 2, env 1 is truncated there; V(obs) = obs, γ = 0.5, λ = 1.
    // Steps t = 0, 1, 2 see obs 0, 1, 0 (reset after the end); the last value is V(1) = 1.
    //   t = 2: δ = 1 + 0.5·1 − 0 = 1.5
    //   t = 1: terminated δ = 1 − V(1) = 0; truncated δ = 1 + 0.5·V(final obs 2) − 1 = 1
    //   t = 0: A = (1 + 0.5·1 − 0) + 0.5·A₁ → 1.5 (terminated), 2.0 (truncated)
    let ppo = linear_critic_ppo(hyper(3, 2), 1.0, 0.0);
    let mut venv = VecEnv::new(vec![TwoSteps::boxed(false), TwoSteps::boxed(true)], 0, 1).unwrap();
    let mut state = RolloutState::new(vec![0.0; 2]);
    venv.reset(&mut state.obs).unwrap();
    let mut buf = RolloutBuffer::new(3, 2, 1, 1);
    let stats = collect_rollout(
        &ppo,
        &mut venv,
        &mut state,
        &mut buf,
        &mut Normalizers {
            obs: ObsNormalizer::new(false, 1),
            reward: RewardScaler::new(false, 2, 0.5),
        },
        &mut Rng::seed_from(2),
    )
    .unwrap();
    assert_eq!(stats.ends.len(), 2);
    // Step-major layout: index t·2 + env.
    let adv = |env: usize| -> Vec<f64> { (0..3).map(|t| buf.advantages[t * 2 + env]).collect() };
    let close = |a: Vec<f64>, b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
    assert!(close(adv(0), [1.5, 0.0, 1.5]), "terminated: {:?}", adv(0));
    assert!(close(adv(1), [2.0, 1.0, 1.5]), "truncated: {:?}", adv(1));
    assert_eq!(
        buf.rewards[2..4],
        [1.0, 2.0],
        "the bootstrap γ·V(2) = 1 is in the reward"
    );
}

/// A one-minibatch buffer of 1-d observations with given old values and returns.
fn buffer(obs: &[f32], old_values: &[f32], returns: &[f64]) -> RolloutBuffer {
    let n = obs.len();
    let mut b = RolloutBuffer::new(n, 1, 1, 1);
    b.obs = obs.to_vec();
    b.latents = vec![0.0; n];
    b.values = old_values.to_vec();
    b.rewards = vec![0.0; n];
    b.dones = vec![false; n];
    b.returns = returns.to_vec();
    b.advantages = returns
        .iter()
        .zip(old_values)
        .map(|(r, &v)| r - v as f64)
        .collect();
    b
}

/// Fills in the log-probs the current policy gives the buffer's latents (ratio 1 at first).
fn with_log_probs(ppo: &Ppo, mut b: RolloutBuffer) -> RolloutBuffer {
    let n = b.len();
    let x = Tensor::from_slice(&b.obs, (n, 1), &Device::Cpu).unwrap();
    let h = ppo.net.actor(&x).unwrap();
    let (p0, p1) = (
        h.p0.to_dtype(candle_core::DType::F64).unwrap(),
        h.p1.to_dtype(candle_core::DType::F64).unwrap(),
    );
    let lat = Tensor::from_slice(&b.latents, (n, 1), &Device::Cpu).unwrap();
    let (lp, _) = ppo.dist.log_prob_and_entropy(&p0, &p1, &lat).unwrap();
    b.log_probs = lp.to_vec1::<f64>().unwrap();
    b
}

#[test]
fn the_value_loss_is_clipped_around_the_rollout_values() {
    // V ≡ 3 now; the rollout saw values 0 and 2.5; returns 4 and 1.
    // Unclipped: ((4−3)² + (1−3)²)/2 = 2.5.
    // clip_range_vf = 0.2: predictions 0 + 0.2 = 0.2 and 2.5 + 0.2 = 2.7, so
    // ((4−0.2)² + (1−2.7)²)/2 = (14.44 + 2.89)/2 = 8.665.
    for (clip, want) in [(None, 2.5), (Some(0.2), 8.665)] {
        let h = PpoConfig {
            n_epochs: 1,
            clip_range_vf: clip,
            ..hyper(2, 1)
        };
        let mut ppo = linear_critic_ppo(h, 0.0, 3.0);
        let buf = with_log_probs(&ppo, buffer(&[0.5, -0.5], &[0.0, 2.5], &[4.0, 1.0]));
        let s = ppo
            .update(&buf, (1e-3, 1e-3), &mut Rng::seed_from(3))
            .unwrap();
        assert!(
            (s.value_loss - want).abs() < 1e-5,
            "clip {clip:?}: {}",
            s.value_loss
        );
    }
}

#[test]
fn the_entropy_bonus_raises_the_entropy() {
    // Zero advantages and no value term: the only gradient is −ent_coef · ∂H/∂ln σ, so one
    // step must raise the state-independent ln σ (and lower it if the sign were flipped).
    let h = PpoConfig {
        n_epochs: 1,
        ent_coef: 0.5,
        vf_coef: 0.0,
        normalize_advantage: false,
        ..hyper(4, 1)
    };
    let mut ppo = linear_critic_ppo(h, 0.0, 0.0);
    let mut buf = buffer(&[0.1, 0.2, -0.3, 0.4], &[0.0; 4], &[0.0; 4]);
    buf.latents = vec![0.3, -0.2, 0.1, 0.5];
    let buf = with_log_probs(&ppo, buf);
    let log_std = || {
        let v = ppo.net.params.get("actor.log_std").unwrap();
        v.flatten_all().unwrap().to_vec1::<f32>().unwrap()[0]
    };
    assert_eq!(log_std(), 0.0);
    let s = ppo
        .update(&buf, (1e-2, 1e-2), &mut Rng::seed_from(4))
        .unwrap();
    let after = {
        let v = ppo.net.params.get("actor.log_std").unwrap();
        v.flatten_all().unwrap().to_vec1::<f32>().unwrap()[0]
    };
    // Adam's first step moves each parameter by about the learning rate, in the gradient's
    // direction.
    assert!((after - 1e-2).abs() < 1e-3, "ln σ after one step: {after}");
    assert!(s.entropy.is_finite());
}

#[test]
fn target_kl_stops_the_update_at_the_first_minibatch_past_it() {
    // Two minibatches an epoch, three epochs. The first minibatch sees ratio 1 (KL 0) and
    // steps; the second sees the moved policy, KL > 1.5 × 1e-12, and ends the update there:
    // one minibatch done, no epoch completed.
    let run = |target_kl| {
        let h = PpoConfig {
            n_epochs: 3,
            batch_size: 2,
            target_kl,
            ..hyper(4, 1)
        };
        let mut ppo = linear_critic_ppo(h, 0.0, 0.0);
        let mut buf = buffer(&[0.1, 0.2, -0.3, 0.4], &[0.0; 4], &[1.0, -1.0, 2.0, 0.5]);
        buf.latents = vec![0.3, -0.2, 0.1, 0.5];
        let buf = with_log_probs(&ppo, buf);
        ppo.update(&buf, (1e-2, 1e-2), &mut Rng::seed_from(5))
            .unwrap()
    };
    let stopped = run(Some(1e-12));
    assert_eq!((stopped.minibatches, stopped.epochs_done), (1, 0));
    let whole = run(None);
    assert_eq!((whole.minibatches, whole.epochs_done), (6, 3));
}

#[test]
fn held_noise_lasts_its_steps_and_ends_with_the_episode() {
    // Episodes of 2 steps, a hold of 5: steps 0 and 1 share one draw, the episode ends, and
    // steps 2 and 3 share a fresh one. With a hold of 2 and episodes of 2 the same holds.
    for hold in [5, 2] {
        let ppo = linear_critic_ppo(
            PpoConfig {
                noise_hold: hold,
                ..hyper(1, 1)
            },
            0.0,
            0.0,
        );
        let mut venv = VecEnv::new(vec![TwoSteps::boxed(false)], 0, 1).unwrap();
        let mut state = RolloutState::new(vec![0.0; 1]);
        venv.reset(&mut state.obs).unwrap();
        let mut buf = RolloutBuffer::new(1, 1, 1, 1);
        let mut rng = Rng::seed_from(4);
        let mut used = Vec::new();
        for _ in 0..4 {
            collect_rollout(
                &ppo,
                &mut venv,
                &mut state,
                &mut buf,
                &mut Normalizers {
                    obs: ObsNormalizer::new(false, 1),
                    reward: RewardScaler::new(false, 1, 0.5),
                },
                &mut rng,
            )
            .unwrap();
            used.push(state.noise[0]);
        }
        assert_eq!(used[0], used[1], "hold {hold}: {used:?}");
        assert_ne!(used[1], used[2], "hold {hold}: {used:?}");
        assert_eq!(used[2], used[3], "hold {hold}: {used:?}");
    }
}
