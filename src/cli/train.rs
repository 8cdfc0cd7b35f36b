//! `crane-rl train`: one training run from a TOML config, or the continuation of a killed one.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use indicatif::{ProgressBar, ProgressStyle};

use super::emit;
use crate::error::{Error, Result};
use crate::eval::EvalSummary;
use crate::run::{Control, Observer, ProgressRow, Trainer};

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// The run's TOML config (tables [env], [policy], [ppo], [train]).
    #[arg(long, conflicts_with = "resume", required_unless_present = "resume")]
    pub config: Option<PathBuf>,
    /// Continue the run in this folder from its last checkpoint.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Run seed (overrides train.seed).
    #[arg(long, conflicts_with = "resume")]
    pub seed: Option<u64>,
    /// Run folder (default: runs/<env>-<distribution>-seed<seed>).
    #[arg(long, conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// Override a config value, e.g. --set ppo.ent_coef=0.01 (repeatable). With --resume, only
    /// train.total_timesteps, beyond the run's end: that extends the run.
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub set: Vec<String>,
    /// Plain log lines even on a terminal.
    #[arg(long)]
    pub no_progress: bool,
}

/// A progress bar on a terminal, plain lines otherwise (both on stderr).
struct Reporter {
    bar: Option<ProgressBar>,
}

fn fmt(x: f64) -> String {
    if x.is_nan() {
        "-".into()
    } else {
        format!("{x:.1}")
    }
}

impl Observer for Reporter {
    fn on_update(&mut self, r: &ProgressRow) {
        let msg = format!(
            "return {}  len {}  kl {:.4}  {:.0} steps/s",
            fmt(r.ep_return_mean),
            fmt(r.ep_length_mean),
            r.stats.approx_kl,
            r.steps_per_s
        );
        match &self.bar {
            Some(b) => {
                b.set_position(r.timesteps.min(r.total_timesteps));
                b.set_message(msg);
            }
            None => eprintln!(
                "update {:>5}  timesteps {:>9}  {msg}",
                r.update, r.timesteps
            ),
        }
    }

    fn on_eval(&mut self, timesteps: u64, s: &EvalSummary, is_final: bool) -> Control {
        let what = if is_final { "final eval" } else { "eval" };
        let rates = if s.success_rate.is_nan() {
            String::new()
        } else {
            format!(
                "  success {:.2}  collision {:.2}",
                s.success_rate, s.collision_rate
            )
        };
        let line = format!(
            "{what} at {timesteps}: return {:.1} ± {:.1} over {} episodes, length {:.0}{rates}",
            s.return_mean, s.return_std, s.episodes, s.length_mean
        );
        match &self.bar {
            Some(b) => b.println(line),
            None => eprintln!("{line}"),
        }
        Control::Continue
    }
}

/// A flag the first Ctrl-C sets (the run stops after the update under way, with a checkpoint);
/// a second one ends the process at once, with the same exit code 130.
fn ctrl_c() -> Result<Arc<AtomicBool>> {
    use signal_hook::consts::SIGINT;
    let flag = Arc::new(AtomicBool::new(false));
    let failed = |e: std::io::Error| Error::Runtime(format!("cannot handle Ctrl-C: {e}"));
    // The shutdown goes first: it acts only once the flag is already set.
    signal_hook::flag::register_conditional_shutdown(SIGINT, 130, Arc::clone(&flag))
        .map_err(failed)?;
    signal_hook::flag::register(SIGINT, Arc::clone(&flag)).map_err(failed)?;
    Ok(flag)
}

pub fn run(args: &TrainArgs, out: &mut dyn Write) -> Result<()> {
    let mut trainer = match (&args.resume, &args.config) {
        (Some(dir), _) => Trainer::resume(dir, &args.set)?,
        (None, Some(path)) => {
            let mut sets = args.set.clone();
            if let Some(seed) = args.seed {
                sets.push(format!("train.seed={seed}"));
            }
            let cfg = crate::config::load(path, &sets)?;
            let dir = args
                .out
                .clone()
                .unwrap_or_else(|| crate::config::default_run_dir(&cfg));
            Trainer::start(cfg, &dir)?
        }
        (None, None) => return Err(Error::usage("give --config FILE or --resume RUN_DIR")),
    };
    let total = trainer.total_timesteps();
    let bar = (!args.no_progress && std::io::stderr().is_terminal()).then(|| {
        let b = ProgressBar::new(total);
        if let Ok(style) =
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
        {
            b.set_style(style.progress_chars("=> "));
        }
        b.set_position(trainer.timesteps());
        b
    });
    trainer.stop_on(ctrl_c()?);
    let mut rep = Reporter { bar };
    let result = trainer.run(&mut rep);
    if let Some(b) = &rep.bar {
        b.finish_and_clear();
    }
    let summary = result?;
    let s = &summary.final_eval;
    let mut text = format!(
        "run {}\nupdates {}  timesteps {}  wall {:.1} s\nfinal eval: return {:.2} ± {:.2} over {} episodes",
        summary.dir.display(),
        summary.updates,
        summary.timesteps,
        summary.wall_s,
        s.return_mean,
        s.return_std,
        s.episodes
    );
    if !s.success_rate.is_nan() {
        text += &format!(
            "  success_rate {:.3}  collision_rate {:.3}",
            s.success_rate, s.collision_rate
        );
    }
    text.push('\n');
    emit(out, &text)
}
