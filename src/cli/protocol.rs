//! `crane-rl protocol`: the paper's whole protocol (tune, retrain the top trials, the swaps,
//! the report) from one TOML, resumable at any point; `--status` says where a folder stands.

use std::io::Write;
use std::path::PathBuf;

use super::emit;
use crate::error::{Error, Result};
use crate::protocol::status::{self, StageStatus};
use crate::protocol::{Protocol, Stage};
use crate::store::db::Location;

#[derive(clap::Args, Debug)]
pub struct ProtocolArgs {
    /// The protocol: its pairs (tune configs), trials, top, seeds, episodes and swaps.
    #[arg(long)]
    pub config: PathBuf,
    /// The protocol folder (default: results/<config file stem>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Trainings at once (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Print where the folder stands, per stage, and run nothing.
    #[arg(long)]
    pub status: bool,
    /// Rewrite the report over the finished retrains from the folder's files, and run
    /// nothing else (how the committed report is checked against its data).
    #[arg(long, conflicts_with_all = ["status", "discard"])]
    pub report: bool,
    /// Delete a stage's outputs so that it runs again (`tune:<pair>`, which takes its
    /// retrain with it, or `retrain:<pair>`); repeatable.
    #[arg(long, value_name = "STAGE")]
    pub discard: Vec<String>,
    /// Work through a shared study database (postgresql://user@host:port/db, or an SQLite
    /// file every host reaches): each pair's study and a queue of the retrain runs live there,
    /// and the same command on any host (the protocol folder at the same path) takes trials
    /// and runs of whichever stage is open.
    #[arg(long, value_name = "URL")]
    pub storage: Option<String>,
    /// With --storage, where the retrain runs' files go: `shared-disk` (the default) or
    /// `study` (hosts share no disk: each stores its finished runs in the study, and every
    /// host fetches them before it writes the tables and the report).
    #[arg(
        long,
        value_name = "WHERE",
        requires = "storage",
        default_value = "shared-disk"
    )]
    pub artifacts: String,
    /// Render no test episodes in the report.
    #[arg(long)]
    pub no_episodes: bool,
}

pub fn run(args: &ProtocolArgs, out: &mut dyn Write) -> Result<()> {
    let dir = args.out.clone().unwrap_or_else(|| {
        let stem = args.config.file_stem().and_then(|s| s.to_str());
        PathBuf::from("results").join(stem.unwrap_or("protocol"))
    });
    let jobs = super::eval::trainings_at_once(args.jobs)?;
    let storage = args.storage.as_deref().map(Location::parse).transpose()?;
    let mut protocol = Protocol::open(&args.config, &dir, storage)?;
    protocol.artifacts = super::eval::artifacts_in_study(&args.artifacts)?;
    let discard: Vec<Stage> = args
        .discard
        .iter()
        .map(|s| {
            Stage::parse(s).ok_or_else(|| {
                Error::usage(format!(
                    "--discard {s}: a stage, tune:<pair> or retrain:<pair>"
                ))
            })
        })
        .collect::<Result<_>>()?;
    if args.status {
        if !discard.is_empty() {
            return Err(Error::usage(
                "--status runs nothing: give --discard without it",
            ));
        }
        return emit(out, &table(&status::status(&protocol)?, jobs));
    }
    let opts = crate::protocol::run::RunOptions {
        jobs,
        episodes_every: (!args.no_episodes).then_some(2),
    };
    if args.report {
        let done = protocol.write_report(opts, &|line| eprintln!("{line}"))?;
        return emit(
            out,
            &format!(
                "{} sweeps; open {}\n",
                done.sweeps.len(),
                done.report.join("index.md").display()
            ),
        );
    }
    for stage in &discard {
        protocol.discard(stage)?;
        eprintln!("discarded {}", stage.key());
    }
    let done = protocol.run(opts, &|line| eprintln!("{line}"))?;
    let mut text = table(&status::status(&protocol)?, jobs);
    text += &format!(
        "\nprotocol done: {} sweeps; open {}\n",
        done.sweeps.len(),
        done.report.join("index.md").display()
    );
    emit(out, &text)
}

/// The status table, the hours at `jobs` trainings at once.
fn table(rows: &[StageStatus], jobs: usize) -> String {
    let line = |a: &str, b: &str, c: &str, d: &str, e: &str, f: &str| {
        format!("{a:<34} {b:>9} {c:>8} {d:>6} {e:>11} {f:>11}\n")
    };
    let mut s = line(
        "stage",
        "done",
        "running",
        "left",
        "hours spent",
        "hours left",
    );
    let (mut spent, mut left, mut unknown) = (0.0, 0.0, 0);
    for r in rows {
        let h = r.hours_left(jobs);
        match h {
            Some(h) => left += h,
            None => unknown += 1,
        }
        spent += r.hours_spent(jobs);
        s += &line(
            &r.stage.key(),
            &format!("{}/{}", r.done, r.total),
            &r.running.to_string(),
            &r.left().to_string(),
            &format!("{:.1}", r.hours_spent(jobs)),
            &h.map_or("?".into(), |h| format!("{h:.1}")),
        );
    }
    s += &line(
        "in all",
        "",
        "",
        "",
        &format!("{spent:.1}"),
        &format!("{left:.1}"),
    );
    s += &format!(
        "(hours of training, at {jobs} trainings at once{})\n",
        match unknown {
            0 => String::new(),
            n => format!("; {n} stages not begun count as 0 hours left"),
        }
    );
    s
}
