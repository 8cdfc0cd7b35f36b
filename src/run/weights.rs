//! The model files `model.safetensors` and `best_model.safetensors`: the policy's weights, the
//! observation statistics and the resolved config, written by a run ([`save`]) and read back as
//! a [`TrainedPolicy`] by `play`, `eval --run` and the report.

use std::path::Path;

use super::checkpoint::{Array, Checkpoint};
use super::net_spec;
use crate::config::Config;
use crate::env::Env;
use crate::error::{Error, Result};
use crate::eval::{self, EvalSummary};
use crate::ppo::{ObsNormalizer, Ppo};
use crate::rng::Rng;

/// A trained policy loaded from a run's `model.safetensors` or `best_model.safetensors`, acting
/// deterministically as in evaluation.
pub struct TrainedPolicy {
    pub config: Config,
    ppo: Ppo,
    obs_norm: ObsNormalizer,
    obs_dim: usize,
}

impl TrainedPolicy {
    pub fn load(path: &Path) -> Result<Self> {
        let bad = |message: String| Error::BadFile {
            path: path.into(),
            message,
        };
        let ck = Checkpoint::load(path)?;
        let text = ck
            .meta
            .get("config")
            .and_then(|v| v.as_str())
            .ok_or_else(|| bad("no config in the model's metadata".into()))?;
        let config = crate::config::parse(path, text, &[])?;
        let env = config.env.make()?;
        let (od, ad) = (env.observation_space().dim(), env.action_space().dim());
        let dist =
            crate::policy::by_name(&config.policy.distribution).map_err(|e| bad(e.to_string()))?;
        let mut rng = Rng::seed_from(0);
        let ppo = Ppo::new(
            net_spec(&config, od, ad),
            dist,
            config.ppo.clone(),
            &mut rng,
        )?;
        load_params(&ppo, &ck, path)?;
        let mut obs_norm = ObsNormalizer::new(config.ppo.normalize_obs, od);
        if let Some(r) = obs_norm.rms.as_mut() {
            r.mean = ck.f64s(path, "obs_rms.mean")?.to_vec();
            r.var = ck.f64s(path, "obs_rms.var")?.to_vec();
        }
        Ok(TrainedPolicy {
            config,
            ppo,
            obs_norm,
            obs_dim: od,
        })
    }

    /// Plays episodes of `set` on `env` (normalising observations as in training).
    pub fn episodes(
        &self,
        env: &mut dyn Env,
        mode: eval::Mode,
        set: eval::SeedSet,
        range: (u64, u64),
        histogram: Option<&mut eval::ActionHistogram>,
    ) -> Result<Vec<eval::EpisodeResult>> {
        eval::run_episodes(&self.ppo, env, &self.obs_norm, mode, set, range, histogram)
    }

    /// The critic's state values of `obs` (rows of the observation width; normalised as in
    /// training).
    pub fn values(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let mut x = obs.to_vec();
        self.obs_norm.normalize(&mut x);
        Ok(self.ppo.values(&x, obs.len() / self.obs_dim)?)
    }

    /// The deterministic action for one observation.
    pub fn act(&self, obs: &[f32]) -> Result<Vec<f32>> {
        let mut x = obs.to_vec();
        self.obs_norm.normalize(&mut x);
        Ok(self
            .ppo
            .act_deterministic(&x, 1, self.config.policy.deterministic)?)
    }
}

/// Sets the network's weights from a checkpoint's `param.*` arrays, checking their sizes.
pub(super) fn load_params(ppo: &Ppo, ck: &Checkpoint, path: &Path) -> Result<()> {
    for (name, var) in &ppo.net.params.vars {
        let w = ck.f32s(path, &format!("param.{name}"))?;
        if w.len() != var.elem_count() {
            return Err(Error::BadFile {
                path: path.into(),
                message: format!(
                    "param.{name} has {} values, the network needs {}",
                    w.len(),
                    var.elem_count()
                ),
            });
        }
        var.set(&candle_core::Tensor::from_slice(
            w,
            var.shape(),
            var.device(),
        )?)?;
    }
    Ok(())
}

/// Writes the weights and observation statistics of `ppo` (with the evaluation that scored
/// them, if any) to `path`.
pub(super) fn save(
    ppo: &Ppo,
    obs_norm: &ObsNormalizer,
    cfg: &Config,
    timesteps: u64,
    scored: Option<&EvalSummary>,
    path: &Path,
) -> Result<()> {
    let mut ck = Checkpoint::default();
    for (name, var) in &ppo.net.params.vars {
        ck.arrays.insert(
            format!("param.{name}"),
            Array::F32(var.dims().to_vec(), var.flatten_all()?.to_vec1::<f32>()?),
        );
    }
    if let Some(r) = &obs_norm.rms {
        ck.arrays.insert(
            "obs_rms.mean".into(),
            Array::F64(vec![r.mean.len()], r.mean.clone()),
        );
        ck.arrays.insert(
            "obs_rms.var".into(),
            Array::F64(vec![r.var.len()], r.var.clone()),
        );
    }
    ck.meta.insert("config".into(), cfg.to_toml()?.into());
    ck.set_u64("timesteps", timesteps);
    if let Some(s) = scored {
        ck.set_f64("eval_return_mean", s.return_mean);
        ck.meta.insert("eval_episodes".into(), s.episodes.into());
    }
    ck.save(path)
}
