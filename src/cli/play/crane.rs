//! `crane-rl play --env crane`.

use std::io::Write;

use super::PlayArgs;
use crate::error::{Error, Result};

pub fn run(_args: &PlayArgs, _out: &mut dyn Write) -> Result<()> {
    Err(Error::usage("--env crane: not built yet"))
}
