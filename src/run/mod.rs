//! One training run: its folder, logs, periodic evaluation, checkpoints and resume.
//!
//! A run folder holds `config.toml` (the resolved config, every default written out),
//! `progress.csv` (one row per update), `eval.csv` (periodic deterministic evaluations on the
//! validation episodes, and the final one), `final_episodes.csv` (the final evaluation's
//! episodes), `checkpoint.safetensors` (everything needed to continue), `best_model.safetensors`
//! (the weights that scored the best periodic evaluation mean return so far; the untrained
//! policy is never evaluated, as in SB3's EvalCallback) and, at the end, `model.safetensors`
//! (the final weights and observation statistics). Test episodes are `crane-rl eval`'s alone
//! ([`eval::SeedSet`]).
//!
//! Resume is exact: the checkpoint holds the weights, Adam's moments, the normalisers, the RNG
//! state, the counters and each environment's replay cursor, and the logs are cut back to the
//! checkpoint, so a killed and resumed run ends with the same files as an uninterrupted one
//! (see `resume.rs`, which also extends a finished run). `weights.rs` holds the model files'
//! format: written at the end and for the best model, read back as a [`TrainedPolicy`]. [`table`]
//! reads a run's CSV files back, for the sweeper's summary and for `report`. [`Trainer::stop_on`] stops a run at
//! the next update with a checkpoint (Ctrl-C).

pub mod checkpoint;
pub mod files;
mod logs;
mod resume;
pub mod table;
mod weights;

use logs::Window;
pub use logs::{ProgressRow, EVAL_HEADER, PROGRESS_HEADER};
pub use weights::TrainedPolicy;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

use files::{cell, write_atomic, CsvLog};

use crate::config::{Config, EvalActions, LrSchedule};
use crate::env::{Env, VecEnv};
use crate::error::{Error, Result};
use crate::eval::{self, EvalSummary};
use crate::nn::network::NetSpec;
use crate::ppo::rollout::RolloutState;
use crate::ppo::{
    collect_rollout, Normalizers, ObsNormalizer, Ppo, RewardScaler, RolloutBuffer, UpdateError,
};
use crate::rng::{derive_seed, Rng};

/// Trainings this process runs at once (the sweeper's and tuner's `--jobs`); a run's
/// `env_threads = "auto"` takes its share of the cores.
static TRAININGS_AT_ONCE: AtomicUsize = AtomicUsize::new(1);

/// Tells the runs started from now on that `n` trainings share this machine's cores.
pub fn set_trainings_at_once(n: usize) {
    TRAININGS_AT_ONCE.store(n.max(1), Ordering::Relaxed);
}

/// The cores a run started now may take: the machine's, shared by the trainings at once.
fn cores_per_training() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (cores / TRAININGS_AT_ONCE.load(Ordering::Relaxed)).max(1)
}

/// What an [`Observer`] tells the run after an evaluation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    Continue,
    /// Stop after this evaluation (a pruned trial): no further updates, no final evaluation.
    Stop,
}

/// Where the run reports as it goes (the CLI's progress bar, plain lines, a tuner's pruner).
pub trait Observer {
    fn on_update(&mut self, row: &ProgressRow);
    /// Called after every evaluation on the validation episodes; the answer after a periodic
    /// one may stop the run.
    fn on_eval(&mut self, timesteps: u64, summary: &EvalSummary, is_final: bool) -> Control;
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunSummary {
    pub dir: PathBuf,
    pub updates: u64,
    pub timesteps: u64,
    /// The final evaluation, or for a run stopped by its observer the last periodic one.
    pub final_eval: EvalSummary,
    /// Set when the observer stopped the run after the evaluation at these timesteps.
    pub stopped_at: Option<u64>,
    pub wall_s: f64,
}

/// The most evaluation episodes run at once, one environment each: their observations go
/// through the policy as one batch (see [`eval::run_episodes_batched`]).
pub const EVAL_BATCH: u64 = 32;

/// How many evaluation environments a run keeps: enough for its largest evaluation.
fn eval_batch(t: &crate::config::TrainConfig) -> u64 {
    t.eval_episodes
        .max(t.final_eval_episodes)
        .clamp(1, EVAL_BATCH)
}

pub struct Trainer {
    cfg: Config,
    dir: PathBuf,
    ppo: Ppo,
    venv: VecEnv,
    /// One environment per evaluation episode run at once (up to [`EVAL_BATCH`]).
    eval_envs: Vec<Box<dyn Env>>,
    state: RolloutState,
    norm: Normalizers,
    rng: Rng,
    buf: RolloutBuffer,
    updates: u64,
    timesteps: u64,
    episodes: u64,
    last_eval: Option<u64>,
    /// The best evaluation mean return so far (SB3's EvalCallback keeps that model too).
    best_eval: Option<f64>,
    window: Window,
    wall_offset: f64,
    started: Instant,
    progress: CsvLog,
    evals: CsvLog,
    /// Set by Ctrl-C: stop after the update under way.
    interrupt: Option<Arc<AtomicBool>>,
}

/// Most memory the rollout buffer may take; a config that needs more is refused before the
/// run starts rather than aborting in the allocator.
pub const MAX_ROLLOUT_BYTES: u64 = 4 << 30;

fn check_memory(cfg: &Config, obs_dim: usize, act_dim: usize) -> Result<()> {
    let o = &cfg.ppo;
    match RolloutBuffer::bytes(o.n_steps, o.n_envs, obs_dim, act_dim) {
        Some(b) if b <= MAX_ROLLOUT_BYTES => Ok(()),
        b => Err(Error::usage(format!(
            "[ppo] n_envs × n_steps = {} × {} transitions need {} of rollout memory; at most {} GiB is allowed",
            o.n_envs,
            o.n_steps,
            b.map_or("more than 2^64 bytes".into(), |b| format!("{:.1} GiB", b as f64 / (1u64 << 30) as f64)),
            MAX_ROLLOUT_BYTES >> 30
        ))),
    }
}

/// The networks a training of `cfg` builds, their sizes read off one of its environments
/// (for `benches/gemm.rs`, which times the shipped configs' networks).
pub fn network_of(cfg: &Config) -> Result<NetSpec> {
    let env = cfg.env.make()?;
    Ok(net_spec(
        cfg,
        env.observation_space().dim(),
        env.action_space().dim(),
    ))
}

fn net_spec(cfg: &Config, obs_dim: usize, act_dim: usize) -> NetSpec {
    let p = &cfg.policy;
    NetSpec {
        obs_dim,
        act_dim,
        actor_hidden: p.actor_hidden.clone(),
        critic_hidden: p.critic_hidden.clone(),
        activation: p.activation,
        log_std: crate::policy::family(&p.distribution)
            .is_ok_and(|f| f.has_log_std)
            .then_some((p.log_std, p.log_std_init)),
    }
}

impl Trainer {
    /// Builds everything a run needs, in memory only.
    fn build(cfg: Config, dir: PathBuf, progress: CsvLog, evals: CsvLog) -> Result<Self> {
        let o = &cfg.ppo;
        let envs = (0..o.n_envs)
            .map(|_| cfg.env.make())
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let threads = cfg
            .train
            .env_threads
            .resolve(o.n_envs, cores_per_training());
        let venv = VecEnv::new(envs, cfg.train.seed, threads)?;
        let (od, ad) = (venv.obs_dim(), venv.act_dim());
        let mut rng = Rng::seed_from(derive_seed(cfg.train.seed, 0x005E_ED0F_A6E7));
        let dist = crate::policy::by_name(&cfg.policy.distribution)?;
        let ppo = Ppo::new(net_spec(&cfg, od, ad), dist, cfg.ppo.clone(), &mut rng)?;
        Ok(Trainer {
            eval_envs: (0..eval_batch(&cfg.train))
                .map(|_| cfg.env.make())
                .collect::<std::result::Result<Vec<_>, _>>()?,
            norm: Normalizers {
                obs: ObsNormalizer::new(o.normalize_obs, od),
                reward: RewardScaler::new(o.normalize_reward, o.n_envs, o.gamma),
            },
            buf: RolloutBuffer::new(o.n_steps, o.n_envs, od, ad),
            state: RolloutState::new(vec![0.0; o.n_envs * od]),
            ppo,
            venv,
            rng,
            updates: 0,
            timesteps: 0,
            episodes: 0,
            last_eval: None,
            best_eval: None,
            window: Window::default(),
            wall_offset: 0.0,
            started: Instant::now(),
            progress,
            evals,
            interrupt: None,
            dir,
            cfg,
        })
    }

    /// Starts a new run in `dir`, which must not hold a run already.
    pub fn start(cfg: Config, dir: &Path) -> Result<Self> {
        if dir.join("config.toml").exists() || dir.join("checkpoint.safetensors").exists() {
            return Err(Error::usage(format!(
                "{} already holds a run; continue it with --resume {0}, or choose another --out",
                dir.display()
            )));
        }
        // Everything that can refuse the config does so before a file is written.
        let env = cfg.env.make()?;
        check_memory(
            &cfg,
            env.observation_space().dim(),
            env.action_space().dim(),
        )?;
        if dir.exists() && !dir.is_dir() {
            return Err(Error::usage(format!(
                "--out {}: is a file, not a folder",
                dir.display()
            )));
        }
        crate::policy::by_name(&cfg.policy.distribution)?;
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        write_atomic(&dir.join("config.toml"), cfg.to_toml()?.as_bytes())?;
        Self::from_scratch(cfg, dir)
    }

    /// A run at update 0 in a folder that holds its config.toml; the logs start empty.
    fn from_scratch(cfg: Config, dir: &Path) -> Result<Self> {
        let progress = CsvLog::create(&dir.join("progress.csv"), PROGRESS_HEADER)?;
        let evals = CsvLog::create(&dir.join("eval.csv"), EVAL_HEADER)?;
        let mut t = Self::build(cfg, dir.to_path_buf(), progress, evals)?;
        let mut raw = vec![0.0; t.state.obs.len()];
        t.venv.reset(&mut raw)?;
        t.norm.obs.apply(&mut raw, true);
        t.state.obs = raw;
        Ok(t)
    }

    pub fn total_timesteps(&self) -> u64 {
        self.cfg.train.total_timesteps
    }

    pub fn timesteps(&self) -> u64 {
        self.timesteps
    }

    fn wall_s(&self) -> f64 {
        self.wall_offset + self.started.elapsed().as_secs_f64()
    }

    fn evaluate(
        &mut self,
        episodes: u64,
        is_final: bool,
        observer: &mut dyn Observer,
    ) -> Result<(EvalSummary, Control)> {
        let mode = match self.cfg.train.eval_actions {
            EvalActions::Deterministic => eval::Mode::Deterministic(self.cfg.policy.deterministic),
            EvalActions::Sampled => eval::Mode::Stochastic,
        };
        let eps = eval::run_episodes_batched(
            &self.ppo,
            &mut self.eval_envs,
            &self.norm.obs,
            mode,
            eval::SeedSet::Validation,
            (0, episodes),
        )?;
        let s = eval::summarize(&eps);
        self.evals.row(&[
            self.timesteps.to_string(),
            self.updates.to_string(),
            s.episodes.to_string(),
            cell(s.return_mean),
            cell(s.return_std),
            cell(s.length_mean),
            cell(s.success_rate),
            cell(s.collision_rate),
            cell(s.success_length_mean),
            u8::from(is_final).to_string(),
            format!("{:.3}", self.wall_s()),
        ])?;
        if is_final {
            let mut text = String::from("seed,return,length,success,collision\n");
            for e in &eps {
                text += &format!(
                    "{},{},{},{},{}\n",
                    e.seed,
                    e.episode_return,
                    e.length,
                    cell(e.success),
                    cell(e.collision)
                );
            }
            write_atomic(&self.dir.join("final_episodes.csv"), text.as_bytes())?;
        }
        // The final evaluation competes too: with eval_freq = 0 it is the only candidate.
        if self.note_score(s.return_mean) {
            self.save_weights("best_model.safetensors", Some(&s))?;
        }
        let control = observer.on_eval(self.timesteps, &s, is_final);
        Ok((s, control))
    }

    /// Keeps `score` as the best evaluation if it is; says whether it was.
    fn note_score(&mut self, score: f64) -> bool {
        let best = self.best_eval.is_none_or(|b| score > b);
        if best {
            self.best_eval = Some(score);
        }
        best
    }

    fn lrs(&self) -> (f64, f64) {
        let o = &self.cfg.ppo;
        let f = match o.lr_schedule {
            LrSchedule::Constant => 1.0,
            LrSchedule::Linear => {
                (1.0 - self.timesteps as f64 / self.cfg.train.total_timesteps as f64).max(0.0)
            }
        };
        (o.actor_lr * f, o.critic_lr * f)
    }

    /// Asks the run to stop at its next safe point (after the update under way) once `flag` is
    /// set, as Ctrl-C does: it writes a checkpoint and returns [`Error::Interrupted`].
    pub fn stop_on(&mut self, flag: Arc<AtomicBool>) {
        self.interrupt = Some(flag);
    }

    fn interrupted(&self) -> bool {
        self.interrupt
            .as_ref()
            .is_some_and(|f| f.load(Ordering::SeqCst))
    }

    /// Trains to `total_timesteps`, evaluating and checkpointing on the way.
    pub fn run(&mut self, observer: &mut dyn Observer) -> Result<RunSummary> {
        let total = self.cfg.train.total_timesteps;
        let eval_freq = self.cfg.train.eval_freq;
        while self.timesteps < total {
            let row = self.update_once()?;
            self.log_progress(&row)?;
            observer.on_update(&row);
            let mut control = Control::Continue;
            let mut last = None;
            if eval_freq > 0
                && self.timesteps / eval_freq > self.last_eval.unwrap_or(0) / eval_freq
                && self.timesteps < total
            {
                let (s, c) = self.evaluate(self.cfg.train.eval_episodes, false, observer)?;
                self.last_eval = Some(self.timesteps);
                (control, last) = (c, Some(s));
            }
            let interrupted = self.interrupted();
            if self.updates.is_multiple_of(self.cfg.train.checkpoint_every)
                || self.timesteps >= total
                || control == Control::Stop
                || interrupted
            {
                self.progress.sync()?;
                self.evals.sync()?;
                self.checkpoint()?
                    .save(&self.dir.join("checkpoint.safetensors"))?;
            }
            if let (Control::Stop, Some(s)) = (control, last) {
                return Ok(self.summary(s, Some(self.timesteps)));
            }
            if interrupted {
                return Err(Error::Interrupted(format!(
                    "interrupted after update {} ({} timesteps), checkpoint written; continue with: crane-rl train --resume {}",
                    self.updates,
                    self.timesteps,
                    self.dir.display()
                )));
            }
        }
        let (final_eval, _) = self.evaluate(self.cfg.train.final_eval_episodes, true, observer)?;
        self.save_weights("model.safetensors", Some(&final_eval))?;
        Ok(self.summary(final_eval, None))
    }

    /// One rollout and one PPO update; the row it logs.
    fn update_once(&mut self) -> Result<ProgressRow> {
        let t0 = Instant::now();
        let batch = (self.cfg.ppo.n_steps * self.cfg.ppo.n_envs) as u64;
        let next_update = self.updates + 1;
        let stopped = |what: String| {
            let ckpt = self.dir.join("checkpoint.safetensors");
            let last = match ckpt.exists() {
                true => format!("The last good checkpoint is {}", ckpt.display()),
                false => "No checkpoint was written before it".to_string(),
            };
            Error::Runtime(format!(
                "update {next_update}: {what}; training stopped. {last}"
            ))
        };
        let rs = collect_rollout(
            &self.ppo,
            &mut self.venv,
            &mut self.state,
            &mut self.buf,
            &mut self.norm,
            &mut self.rng,
        )
        .map_err(|e| match e {
            Error::Runtime(m) => stopped(format!("rollout: {m}")),
            other => other,
        })?;
        let rollout_s = t0.elapsed().as_secs_f64();
        self.timesteps += batch;
        for e in &rs.ends {
            self.episodes += 1;
            self.window
                .push(e.episode_return, e.length as f64, eval::outcome(&e.info).0);
        }
        let lrs = self.lrs();
        let t1 = Instant::now();
        let stats = self
            .ppo
            .update(&self.buf, lrs, &mut self.rng)
            .map_err(|e| match e {
                UpdateError::Tensor(t) => Error::Tensor(t),
                other => stopped(other.to_string()),
            })?;
        let update_s = t1.elapsed().as_secs_f64();
        self.updates = next_update;
        Ok(ProgressRow {
            update: self.updates,
            timesteps: self.timesteps,
            total_timesteps: self.cfg.train.total_timesteps,
            episodes: self.episodes,
            ep_return_mean: Window::mean(&self.window.returns),
            ep_length_mean: Window::mean(&self.window.lengths),
            ep_success_rate: Window::mean(&self.window.success),
            stats,
            lrs,
            steps_per_s: batch as f64 / (rollout_s + update_s),
            rollout_s,
            env_s: rs.env_s,
            update_s,
            wall_s: self.wall_s(),
        })
    }

    fn summary(&self, final_eval: EvalSummary, stopped_at: Option<u64>) -> RunSummary {
        RunSummary {
            dir: self.dir.clone(),
            updates: self.updates,
            timesteps: self.timesteps,
            final_eval,
            stopped_at,
            wall_s: self.wall_s(),
        }
    }

    fn log_progress(&mut self, r: &ProgressRow) -> Result<()> {
        self.progress.row(&r.cells())
    }

    /// Weights and observation statistics (the final or the best model), with the evaluation
    /// that scored them.
    fn save_weights(&self, file: &str, scored: Option<&EvalSummary>) -> Result<()> {
        weights::save(
            &self.ppo,
            &self.norm.obs,
            &self.cfg,
            self.timesteps,
            scored,
            &self.dir.join(file),
        )
    }
}
