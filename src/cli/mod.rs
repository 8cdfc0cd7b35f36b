//! The command line: each subcommand is a file here that maps flags onto the library.
//! Nothing below `cli` prints for the user.

use std::io::Write;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::error::{Error, Result};

mod dist;
mod eval;
#[cfg(test)]
mod new_family;
mod play;
mod protocol;
mod report;
mod train;
mod tune;
mod worker;

/// PPO with squashed-Gaussian, Kumaraswamy and Beta policies on a mini-crane and
/// LunarLanderContinuous.
#[derive(Parser, Debug)]
#[command(name = "crane-rl", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Log-prob, entropy, mean and mode of one action distribution, in action space.
    Dist(dist::DistArgs),
    /// The seed sweeper: train a config on several seeds (and a swap family), score every
    /// model on the test episodes, write the across-seed tables.
    Eval(eval::EvalArgs),
    /// Run a built-in controller on an environment and print per-episode results.
    Play(play::PlayArgs),
    /// The paper's whole protocol from one TOML: tune each pair, retrain its top trials on the
    /// seeds (and the swaps), score them, report; resumable, --status shows where it stands.
    Protocol(protocol::ProtocolArgs),
    /// Tables and figures (PNG, SVG) of one or more sweeps, with an index.md.
    Report(report::ReportArgs),
    /// Train a PPO agent from a TOML config (or continue a run with --resume).
    Train(train::TrainArgs),
    /// Tune a config's [tune] search space with TPE, in an Optuna-compatible study file.
    Tune(tune::TuneArgs),
    /// Take the runs of sweeps enqueued in a shared study (`eval --storage`), on any host.
    Worker(worker::WorkerArgs),
}

/// Parses the process arguments, runs the command, and maps errors to one line and an exit
/// code (2 for bad input, 1 for run-time failures, 130 for a run stopped by Ctrl-C, 0 on success
/// or a closed pipe).
pub fn main() -> ExitCode {
    // candle's matmul is slower with two threads on PPO-sized matrices (measured here): keep
    // the network math on one thread; environments get their own pool (train.env_threads).
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            // clap's first line names the flag and what is wrong; the rest is advice.
            let text = e.render().to_string();
            let mut lines = text.lines().filter(|l| !l.trim().is_empty());
            let first = lines.next().unwrap_or("error: bad arguments");
            // "the following required arguments were not provided:" names them on the next lines.
            let named: Vec<&str> = match first.ends_with(':') {
                true => lines
                    .take_while(|l| l.starts_with(' '))
                    .map(str::trim)
                    .collect(),
                false => Vec::new(),
            };
            match named.is_empty() {
                true => eprintln!("crane-rl: {first}"),
                false => eprintln!("crane-rl: {first} {}", named.join(", ")),
            }
            return ExitCode::from(2);
        }
        Err(e) => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match run(cli, &mut out).and_then(|()| out.flush().map_err(|e| Error::io("<stdout>", e))) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Error::Io { source, .. }) if source.kind() == std::io::ErrorKind::BrokenPipe => {
            ExitCode::SUCCESS
        }
        Err(e @ Error::Interrupted(_)) => {
            eprintln!("crane-rl: {e}");
            ExitCode::from(e.exit_code())
        }
        Err(e) => {
            eprintln!("crane-rl: error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn run(cli: Cli, out: &mut dyn Write) -> Result<()> {
    match cli.command {
        Command::Dist(args) => dist::run(&args, out),
        Command::Eval(args) => eval::run(&args, out),
        Command::Play(args) => play::run(&args, out),
        Command::Protocol(args) => protocol::run(&args, out),
        Command::Report(args) => report::run(&args, out),
        Command::Train(args) => train::run(&args, out),
        Command::Tune(args) => tune::run(&args, out),
        Command::Worker(args) => worker::run(&args, out),
    }
}

/// Writes to the user's stdout, turning an I/O failure into an [`Error`].
pub(crate) fn emit(out: &mut dyn Write, text: &str) -> Result<()> {
    out.write_all(text.as_bytes())
        .map_err(|e| Error::io("<stdout>", e))
}
