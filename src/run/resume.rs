//! Continuing a run: what a checkpoint holds, how a killed run takes up from it, and how a
//! finished run is extended past its end.
//!
//! A resumed run cuts its logs back to the checkpoint and replays from there, so it ends with
//! the files of a run that was never interrupted. The final evaluation comes after the end's
//! checkpoint: a run killed during it redoes it (its row is dropped first, never doubled).
//!
//! Extending (`--resume DIR --set train.total_timesteps=N`, SB3's `reset_num_timesteps=False`)
//! continues from the end's checkpoint to N. The earlier end stays on record: its eval.csv row
//! keeps `final = 1` at its timesteps, its final model and episodes are renamed
//! `model-<timesteps>.safetensors` and `final_episodes-<timesteps>.csv`, and its evaluation
//! counts as the one at those timesteps (for `eval_freq` and for the best model). The new end
//! writes its own final row, `model.safetensors` and `final_episodes.csv`; a linear learning
//! rate is recomputed against N.

use std::collections::VecDeque;
use std::path::Path;

use super::checkpoint::{Array, Checkpoint};
use super::files::{self, write_atomic, CsvLog};
use super::{Trainer, Window};
use crate::config::{Config, EnvConfig};
use crate::env::vec_env::EnvCursor;
use crate::error::{Error, Result};
use crate::rng::Rng;

/// The one key `--set` may change on resume.
const EXTENDABLE: &str = "train.total_timesteps";

/// The checkpoint metadata key of [`replay_fingerprint`].
const FINGERPRINT: &str = "replay_fingerprint";

/// What replaying from a checkpoint depends on besides the checkpoint: the crate version and
/// the `REPLAY_VERSION` of the run's environment and of the learner (each bumped when its code
/// changes what a seed produces). A resume under another fingerprint would continue into a
/// different trajectory than the run's own, so it is refused.
pub(super) fn replay_fingerprint(cfg: &Config) -> String {
    let env = match &cfg.env {
        EnvConfig::Lunar(_) => crate::env::lunar::REPLAY_VERSION,
        EnvConfig::Crane(c) => crate::env::crane::replay_version(c),
    };
    format!(
        "crane-rl {} env {} r{env} learner r{}",
        env!("CARGO_PKG_VERSION"),
        cfg.env.id(),
        crate::ppo::REPLAY_VERSION
    )
}

/// Refuses a checkpoint written under another replay fingerprint, or under none: a checkpoint
/// from before fingerprints existed cannot say which code it replays with, and a resume that
/// silently diverges is the failure this check exists to prevent.
fn check_fingerprint(ck: &Checkpoint, path: &Path, cfg: &Config) -> Result<()> {
    let ours = replay_fingerprint(cfg);
    let message = match ck.meta.get(FINGERPRINT).and_then(|v| v.as_str()) {
        Some(theirs) if theirs == ours => return Ok(()),
        Some(theirs) => format!(
            "written by `{theirs}`, this binary replays as `{ours}`: resume it with the binary that wrote it"
        ),
        None => format!(
            "records no replay fingerprint (written before crane-rl recorded one), this binary replays as `{ours}`: resume it with the binary that wrote it"
        ),
    };
    Err(Error::BadFile {
        path: path.into(),
        message,
    })
}

/// Where a run folder stands against its end.
struct Standing {
    /// The checkpoint's timesteps (0 without a checkpoint).
    reached: u64,
    checkpoint: bool,
    /// model.safetensors is there and the checkpoint is at or past the config's end.
    finished: bool,
    /// model.safetensors is there but the run goes on: an extension stopped before it renamed
    /// the earlier end's files.
    earlier_end_left: bool,
}

impl Trainer {
    /// Continues the run in `dir` from its last checkpoint (from the start, with the folder's
    /// config, if it was stopped before its first checkpoint). `overrides` may only set
    /// `train.total_timesteps`, beyond the run's end: that extends it.
    pub fn resume(dir: &Path, overrides: &[String]) -> Result<Self> {
        let cfg_path = dir.join("config.toml");
        let ckpt_path = dir.join("checkpoint.safetensors");
        if !cfg_path.exists() {
            return Err(Error::usage(format!(
                "{} is not a run folder (no config.toml)",
                dir.display()
            )));
        }
        let cfg = crate::config::load(&cfg_path, &[])?;
        let ck = match ckpt_path.exists() {
            true => Some(Checkpoint::load(&ckpt_path)?),
            false => None,
        };
        if let Some(ck) = &ck {
            check_fingerprint(ck, &ckpt_path, &cfg)?;
        }
        let reached = match &ck {
            Some(ck) => ck.u64_meta(&ckpt_path, "timesteps")?,
            None => 0,
        };
        let model = dir.join("model.safetensors").exists();
        let at_end = ck.is_none() || reached >= cfg.train.total_timesteps;
        let standing = Standing {
            reached,
            checkpoint: ck.is_some(),
            finished: model && at_end,
            earlier_end_left: model && !at_end,
        };
        if overrides.is_empty() && standing.finished {
            return Err(Error::usage(format!(
                "the run in {} has finished already (model.safetensors exists); extend it with --set {EXTENDABLE}=N",
                dir.display()
            )));
        }
        let (cfg, end_score) = match overrides.is_empty() {
            true => (cfg, None),
            false => extension(dir, &cfg, overrides, &standing)?,
        };
        let Some(ck) = ck else {
            check_no_lost_checkpoint(dir, &cfg)?;
            if !overrides.is_empty() {
                write_atomic(&cfg_path, cfg.to_toml()?.as_bytes())?;
            }
            // Nothing to continue from: the same run again from update 0 gives what the
            // interrupted one would have.
            return Self::from_scratch(cfg, dir);
        };
        let mut t = Self::continued(cfg, dir, &ck, &ckpt_path)?;
        // Only now that nothing can refuse the folder (an extension stopped before it moved the
        // earlier end's files out of the way: they go now).
        if standing.earlier_end_left {
            retire_end(dir, reached)?;
        }
        if let Some(score) = end_score {
            t.count_earlier_end(score)?;
        }
        if !overrides.is_empty() {
            write_atomic(&cfg_path, t.cfg.to_toml()?.as_bytes())?;
        }
        if end_score.is_some() {
            retire_end(dir, reached)?;
        }
        files::remove_stale_temporaries(dir);
        Ok(t)
    }

    /// The run at its checkpoint `ck`, its logs cut back to it. The logs are rewritten only
    /// after every check has passed, so a refused resume leaves the folder as it was.
    fn continued(cfg: Config, dir: &Path, ck: &Checkpoint, ckpt_path: &Path) -> Result<Self> {
        let updates = ck.u64_meta(ckpt_path, "updates")?;
        let timesteps = ck.u64_meta(ckpt_path, "timesteps")?;
        let (progress_path, eval_path) = (dir.join("progress.csv"), dir.join("eval.csv"));
        let progress = files::rows_up_to(&progress_path, "update", updates)?;
        check_one_row_per_update(&progress_path, &progress, updates)?;
        let mut evals = files::rows_up_to(&eval_path, "timesteps", timesteps)?;
        if timesteps >= cfg.train.total_timesteps {
            // Killed during the final evaluation, which is redone: its row must go. An earlier
            // end's row (an extended run) lies before the checkpoint and stays.
            let at = timesteps.to_string();
            evals = files::without_rows(&eval_path, &evals, &[("final", "1"), ("timesteps", &at)])?;
        }
        let (p, e) = (CsvLog::open(&progress_path)?, CsvLog::open(&eval_path)?);
        let mut t = Self::build(cfg, dir.to_path_buf(), p, e)?;
        t.restore(ck, ckpt_path)?;
        write_atomic(&progress_path, progress.as_bytes())?;
        write_atomic(&eval_path, evals.as_bytes())?;
        // The logs were replaced: append to the new files, not to the ones opened above.
        (t.progress, t.evals) = (CsvLog::open(&progress_path)?, CsvLog::open(&eval_path)?);
        Ok(t)
    }

    /// The earlier end's final evaluation counts as the evaluation at its timesteps, and for
    /// the best model as it did then; the checkpoint is rewritten to say so before anything
    /// else changes, so an extension stopped half-way is taken up again the same way.
    fn count_earlier_end(&mut self, score: f64) -> Result<()> {
        self.last_eval = Some(self.timesteps);
        self.note_score(score);
        self.checkpoint()?
            .save(&self.dir.join("checkpoint.safetensors"))
    }

    /// Everything the run needs to continue exactly: see the module's doc and
    /// [`Trainer::restore`], whose three parts these mirror.
    pub(super) fn checkpoint(&self) -> Result<Checkpoint> {
        let mut ck = Checkpoint::default();
        self.save_learner(&mut ck)?;
        self.save_envs(&mut ck);
        self.save_counters(&mut ck)?;
        Ok(ck)
    }

    /// Weights, Adam's moments and the normalisers.
    fn save_learner(&self, ck: &mut Checkpoint) -> Result<()> {
        for (k, (name, var)) in self.ppo.net.params.vars.iter().enumerate() {
            let shape = var.dims().to_vec();
            let weights = var.flatten_all()?.to_vec1::<f32>()?;
            let adam = &self.ppo.adam;
            ck.arrays
                .insert(format!("param.{name}"), Array::F32(shape.clone(), weights));
            ck.arrays.insert(
                format!("adam.m.{name}"),
                Array::F32(shape.clone(), adam.m[k].clone()),
            );
            ck.arrays.insert(
                format!("adam.v.{name}"),
                Array::F32(shape, adam.v[k].clone()),
            );
        }
        ck.set_u64("adam_t", self.ppo.adam.t);
        for (prefix, r) in [
            ("obs_rms", &self.norm.obs.rms),
            ("ret_rms", &self.norm.reward.rms),
        ] {
            if let Some(r) = r {
                ck.put_f64s(format!("{prefix}.mean"), &r.mean);
                ck.put_f64s(format!("{prefix}.var"), &r.var);
                ck.set_f64(&format!("{prefix}.count"), r.count);
            }
        }
        ck.put_f64s("rew.returns".into(), &self.norm.reward.returns);
        Ok(())
    }

    /// Where each environment is (its episode and the actions taken in it) and the rollout's
    /// held noise, if any (`ppo.noise_hold` > 1: its values and ages).
    fn save_envs(&self, ck: &mut Checkpoint) {
        let cursors = self.venv.snapshot();
        for (i, c) in cursors.iter().enumerate() {
            let actions = Array::F32(vec![c.actions.len()], c.actions.clone());
            ck.arrays.insert(format!("env.{i}.actions"), actions);
        }
        let episodes: Vec<String> = cursors.iter().map(|c| c.episode.to_string()).collect();
        ck.meta.insert("env_episodes".into(), episodes.into());
        if !self.state.noise.is_empty() {
            let ages: Vec<f64> = self.state.noise_age.iter().map(|&n| n as f64).collect();
            ck.put_f64s("noise.values".into(), &self.state.noise);
            ck.put_f64s("noise.age".into(), &ages);
        }
    }

    /// The RNG, the counters, the evaluations so far, the episode window and the config.
    fn save_counters(&self, ck: &mut Checkpoint) -> Result<()> {
        for (name, q) in [
            ("returns", &self.window.returns),
            ("lengths", &self.window.lengths),
            ("success", &self.window.success),
        ] {
            ck.put_f64s(
                format!("window.{name}"),
                &q.iter().copied().collect::<Vec<_>>(),
            );
        }
        let rng: Vec<String> = self.rng.state().iter().map(|w| w.to_string()).collect();
        ck.meta.insert("rng".into(), rng.into());
        ck.meta.insert("config".into(), self.cfg.to_toml()?.into());
        let fingerprint = replay_fingerprint(&self.cfg);
        ck.meta.insert(FINGERPRINT.into(), fingerprint.into());
        ck.set_f64("wall_s", self.wall_s());
        ck.set_u64("updates", self.updates);
        ck.set_u64("timesteps", self.timesteps);
        ck.set_u64("episodes", self.episodes);
        if let Some(l) = self.last_eval {
            ck.set_u64("last_eval", l);
        }
        if let Some(b) = self.best_eval {
            ck.set_f64("best_eval", b);
        }
        Ok(())
    }

    fn restore(&mut self, ck: &Checkpoint, path: &Path) -> Result<()> {
        let bad = |message: String| Error::BadFile {
            path: path.into(),
            message,
        };
        // The same config, but for the end an extension moved.
        let text = ck.meta.get("config").and_then(|v| v.as_str());
        let theirs = text
            .map(|t| crate::config::parse(path, t, &[]))
            .transpose()?;
        let mut ours = self.cfg.clone();
        if let Some(c) = &theirs {
            ours.train.total_timesteps = c.train.total_timesteps;
        }
        if theirs.as_ref() != Some(&ours) {
            return Err(bad(
                "the checkpoint was written under another config.toml than the run folder holds"
                    .into(),
            ));
        }
        self.restore_learner(ck, path)?;
        self.restore_envs(ck, path)?;
        self.restore_counters(ck, path)
    }

    /// Weights, Adam's moments and the normalisers.
    fn restore_learner(&mut self, ck: &Checkpoint, path: &Path) -> Result<()> {
        let bad = |message: String| Error::BadFile {
            path: path.into(),
            message,
        };
        super::weights::load_params(&self.ppo, ck, path)?;
        for (k, (name, var)) in self.ppo.net.params.vars.iter().enumerate() {
            let n = var.elem_count();
            self.ppo.adam.m[k] = ck.f32s(path, &format!("adam.m.{name}"))?.to_vec();
            self.ppo.adam.v[k] = ck.f32s(path, &format!("adam.v.{name}"))?.to_vec();
            if self.ppo.adam.m[k].len() != n || self.ppo.adam.v[k].len() != n {
                return Err(bad(format!("Adam state of {name} has the wrong size")));
            }
        }
        self.ppo.adam.t = ck.u64_meta(path, "adam_t")?;
        for (prefix, r) in [
            ("obs_rms", &mut self.norm.obs.rms),
            ("ret_rms", &mut self.norm.reward.rms),
        ] {
            if let Some(r) = r {
                r.mean = ck.f64s(path, &format!("{prefix}.mean"))?.to_vec();
                r.var = ck.f64s(path, &format!("{prefix}.var"))?.to_vec();
                r.count = ck
                    .f64_meta(&format!("{prefix}.count"))
                    .ok_or_else(|| bad(format!("metadata lacks {prefix}.count")))?;
            }
        }
        self.norm.reward.returns = ck.f64s(path, "rew.returns")?.to_vec();
        Ok(())
    }

    /// Replays each environment to where the checkpoint left it.
    fn restore_envs(&mut self, ck: &Checkpoint, path: &Path) -> Result<()> {
        let bad = |message: String| Error::BadFile {
            path: path.into(),
            message,
        };
        let eps = ck
            .meta
            .get("env_episodes")
            .and_then(|v| v.as_array())
            .ok_or_else(|| bad("metadata lacks env_episodes".into()))?;
        let mut cursors = Vec::new();
        for (i, e) in eps.iter().enumerate() {
            let episode = e
                .as_str()
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| bad(format!("bad env_episodes[{i}]")))?;
            cursors.push(EnvCursor {
                episode,
                actions: ck.f32s(path, &format!("env.{i}.actions"))?.to_vec(),
            });
        }
        let mut raw = vec![0.0; self.state.obs.len()];
        self.venv
            .restore(&cursors, &mut raw)
            .map_err(|e| bad(format!("cannot replay the environments: {e}")))?;
        self.norm.obs.normalize(&mut raw);
        self.state.obs = raw;
        // Absent before the first rollout of a run that holds its noise, and always without.
        if let (Ok(noise), Ok(ages)) = (ck.f64s(path, "noise.values"), ck.f64s(path, "noise.age")) {
            self.state.noise = noise.to_vec();
            self.state.noise_age = ages.iter().map(|&a| a as u64).collect();
        }
        Ok(())
    }

    /// The RNG, the counters, the evaluations so far and the episode window.
    fn restore_counters(&mut self, ck: &Checkpoint, path: &Path) -> Result<()> {
        let bad = |message: String| Error::BadFile {
            path: path.into(),
            message,
        };
        let rng: Vec<u64> = ck
            .meta
            .get("rng")
            .and_then(|v| v.as_array())
            .map(|a| a.iter().filter_map(|w| w.as_str()?.parse().ok()).collect())
            .unwrap_or_default();
        let rng: [u64; 4] = rng
            .try_into()
            .map_err(|_| bad("metadata lacks the RNG state".into()))?;
        self.rng = Rng::from_state(rng).ok_or_else(|| bad("invalid RNG state".into()))?;
        self.updates = ck.u64_meta(path, "updates")?;
        self.timesteps = ck.u64_meta(path, "timesteps")?;
        self.episodes = ck.u64_meta(path, "episodes")?;
        self.last_eval = ck.u64_meta(path, "last_eval").ok();
        self.best_eval = ck.f64_meta("best_eval");
        self.wall_offset = ck.f64_meta("wall_s").unwrap_or(0.0);
        let q = |name: &str| -> Result<VecDeque<f64>> {
            Ok(ck
                .f64s(path, &format!("window.{name}"))?
                .iter()
                .copied()
                .collect())
        };
        self.window = Window {
            returns: q("returns")?,
            lengths: q("lengths")?,
            success: q("success")?,
        };
        Ok(())
    }
}

/// Checks an extension before anything is written; gives the new config and, for a finished
/// run, its end's final score.
fn extension(
    dir: &Path,
    cfg: &Config,
    overrides: &[String],
    standing: &Standing,
) -> Result<(Config, Option<f64>)> {
    for o in overrides {
        let key = o.split_once('=').map_or(o.as_str(), |(k, _)| k).trim();
        if key != EXTENDABLE {
            return Err(Error::usage(format!(
                "--set {o}: on --resume only {EXTENDABLE} can change (to extend the run)"
            )));
        }
    }
    let new = crate::config::load(&dir.join("config.toml"), overrides)?;
    let (old, n) = (cfg.train.total_timesteps, new.train.total_timesteps);
    let floor = old.max(standing.reached);
    if n <= floor {
        return Err(Error::usage(format!(
            "--set {EXTENDABLE}={n}: the run in {} is set to {old} timesteps and has reached {}; extending it needs more than {floor}",
            dir.display(),
            standing.reached
        )));
    }
    if standing.finished && !standing.checkpoint {
        return Err(Error::usage(format!(
            "the run in {} has no checkpoint.safetensors to continue from",
            dir.display()
        )));
    }
    if !standing.finished && standing.checkpoint && standing.reached >= old {
        return Err(Error::usage(format!(
            "the run in {} stopped during its final evaluation; finish it with --resume {0} first, then extend it",
            dir.display()
        )));
    }
    let score = match standing.finished {
        true => Some(end_score(&dir.join("model.safetensors"))?),
        false => None,
    };
    Ok((new, score))
}

/// The final evaluation's mean return, as model.safetensors records it.
fn end_score(path: &Path) -> Result<f64> {
    Checkpoint::load(path)?
        .f64_meta("eval_return_mean")
        .ok_or_else(|| Error::BadFile {
            path: path.into(),
            message: "records no final evaluation (eval_return_mean)".into(),
        })
}

/// Refuses a progress log that does not hold exactly the updates 1 to `updates` (the
/// checkpoint's) once cut back to them: rows cut off or edited away would leave a gap that the
/// resumed run continues past.
fn check_one_row_per_update(path: &Path, kept: &str, updates: u64) -> Result<()> {
    let idx = files::column(path, kept.lines().next().unwrap_or(""), "update")?;
    let logged: Vec<Option<u64>> = kept
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(idx).and_then(|v| v.trim().parse().ok()))
        .collect();
    let whole =
        logged.len() as u64 == updates && logged.iter().zip(1..).all(|(u, k)| *u == Some(k));
    match whole {
        true => Ok(()),
        false => Err(Error::BadFile {
            path: path.into(),
            message: format!(
                "the checkpoint is at update {updates}, but this log holds {} rows up to it, not one for each update 1 to {updates}; rows are missing, and the run cannot be continued without a gap",
                logged.len()
            ),
        }),
    }
}

/// Refuses a folder without a checkpoint whose progress log shows one was written (after
/// update `checkpoint_every`, whose row comes first): starting it again from update 0 would
/// overwrite its logs. A run killed before its first checkpoint has no row past that update
/// and starts again.
fn check_no_lost_checkpoint(dir: &Path, cfg: &Config) -> Result<()> {
    let path = dir.join("progress.csv");
    if !path.exists() {
        return Ok(());
    }
    let kept = files::rows_up_to(&path, "update", u64::MAX)?;
    let rows = kept.lines().skip(1).count() as u64;
    match rows <= cfg.train.checkpoint_every {
        true => Ok(()),
        false => Err(Error::BadFile {
            path: dir.join("checkpoint.safetensors"),
            message: format!(
                "missing, but {} logs {rows} updates (a checkpoint is written every {} updates); the run cannot be continued: remove its folder (or choose another --out) to train it again",
                path.display(),
                cfg.train.checkpoint_every
            ),
        }),
    }
}

/// Renames the earlier end's final model and episodes after its timesteps, out of the new
/// end's way (the final episodes first: model.safetensors says the end is still there).
fn retire_end(dir: &Path, timesteps: u64) -> Result<()> {
    for (name, ext) in [("final_episodes", "csv"), ("model", "safetensors")] {
        let from = dir.join(format!("{name}.{ext}"));
        if from.exists() {
            let to = dir.join(format!("{name}-{timesteps}.{ext}"));
            std::fs::rename(&from, &to).map_err(|e| Error::io(&from, e))?;
        }
    }
    Ok(())
}
