//! `crane-rl report DIR... [--out DIR]`: the paper's tables and figures from sweep folders.

use std::io::Write;
use std::path::PathBuf;

use super::emit;
use crate::error::Result;

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Sweep folders written by `crane-rl eval` (sweeps of the same environment share a table).
    #[arg(required = true, value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    /// Where the report goes: index.md, tables/, figures/.
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
    /// In the rendered test episodes (best and median seed of each group), keep every K-th
    /// step of the animation.
    #[arg(long, value_name = "K", default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..))]
    pub episode_every: u64,
    /// Render no test episodes (they replay each chosen model once; this skips that).
    #[arg(long, conflicts_with = "episode_every")]
    pub no_episodes: bool,
}

pub fn run(args: &ReportArgs, out: &mut dyn Write) -> Result<()> {
    let opts = crate::report::Options {
        episodes_every: (!args.no_episodes)
            .then(|| usize::try_from(args.episode_every).unwrap_or(usize::MAX)),
        preface: None,
    };
    let written = crate::report::write_report(&args.dirs, &args.out, &opts)?;
    emit(
        out,
        &format!(
            "wrote {} files; open {}\n",
            written.len(),
            args.out.join("index.md").display()
        ),
    )
}
