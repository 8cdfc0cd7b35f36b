//! `crane-rl worker`: takes the runs of sweeps enqueued in a shared study (`crane-rl eval
//! --storage URL --study NAME`), one training per thread, until none is waiting or running.
//! Start one per host (or per core) against the same study; see docs/many-hosts.md.

use std::io::Write;
use std::path::PathBuf;

use super::emit;
use crate::error::{Error, Result};
use crate::store::db::Location;
use crate::store::Storage;

#[derive(clap::Args, Debug)]
pub struct WorkerArgs {
    /// The study: an SQLite file or postgresql://user@host:port/db (password from the URL,
    /// PGPASSWORD or ~/.pgpass).
    #[arg(long)]
    pub storage: String,
    /// The study's name.
    #[arg(long)]
    pub study: String,
    /// Trainings at once on this host (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Where this worker trains the runs of sweeps whose files travel through the study
    /// (`eval --artifacts study`), one folder per sweep. Runs of a sweep on a shared disk
    /// train in its own folder.
    #[arg(long, default_value = "crane-rl-work")]
    pub workdir: PathBuf,
}

pub fn run(args: &WorkerArgs, out: &mut dyn Write) -> Result<()> {
    let at = Location::parse(&args.storage)?;
    let jobs = super::eval::trainings_at_once(args.jobs)?;
    // A worker takes runs from a study `eval --storage` made; it never makes one (a mistyped
    // name or file would otherwise become an empty study, and the worker would find no run).
    if let Location::Sqlite(path) = &at {
        if !path.exists() {
            return Err(Error::usage(format!(
                "{}: no such study file (`crane-rl eval --storage FILE --study NAME` makes one)",
                path.display()
            )));
        }
    }
    if !Storage::open(&at)?.has_study(&args.study)? {
        return Err(Error::Storage {
            at: at.to_string(),
            message: format!(
                "no study `{}` here (`crane-rl eval --storage {at} --study {}` makes it)",
                args.study, args.study
            ),
        });
    }
    crate::run::set_trainings_at_once(jobs);
    let local = crate::sweep::queue::Local {
        workdir: args.workdir.clone(),
        own: Vec::new(),
    };
    super::eval::work_queue(&at, &args.study, jobs, &local)?;
    emit(
        out,
        &format!("study `{}` in {at}: no run left to take\n", args.study),
    )
}
