//! `crane-rl play --env lunar`.

use std::io::Write;

use super::PlayArgs;
use crate::error::{Error, Result};

pub fn run(_args: &PlayArgs, _out: &mut dyn Write) -> Result<()> {
    Err(Error::usage("--env lunar: not built yet"))
}
