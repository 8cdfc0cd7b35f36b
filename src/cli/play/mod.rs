//! `crane-rl play`: run a built-in controller, a trained model or a replay of logged actions
//! on either environment and print one line per episode and a summary; optionally write a
//! per-step trace and a picture of one episode.
//!
//! One shape for both environments: everything the user gave is checked first (flags,
//! config, action file, model, output paths), the episodes run with nothing written, and
//! only then do the trace, the picture and the table appear. `controller` holds who acts,
//! `actions` the one action-file reader, `episode` the one episode loop, `crane` and `lunar`
//! their tables and traces.

use std::path::{Path, PathBuf};

use crate::cli::emit;
use crate::config::EnvConfig;
use crate::env::crane::Crane;
use crate::env::lunar::LunarLander;
use crate::env::ResetOptions;
use crate::error::{Error, Result};
use crate::render::{self, Recording};

mod actions;
mod controller;
mod crane;
mod lunar;

use crate::render::episode::{self, Played, Recorder};
use controller::Choice;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Aligned columns and a summary line, for people.
    Table,
    /// One row per episode, for scripts.
    Csv,
}

#[derive(clap::Args, Debug)]
pub struct PlayArgs {
    /// Environment: `lunar` or `crane` (default: the one --config or a trained --policy names).
    #[arg(long)]
    pub env: Option<String>,
    /// Controller: `heuristic` (lunar), `scripted` (crane), `random` (the default), `zero`, or
    /// a trained model: the path of a run's `model.safetensors` or `best_model.safetensors`.
    #[arg(long, conflicts_with = "actions")]
    pub policy: Option<String>,
    /// A TOML config whose [env] table sets the environment (a training config, or a tuner's,
    /// whose [tune] table is skipped).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a config value, e.g. --set env.enable_wind=true (repeatable).
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub set: Vec<String>,
    /// With a trained --policy: its deterministic action, `mean`, `mode` or `median`, instead
    /// of the model's own `[policy] deterministic`. With --seed 1000000000 the episodes are
    /// a run's validation episodes, so a choice between them can be made without the test
    /// episodes.
    #[arg(long, value_name = "KIND")]
    pub deterministic: Option<String>,
    /// Number of episodes; episode i uses seed `seed + i`.
    #[arg(long, default_value_t = 10)]
    pub episodes: u64,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_enum, default_value_t = Format::Table)]
    pub format: Format,
    /// Crane only: pin the start joints `q0,q1,q2,q3` (rad, rad, m, m).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub start: Option<Vec<f64>>,
    /// Crane only: pin the goal `x,y,z` (m).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub goal: Option<Vec<f64>>,
    /// Replay logged commands from a CSV file, one row of action values per step.
    #[arg(long)]
    pub actions: Option<PathBuf>,
    /// Write a per-step trace CSV of the shown episode (the first unless --render-episode).
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Add a `value` column to --trace: the critic of this trained model (a run's
    /// model.safetensors) at each state of the shown episode, whoever acts. Its units are the
    /// rewards it was trained on (divided by the running return std if its config set
    /// `normalize_reward`).
    #[arg(long, value_name = "MODEL", requires = "trace")]
    pub critic: Option<PathBuf>,
    /// Draw the shown episode: `.gif` animates it, `.svg` or `.png` is a still of the whole
    /// trajectory.
    #[arg(long)]
    pub render: Option<PathBuf>,
    /// Keep every K-th step in the animation (the last step is always kept).
    #[arg(long, value_name = "K", default_value_t = 1, requires = "render")]
    pub render_every: u64,
    /// Which episode --render and --trace show, counting from 0 (default 0, the first).
    #[arg(long, value_name = "J")]
    pub render_episode: Option<u64>,
}

/// A file the run will write: refused now if it cannot be, so nothing else is written.
fn check_output(flag: &str, path: &Path) -> Result<()> {
    if path.is_dir() {
        return Err(Error::usage(format!(
            "{flag} {}: is a folder",
            path.display()
        )));
    }
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Err(Error::usage(format!(
            "{flag} {}: no folder {}",
            path.display(),
            dir.display()
        )));
    }
    Ok(())
}

/// Writes an output the user named; failing to is the user's to fix (exit 2).
fn write_output(path: &Path, bytes: &[u8]) -> Result<()> {
    crate::run::files::write_atomic(path, bytes).map_err(|e| match e {
        Error::Io { path, source } => Error::BadFile {
            path,
            message: format!("cannot write: {source}"),
        },
        other => other,
    })
}

/// Refuses a trained model whose environment is not the one played, or whose observations
/// differ in number (`flag` and `shown` name it in the message).
fn check_fits(
    flag: &str,
    shown: &str,
    m: &crate::run::TrainedPolicy,
    env: &EnvConfig,
) -> Result<()> {
    let id = env.id();
    let trained_on = m.config.env.make()?.observation_space().dim();
    let here = env.make()?.observation_space().dim();
    if m.config.env.id() != id || trained_on != here {
        return Err(Error::usage(format!(
            "{flag} {shown}: trained on --env {} with {trained_on} observations; this {id} has {here}",
            m.config.env.id()
        )));
    }
    Ok(())
}

/// The trained model `--policy` names, if it names a file.
fn trained(args: &PlayArgs) -> Result<Option<crate::run::TrainedPolicy>> {
    let kind = match &args.deterministic {
        Some(k) => Some(crate::policy::Deterministic::parse(k).ok_or_else(|| {
            Error::usage(format!("--deterministic {k}: one of mean, mode, median"))
        })?),
        None => None,
    };
    match &args.policy {
        Some(p) if p.ends_with(".safetensors") => {
            let mut m = crate::run::TrainedPolicy::load(Path::new(p))?;
            if let Some(k) = kind {
                m.config.policy.deterministic = k;
            }
            Ok(Some(m))
        }
        _ if kind.is_some() => Err(Error::usage(
            "--deterministic: give a trained model with --policy FILE.safetensors",
        )),
        _ => Ok(None),
    }
}

/// The environment's settings: --config (with --set), else the trained model's, else the
/// defaults of --env, with --set applied by the config loader in every case.
fn env_config(args: &PlayArgs, model: Option<&crate::run::TrainedPolicy>) -> Result<EnvConfig> {
    // Play reads only the environment's settings: any other --set would be dropped unseen.
    if let Some(s) = args
        .set
        .iter()
        .find(|s| !s.trim_start().starts_with("env."))
    {
        let hint = match s.trim_start().starts_with("policy.deterministic") {
            true => "; a trained policy's action kind is --deterministic KIND",
            false => "",
        };
        return Err(Error::usage(format!(
            "--set {s}: play changes the [env] table only (--set env.KEY=VALUE){hint}"
        )));
    }
    if let Some(path) = &args.config {
        // A tuner's config holds a training config and its [tune] table, which play skips.
        let tune = std::fs::read_to_string(path)
            .ok()
            .and_then(|t| t.parse::<toml::Table>().ok())
            .is_some_and(|t| t.contains_key("tune"));
        return Ok(match tune {
            true => crate::tune::space::load(path, &args.set)?.1.env,
            false => crate::config::load(path, &args.set)?.env,
        });
    }
    if let Some(m) = model {
        if args.set.is_empty() {
            return Ok(m.config.env.clone());
        }
        let text = m.config.to_toml()?;
        let path = Path::new(args.policy.as_deref().unwrap_or("--policy"));
        return Ok(crate::config::parse(path, &text, &args.set)?.env);
    }
    let env = match args.env.as_deref() {
        Some(e) if crate::env::kind::kind(e).is_some() => e,
        Some(other) => {
            return Err(Error::usage(format!(
                "--env: unknown environment `{other}` (known: {})",
                crate::env::kind::ids()
            )))
        }
        None => {
            return Err(Error::usage(
                "give --env lunar|crane, --config FILE or a trained --policy",
            ))
        }
    };
    let text = format!("[env]\nid = \"{env}\"\n");
    Ok(crate::config::parse(Path::new("--env"), &text, &args.set)?.env)
}

/// Everything checked before the first episode.
struct Plan {
    env: EnvConfig,
    choice: Choice,
    options: ResetOptions,
    /// The episode the trace and the picture show.
    shown: u64,
    /// `--critic`: the model whose values the trace adds.
    critic: Option<crate::run::TrainedPolicy>,
    picture: Option<(PathBuf, render::Format)>,
}

fn plan(args: &PlayArgs) -> Result<Plan> {
    let shown = shown_episode(args)?;
    let picture = outputs(args)?;
    let model = trained(args)?;
    let env = env_config(args, model.as_ref())?;
    let id = env.id();
    if let Some(given) = args.env.as_deref().filter(|e| *e != id) {
        return Err(Error::usage(format!(
            "--env {given}, but the config or model is for --env {id}"
        )));
    }
    if !env.kind().pins_start_and_goal && (args.start.is_some() || args.goal.is_some()) {
        return Err(Error::usage(
            "--start and --goal pin the crane's start joints and goal; --env lunar has neither",
        ));
    }
    let choice = choice(args, model, &env)?;
    let critic = match &args.critic {
        Some(path) => {
            let m = crate::run::TrainedPolicy::load(path)?;
            check_fits("--critic", &path.display().to_string(), &m, &env)?;
            Some(m)
        }
        None => None,
    };
    let mut options = ResetOptions::default();
    if let Some(q) = &args.start {
        options.values.insert("start".into(), q.clone());
    }
    if let Some(g) = &args.goal {
        options.values.insert("goal".into(), g.clone());
    }
    Ok(Plan {
        env,
        choice,
        options,
        shown,
        critic,
        picture,
    })
}

/// The episode the trace and the picture show, once the episode count, the seeds and the
/// render interval are checked.
fn shown_episode(args: &PlayArgs) -> Result<u64> {
    if args.episodes == 0 {
        return Err(Error::usage("--episodes must be at least 1"));
    }
    if args.seed.checked_add(args.episodes - 1).is_none() {
        return Err(Error::usage(format!(
            "--seed {} with --episodes {}: the last episode's seed would pass {} (episode i uses seed --seed + i)",
            args.seed,
            args.episodes,
            u64::MAX
        )));
    }
    if args.render_every == 0 {
        return Err(Error::usage("--render-every must be at least 1"));
    }
    let shown = args.render_episode.unwrap_or(0);
    if shown >= args.episodes {
        return Err(Error::usage(format!(
            "--render-episode {shown}: there are only {} episodes (0 to {})",
            args.episodes,
            args.episodes - 1
        )));
    }
    Ok(shown)
}

/// The picture to write (`--render`, its format from the extension); it and the trace
/// (`--trace`) checked to be writable.
fn outputs(args: &PlayArgs) -> Result<Option<(PathBuf, render::Format)>> {
    let picture = match &args.render {
        Some(path) => {
            let format = render::Format::from_path(path).ok_or_else(|| {
                Error::usage(format!(
                    "--render {}: unknown picture format (known: {})",
                    path.display(),
                    render::Format::EXTENSIONS
                ))
            })?;
            check_output("--render", path)?;
            Some((path.clone(), format))
        }
        None => None,
    };
    if let Some(path) = &args.trace {
        check_output("--trace", path)?;
    }
    Ok(picture)
}

/// What acts: logged actions (`--actions`), a trained model or a named controller.
fn choice(
    args: &PlayArgs,
    model: Option<crate::run::TrainedPolicy>,
    env: &EnvConfig,
) -> Result<Choice> {
    let id = env.id();
    Ok(match (&args.actions, model) {
        (Some(path), _) => Choice::Replay(actions::read(path, env.kind().action_names)?),
        (None, Some(m)) => {
            check_fits("--policy", args.policy.as_deref().unwrap_or(""), &m, env)?;
            Choice::Model(Box::new(m))
        }
        (None, None) => {
            let name = args.policy.as_deref().unwrap_or("random");
            Choice::named(name, env.kind()).ok_or_else(|| {
                Error::usage(format!(
                    "--policy: unknown {id} policy `{name}` (known: {}, or a model's .safetensors file)",
                    Choice::names(env.kind())
                ))
            })?
        }
    })
}

/// Every episode, the shown one recorded if anything is to be written of it, and the
/// critic's value of each of the shown episode's states (with --critic; else empty).
fn episodes<E: crate::env::Env, R: Recorder<E>>(
    args: &PlayArgs,
    plan: &Plan,
    env: &mut E,
    crane_cfg: Option<&crate::env::crane::CraneConfig>,
) -> Result<(Vec<Played<R>>, Vec<f32>)> {
    let record = args.trace.is_some() || plan.picture.is_some();
    let dim = env.action_space().dim();
    let mut played = Vec::new();
    let mut states: Vec<f32> = Vec::new();
    for i in 0..args.episodes {
        let seed = args.seed + i;
        let mut controller = plan.choice.controller(seed, crane_cfg);
        let shown = record && i == plan.shown;
        let keep = shown && plan.critic.is_some();
        let act = |obs: &[f32], step: usize| {
            if keep {
                states.extend_from_slice(obs);
            }
            controller.act(obs, step, dim)
        };
        let p = episode::play(env, seed, &plan.options, act, shown)?;
        // The state after the last step: `act` saw it too unless the episode ended there.
        if let (true, Some(last)) = (keep, p.last.as_ref().filter(|s| s.done())) {
            states.extend_from_slice(&last.obs);
        }
        played.push(p);
    }
    let values = match &plan.critic {
        Some(m) => m.values(&states)?,
        None => Vec::new(),
    };
    Ok((played, values))
}

/// The trace with a `value` column: one value per state row, in order (the trace itself when
/// there are none). A replay that ran out of rows before its first step has one state, as
/// its trace has one row.
fn with_values(trace: &str, values: &[f32]) -> String {
    if values.is_empty() {
        return trace.to_string();
    }
    let mut out = String::with_capacity(trace.len() + 12 * values.len());
    let mut lines = trace.lines();
    if let Some(header) = lines.next() {
        out.push_str(header);
        out.push_str(",value\n");
    }
    for (line, v) in lines.zip(values) {
        out.push_str(line);
        out.push_str(&format!(",{v}\n"));
    }
    out
}

pub fn run(args: &PlayArgs, out: &mut dyn std::io::Write) -> Result<()> {
    let plan = plan(args)?;
    let (text, trace, recording) = match &plan.env {
        EnvConfig::Crane(c) => {
            let mut env = Crane::new(c.clone())?;
            let (mut played, values) = episodes(args, &plan, &mut env, Some(c))?;
            let rec = played
                .get_mut(plan.shown as usize)
                .and_then(|p| p.recording.take());
            let trace = rec.as_ref().map(|r| with_values(&crane::trace(r), &values));
            (
                crane::report(&played, args.format),
                trace,
                rec.map(Recording::Crane),
            )
        }
        EnvConfig::Lunar(c) => {
            let mut env = LunarLander::new(c.clone())?;
            let (mut played, values) = episodes(args, &plan, &mut env, None)?;
            let rec = played
                .get_mut(plan.shown as usize)
                .and_then(|p| p.recording.take());
            let trace = rec.as_ref().map(|r| with_values(&lunar::trace(r), &values));
            (
                lunar::report(&played, args.format),
                trace,
                rec.map(Recording::Lunar),
            )
        }
    };
    // Everything is computed; only now does anything appear.
    let picture = match (&plan.picture, &recording) {
        (Some((path, format)), Some(rec)) => {
            let every = usize::try_from(args.render_every).unwrap_or(usize::MAX);
            Some((path, render::render_episode(rec, *format, every)?))
        }
        _ => None,
    };
    if let (Some(path), Some(t)) = (&args.trace, &trace) {
        write_output(path, t.as_bytes())?;
    }
    if let Some((path, bytes)) = picture {
        write_output(path, &bytes)?;
    }
    emit(out, &text)
}
