//! `crane-rl dist`: look at one action distribution's shape.

use std::io::Write;

use crate::error::Result;

#[derive(clap::Args, Debug)]
pub struct DistArgs {}

pub fn run(_args: &DistArgs, _out: &mut dyn Write) -> Result<()> {
    Ok(())
}
