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
}

pub fn run(args: &ReportArgs, out: &mut dyn Write) -> Result<()> {
    let written = crate::report::write_report(&args.dirs, &args.out)?;
    emit(
        out,
        &format!(
            "wrote {} files; open {}\n",
            written.len(),
            args.out.join("index.md").display()
        ),
    )
}
