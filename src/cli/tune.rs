//! `crane-rl tune`: a TPE study over a config's `[tune]` space, in an SQLite file that Optuna
//! and optuna-dashboard open; `--jobs N` starts N worker processes sharing it.

use std::io::Write;
use std::path::PathBuf;

use super::emit;
use crate::error::{Error, Result};
use crate::store::db::Location;
use crate::store::TrialState;
use crate::tune::study::{Event, Study, StudyOptions};

#[derive(clap::Args, Debug)]
pub struct TuneArgs {
    /// A training config with a [tune] table (metric, direction, budget, params).
    #[arg(long)]
    pub config: PathBuf,
    /// The number of finished (complete or pruned) trials the study should hold.
    #[arg(long, default_value_t = 100)]
    pub trials: u64,
    /// The study: an SQLite file (default: <out>/study.db) or a PostgreSQL database,
    /// postgresql://user@host:port/db (password from the URL, PGPASSWORD or ~/.pgpass).
    #[arg(long)]
    pub storage: Option<String>,
    /// The study's name in the file (default: the config's file name).
    #[arg(long)]
    pub study: Option<String>,
    /// The study folder: trial runs, trials.csv, best-1..3.toml (default: runs/tune-<study>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker processes sharing the study.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub jobs: u64,
    /// The sampler seed (each trial's sampler is seeded from it and the trial number).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Enqueue the trials of this TOML (`"ppo.actor_lr" = 3e-4`, or [[trial]] tables) first.
    #[arg(long)]
    pub enqueue: Option<PathBuf>,
    /// Override a config value, e.g. --set ppo.n_envs=4 (repeatable).
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub set: Vec<String>,
    /// Run as one worker of a `--jobs` study (set by the parent process).
    #[arg(long, hide = true)]
    pub worker: bool,
}

fn options(args: &TuneArgs) -> Result<StudyOptions> {
    let name = match &args.study {
        Some(s) => s.clone(),
        None => args
            .config
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .ok_or_else(|| Error::usage("give --study NAME"))?,
    };
    if name.is_empty() || name.len() > 512 {
        return Err(Error::usage("--study: a name of 1 to 512 characters"));
    }
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("tune-{name}")));
    Ok(StudyOptions {
        config: args.config.clone(),
        sets: args.set.clone(),
        storage: match &args.storage {
            Some(s) => Location::parse(s)?,
            None => Location::Sqlite(dir.join("study.db")),
        },
        name,
        dir,
        n_trials: args.trials,
        seed: args.seed,
    })
}

fn line(ev: &Event) -> String {
    match ev {
        Event::Stale(n) => format!(
            "trials {n:?} were left running by a stopped worker: marked FAIL and re-queued\n"
        ),
        Event::Finished {
            number,
            params,
            state,
            value,
            reason,
            best,
        } => {
            let v = value.map_or("-".into(), |v| format!("{v:.4}"));
            let b = best.map_or("-".into(), |(n, v)| format!("{v:.4} (trial {n})"));
            let why = match (state, reason) {
                (TrialState::Fail, Some(r)) => format!("  reason: {r}"),
                _ => String::new(),
            };
            format!(
                "trial {number:>4}  {:<8}  value {v}  best {b}  {params}{why}\n",
                state.name()
            )
        }
    }
}

pub fn run(args: &TuneArgs, out: &mut dyn Write) -> Result<()> {
    let opts = options(args)?;
    // Everything that can refuse the config, the space, the enqueued trials or the file does
    // so before a trial; a bad --enqueue file before the study file is even made.
    let enqueued = match &args.enqueue {
        Some(q) => {
            let (file, _) = crate::tune::space::load(&opts.config, &opts.sets)?;
            Some(crate::tune::study::enqueued_trials(&file.tune, q)?)
        }
        None => None,
    };
    let mut study = Study::open(opts.clone())?;
    if let Some(trials) = &enqueued {
        let n = study.enqueue(trials)?;
        emit(out, &format!("enqueued trials {n:?}\n"))?;
    }
    if args.worker || args.jobs == 1 {
        crate::run::set_trainings_at_once(args.jobs as usize);
        let mut failed: Option<Error> = None;
        study.run_worker(&mut |ev| {
            if failed.is_none() {
                if let Err(e) = emit(out, &line(ev))
                    .and_then(|()| out.flush().map_err(|e| Error::io("<stdout>", e)))
                {
                    failed = Some(e);
                }
            }
        })?;
        if let Some(e) = failed {
            return Err(e);
        }
    } else {
        spawn_workers(args)?;
    }
    if !args.worker {
        let best = study.write_outputs()?;
        let mut text = format!(
            "study `{}` in {}: {} trials\ntrials.csv in {}\n",
            opts.name,
            opts.storage,
            study.trials()?.len(),
            opts.dir.display()
        );
        for b in best {
            text += &format!("ready to train: {}\n", b.display());
        }
        emit(out, &text)?;
    }
    Ok(())
}

/// Starts `--jobs` copies of this command as workers and waits for all of them.
fn spawn_workers(args: &TuneArgs) -> Result<()> {
    let exe = std::env::current_exe().map_err(|e| Error::io("<current exe>", e))?;
    let mut argv: Vec<String> = std::env::args().skip(1).collect();
    // Drop --enqueue, done once here, from the workers' arguments; they keep --jobs, which
    // tells each its share of the cores.
    let mut i = 0;
    while i < argv.len() {
        let a = argv[i].clone();
        if a == "--enqueue" {
            argv.drain(i..(i + 2).min(argv.len()));
        } else if a.starts_with("--enqueue=") {
            argv.remove(i);
        } else {
            i += 1;
        }
    }
    argv.push("--worker".into());
    let children: Vec<std::process::Child> = (0..args.jobs)
        .map(|_| {
            std::process::Command::new(&exe)
                .args(&argv)
                .spawn()
                .map_err(|e| Error::io(&exe, e))
        })
        .collect::<Result<_>>()?;
    let mut failures = 0;
    for mut c in children {
        match c.wait() {
            Ok(s) if s.success() => {}
            _ => failures += 1,
        }
    }
    if failures > 0 {
        return Err(Error::Runtime(format!(
            "{failures} of {} workers stopped with an error",
            args.jobs
        )));
    }
    Ok(())
}
