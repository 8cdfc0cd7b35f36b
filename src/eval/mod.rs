//! Evaluation: episodes of a trained policy on seeds never used in training, and their
//! statistics.
//!
//! Three disjoint seed sets (see [`SeedSet`]), the same for every run of a study:
//! - training episodes: 64-bit hashes of the run seed with the top bit set
//!   ([`episode_seed`]), so always ≥ 2^63;
//! - validation episodes `1_000_000_000 + j`: periodic evaluation during training, the choice
//!   of `best_model.safetensors`, the tuner's intermediate values;
//! - test episodes `2_000_000_000 + j`: only `crane-rl eval`'s final scoring.
//!
//! [`episode_seed`]: crate::env::vec_env::episode_seed

use std::time::Instant;

use crate::env::{Env, Info, ResetOptions};
use crate::error::Result;
use crate::policy::Deterministic;
use crate::ppo::{ObsNormalizer, Ppo};
use crate::rng::{derive_seed, Rng};

pub mod stats;

/// Episodes per seed set: validation and test seeds stay below the next set's base.
pub const SEED_SET_SIZE: u64 = 1_000_000_000;

/// Which held-out episodes an evaluation plays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeedSet {
    /// Periodic evaluation, best-model choice, tuner values.
    Validation,
    /// Final scoring by `crane-rl eval` only.
    Test,
}

impl SeedSet {
    /// Seed of episode 0 of the set.
    pub const fn base(self) -> u64 {
        match self {
            SeedSet::Validation => SEED_SET_SIZE,
            SeedSet::Test => 2 * SEED_SET_SIZE,
        }
    }

    /// The seed of episode `j` (`j < SEED_SET_SIZE`).
    pub fn seed(self, j: u64) -> u64 {
        debug_assert!(j < SEED_SET_SIZE);
        self.base() + j
    }

    pub fn name(self) -> &'static str {
        match self {
            SeedSet::Validation => "validation",
            SeedSet::Test => "test",
        }
    }
}

/// How the policy acts in an evaluation episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// The distribution's deterministic action (mean, mode or median).
    Deterministic(Deterministic),
    /// A sample of the stochastic policy, from a stream seeded by the episode seed.
    Stochastic,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Deterministic(_) => "deterministic",
            Mode::Stochastic => "stochastic",
        }
    }

    /// Which action is taken: `mean`, `mode` or `median` (deterministic), `sample`.
    pub fn action(self) -> &'static str {
        match self {
            Mode::Deterministic(kind) => kind.name(),
            Mode::Stochastic => "sample",
        }
    }
}

/// Stream of the stochastic policy's draws in an evaluation episode (derived from its seed).
const STOCHASTIC_STREAM: u64 = 0x5A3B_1E00_AC75;

/// One evaluation episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeResult {
    pub seed: u64,
    pub episode_return: f64,
    pub length: u64,
    /// Whether it succeeded or collided (crashed), see [`outcome`]; NaN where the environment
    /// says neither.
    pub success: f64,
    pub collision: f64,
    /// Compute time of the episode (policy and environment), seconds.
    pub wall_s: f64,
}

impl EpisodeResult {
    /// The episode of `seed` that ended with `info` after `length` steps and `episode_return`,
    /// started at `t0`.
    fn ended(seed: u64, episode_return: f64, length: u64, info: &Info, t0: Instant) -> Self {
        let (success, collision) = outcome(info);
        EpisodeResult {
            seed,
            episode_return,
            length,
            success,
            collision,
            wall_s: t0.elapsed().as_secs_f64(),
        }
    }
}

/// Summary of an evaluation.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalSummary {
    pub episodes: usize,
    pub return_mean: f64,
    pub return_std: f64,
    pub length_mean: f64,
    pub success_rate: f64,
    pub collision_rate: f64,
    /// Mean length of the successful episodes (the crane's completion time in steps).
    pub success_length_mean: f64,
}

/// Counts of the actions taken, per action dimension, in equal bins over [-1, 1].
#[derive(Clone, Debug, PartialEq)]
pub struct ActionHistogram {
    pub bins: usize,
    /// `counts[d * bins + k]`: actions of dimension d in bin k.
    pub counts: Vec<u64>,
}

impl ActionHistogram {
    pub fn new(dims: usize, bins: usize) -> Self {
        ActionHistogram {
            bins,
            counts: vec![0; dims * bins],
        }
    }

    pub fn add(&mut self, action: &[f32]) {
        for (d, &a) in action.iter().enumerate() {
            let x = (f64::from(a).clamp(-1.0, 1.0) + 1.0) / 2.0;
            let k = ((x * self.bins as f64) as usize).min(self.bins - 1);
            if let Some(c) = self.counts.get_mut(d * self.bins + k) {
                *c += 1;
            }
        }
    }
}

/// Runs episodes `first..first + n` of seed set `set` with the policy acting by `mode`,
/// counting the actions into `histogram` when one is given.
pub fn run_episodes(
    ppo: &Ppo,
    env: &mut dyn Env,
    obs_norm: &ObsNormalizer,
    mode: Mode,
    set: SeedSet,
    (first, n): (u64, u64),
    mut histogram: Option<&mut ActionHistogram>,
) -> Result<Vec<EpisodeResult>> {
    let mut out = Vec::new();
    for j in first..first + n {
        let seed = set.seed(j);
        let t0 = Instant::now();
        let mut rng = Rng::seed_from(derive_seed(seed, STOCHASTIC_STREAM));
        let mut obs = env.reset(Some(seed), &ResetOptions::default())?;
        let (mut ret, mut len) = (0.0, 0u64);
        loop {
            obs_norm.normalize(&mut obs);
            let a = match mode {
                Mode::Deterministic(kind) => ppo.act_deterministic(&obs, 1, kind)?,
                Mode::Stochastic => ppo.act(&obs, 1, &mut rng)?.actions,
            };
            if let Some(h) = histogram.as_deref_mut() {
                h.add(&a);
            }
            let step = env.step(&a)?;
            ret += step.reward;
            len += 1;
            if step.done() {
                out.push(EpisodeResult::ended(seed, ret, len, &step.info, t0));
                break;
            }
            obs = step.obs;
        }
    }
    Ok(out)
}

/// An episode in flight in [`run_episodes_batched`].
struct Running {
    j: u64,
    seed: u64,
    obs: Vec<f32>,
    ret: f64,
    len: u64,
    t0: Instant,
    /// The episode's stream of policy draws, as in [`run_episodes`].
    rng: Rng,
}

impl Running {
    fn start(env: &mut dyn Env, set: SeedSet, j: u64) -> Result<Running> {
        let (seed, t0) = (set.seed(j), Instant::now());
        let obs = env.reset(Some(seed), &ResetOptions::default())?;
        Ok(Running {
            j,
            seed,
            obs,
            ret: 0.0,
            len: 0,
            t0,
            rng: Rng::seed_from(derive_seed(seed, STOCHASTIC_STREAM)),
        })
    }
}

/// [`run_episodes`], one episode per environment of `envs` at a time and their observations
/// in one forward pass per step: one pass of many rows costs little more than one of a single
/// row, whose cost is mostly per call. Each episode sees what [`run_episodes`] shows it (a
/// row's arithmetic does not depend on the rows beside it, every episode starts from a reset
/// with its seed, and a sampled action's noise comes from the episode's own stream), so the
/// results are the same and in the same order; the Beta's sampled actions are the exception,
/// made from uniform noise through its quantile here where [`run_episodes`] draws gammas.
/// `wall_s` is each episode's own span, overlapping the others'.
pub fn run_episodes_batched(
    ppo: &Ppo,
    envs: &mut [Box<dyn Env>],
    obs_norm: &ObsNormalizer,
    mode: Mode,
    set: SeedSet,
    (first, n): (u64, u64),
) -> Result<Vec<EpisodeResult>> {
    let end = first + n;
    let mut next = first;
    let mut slots = Vec::with_capacity(envs.len());
    for env in envs.iter_mut() {
        slots.push(if next < end {
            next += 1;
            Some(Running::start(env.as_mut(), set, next - 1)?)
        } else {
            None
        });
    }
    let mut out = Vec::new();
    let mut batch = Vec::new();
    loop {
        batch.clear();
        let mut rows = 0;
        for ep in slots.iter_mut().flatten() {
            obs_norm.normalize(&mut ep.obs);
            batch.extend_from_slice(&ep.obs);
            rows += 1;
        }
        if rows == 0 {
            break;
        }
        let acts = match mode {
            Mode::Deterministic(kind) => ppo.act_deterministic(&batch, rows, kind)?,
            Mode::Stochastic => {
                let dims = envs.first().map_or(0, |e| e.action_space().dim());
                let mut noise = Vec::with_capacity(rows * dims);
                for ep in slots.iter_mut().flatten() {
                    noise.extend((0..dims).map(|_| ppo.dist.draw_noise(&mut ep.rng)));
                }
                ppo.act_with_noise(&batch, rows, &noise)?.actions
            }
        };
        let mut actions = acts.chunks_exact(acts.len() / rows);
        for (slot, env) in slots.iter_mut().zip(envs.iter_mut()) {
            let Some(ep) = slot.as_mut() else {
                continue;
            };
            // One chunk per episode in flight, in the order the batch was stacked.
            let Some(a) = actions.next() else {
                break;
            };
            let step = env.step(a)?;
            ep.ret += step.reward;
            ep.len += 1;
            if !step.done() {
                ep.obs = step.obs;
                continue;
            }
            out.push((
                ep.j,
                EpisodeResult::ended(ep.seed, ep.ret, ep.len, &step.info, ep.t0),
            ));
            *slot = if next < end {
                next += 1;
                Some(Running::start(env.as_mut(), set, next - 1)?)
            } else {
                None
            };
        }
    }
    out.sort_by_key(|(j, _)| *j);
    Ok(out.into_iter().map(|(_, e)| e).collect())
}

/// An episode's (success, collision) from its last `info`: the crane's `success` and
/// `collision`; LunarLander's `landed`, and `crashed` or `out_of_bounds`; NaN where neither.
pub fn outcome(info: &Info) -> (f64, f64) {
    let success = info.metric("success").or_else(|| info.metric("landed"));
    let collision = info.metric("collision").or_else(|| {
        let c = info.metric("crashed")?;
        Some(c.max(info.metric("out_of_bounds").unwrap_or(0.0)))
    });
    (success.unwrap_or(f64::NAN), collision.unwrap_or(f64::NAN))
}

pub fn summarize(eps: &[EpisodeResult]) -> EvalSummary {
    let n = eps.len().max(1) as f64;
    let mean = |f: &dyn Fn(&EpisodeResult) -> f64| eps.iter().map(f).sum::<f64>() / n;
    let m = mean(&|e| e.episode_return);
    let var = mean(&|e| (e.episode_return - m).powi(2));
    EvalSummary {
        episodes: eps.len(),
        return_mean: m,
        return_std: var.sqrt(),
        length_mean: mean(&|e| e.length as f64),
        success_rate: mean(&|e| e.success),
        collision_rate: mean(&|e| e.collision),
        success_length_mean: {
            let ok: Vec<f64> = eps
                .iter()
                .filter(|e| e.success == 1.0)
                .map(|e| e.length as f64)
                .collect();
            if ok.is_empty() {
                f64::NAN
            } else {
                ok.iter().sum::<f64>() / ok.len() as f64
            }
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::vec_env::episode_seed;

    /// Batched evaluation gives what one episode at a time gives, field for field (wall time
    /// aside), with episodes refilling freed environments and a batch large enough that the
    /// products pack B (3 panels of rows) where one row reads it in place.
    #[test]
    fn batched_episodes_match_one_at_a_time() {
        use crate::env::lunar::{LunarConfig, LunarLander};
        use crate::nn::network::{Activation, NetSpec};
        let spec = NetSpec {
            obs_dim: 8,
            act_dim: 2,
            actor_hidden: vec![128, 96],
            critic_hidden: vec![64],
            activation: Activation::Tanh,
            log_std: None,
        };
        let dist = crate::policy::by_name("kumaraswamy").unwrap();
        let hyper = crate::config::PpoConfig::default();
        let ppo = Ppo::new(spec, dist, hyper, &mut Rng::seed_from(5)).unwrap();
        let norm = ObsNormalizer::new(false, 8);
        let make = || Box::new(LunarLander::new(LunarConfig::default()).unwrap()) as Box<dyn Env>;
        // The Kumaraswamy's sampled actions too: each episode's noise from its own stream.
        for mode in [Mode::Deterministic(Deterministic::Median), Mode::Stochastic] {
            let mut env = make();
            let (set, range) = (SeedSet::Validation, (3, 41));
            let one = run_episodes(&ppo, env.as_mut(), &norm, mode, set, range, None).unwrap();
            let mut envs: Vec<_> = (0..20).map(|_| make()).collect();
            let batched = run_episodes_batched(&ppo, &mut envs, &norm, mode, set, range).unwrap();
            assert_eq!(one.len(), 41);
            let lengths: Vec<u64> = one.iter().map(|e| e.length).collect();
            assert!(lengths.iter().any(|&l| l != lengths[0]), "{lengths:?}");
            for (a, b) in one.iter().zip(&batched) {
                let b = EpisodeResult {
                    wall_s: a.wall_s,
                    ..b.clone()
                };
                assert_eq!(a, &b, "{mode:?}");
            }
            assert_eq!(batched.len(), one.len());
        }
    }

    #[test]
    fn action_histogram_bins_cover_the_action_space() {
        let mut h = ActionHistogram::new(2, 4);
        h.add(&[-1.0, 0.9]);
        h.add(&[-0.5, 1.0]);
        h.add(&[0.0, 2.0]); // out of range: clamped into the last bin
        assert_eq!(h.counts, [1, 1, 1, 0, 0, 0, 0, 3]);
    }

    #[test]
    fn seed_sets_cannot_overlap_for_any_run_seed() {
        // Validation [1e9, 2e9) and test [2e9, 3e9) are disjoint intervals, both below 2^63;
        // training seeds always carry the top bit.
        let (v, t) = (SeedSet::Validation, SeedSet::Test);
        assert_eq!(v.seed(SEED_SET_SIZE - 1) + 1, t.seed(0));
        assert!(t.seed(SEED_SET_SIZE - 1) < 1 << 63);
        let mut rng = Rng::seed_from(7);
        for run_seed in (0..64).chain((0..2000).map(|_| rng.next_u64())) {
            for i in [0, 1, 15, 255] {
                for k in [0, 1, 1000, u64::MAX] {
                    assert!(episode_seed(run_seed, i, k) >= 1 << 63);
                }
            }
        }
    }
}
