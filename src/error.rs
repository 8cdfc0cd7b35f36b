//! The library's error type. Every error a user can cause (bad flags, configs, files,
//! checkpoints) is an [`Error`] whose message names what is wrong and where; the binary prints
//! it on one line and exits with [`Error::exit_code`].

use std::path::PathBuf;

use crate::env::EnvError;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A flag or argument the user gave is not acceptable.
    #[error("{0}")]
    Usage(String),
    /// A file the user pointed at is wrong (bad content, wrong shape); names the file and spot.
    #[error("{path}: {message}")]
    BadFile { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("rendering: {0}")]
    Render(#[from] crate::render::RenderError),
    #[error("tensor error: {0}")]
    Tensor(#[from] candle_core::Error),
    /// Training diverged or another run-time failure that is not the user's input.
    #[error("{0}")]
    Runtime(String),
}

impl Error {
    /// 2 for anything the user's input caused, 1 for failures at run time.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Usage(_) | Error::BadFile { .. } | Error::Env(_) => 2,
            Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => 2,
            Error::Io { .. } | Error::Tensor(_) | Error::Render(_) | Error::Runtime(_) => 1,
        }
    }

    pub fn usage(msg: impl Into<String>) -> Self {
        Error::Usage(msg.into())
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

impl From<crate::policy::UnknownFamily> for Error {
    fn from(e: crate::policy::UnknownFamily) -> Self {
        Error::Usage(e.to_string())
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
