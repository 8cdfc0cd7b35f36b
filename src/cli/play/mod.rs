//! `crane-rl play`: run a built-in controller (or replay logged actions) on an environment and
//! print one line per episode and a summary.

use std::io::Write;
use std::path::PathBuf;

use crate::error::{Error, Result};

mod crane;
mod lunar;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Aligned columns and a summary line, for people.
    Table,
    /// One row per episode, for scripts.
    Csv,
}

#[derive(clap::Args, Debug)]
pub struct PlayArgs {
    /// Environment: `lunar` or `crane`.
    #[arg(long)]
    pub env: String,
    /// Controller: `heuristic` (lunar), `scripted` (crane), `random`, `zero`, or a trained
    /// model: the path of a run's `model.safetensors` or `best_model.safetensors`.
    #[arg(long, default_value = "random")]
    pub policy: String,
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
    /// Write a per-step trace CSV of the (first) episode.
    #[arg(long)]
    pub trace: Option<PathBuf>,
}

/// The trained model `--policy` names, if it names a file, checked against `--env`.
fn trained(args: &PlayArgs) -> Result<Option<crate::run::TrainedPolicy>> {
    if !args.policy.ends_with(".safetensors") {
        return Ok(None);
    }
    let p = crate::run::TrainedPolicy::load(std::path::Path::new(&args.policy))?;
    let id = p.config.env.id();
    if id != args.env {
        return Err(Error::usage(format!(
            "--policy {} was trained on --env {id}, not {}",
            args.policy, args.env
        )));
    }
    Ok(Some(p))
}

pub fn run(args: &PlayArgs, out: &mut dyn Write) -> Result<()> {
    if args.episodes == 0 {
        return Err(Error::usage("--episodes must be at least 1"));
    }
    match args.env.as_str() {
        "lunar" => lunar::run(args, out),
        "crane" => crane::run(args, out),
        other => Err(Error::usage(format!(
            "--env: unknown environment `{other}` (known: lunar, crane)"
        ))),
    }
}
