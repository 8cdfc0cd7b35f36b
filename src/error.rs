//! The library's error type. Every error a user can cause (bad flags, configs, files,
//! checkpoints) is an [`Error`] whose message names what is wrong and where; the binary prints
//! it on one line and exits with [`Error::exit_code`].

use std::io::ErrorKind;
use std::path::{Path, PathBuf};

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
    /// A file or folder could not be read or written; the message names the path and the
    /// cause in words (`permission denied`, `is a directory, not a file`, ...).
    #[error("{}: {}", path.display(), cause(source))]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A study database that cannot be opened or used: the file or server (never a password)
    /// and what went wrong.
    #[error("{at}: {message}")]
    Storage { at: String, message: String },
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("rendering: {0}")]
    Render(#[from] crate::render::RenderError),
    #[error("tensor error: {0}")]
    Tensor(#[from] candle_core::Error),
    /// Training diverged or another run-time failure that is not the user's input.
    #[error("{0}")]
    Runtime(String),
    /// The user stopped the run (Ctrl-C); the message says how to continue it.
    #[error("{0}")]
    Interrupted(String),
}

impl Error {
    /// Whether the error is about a file or folder the run was given (a damaged checkpoint,
    /// model or log, a folder that cannot be continued), as opposed to one that arose while it
    /// ran (divergence, an environment's error, a full disk).
    pub fn is_damaged_input(&self) -> bool {
        matches!(self, Error::BadFile { .. } | Error::Usage(_))
    }

    /// 2 for anything the user's input caused, 1 for failures at run time, 130 for a run the
    /// user stopped (128 + SIGINT, as a shell reports it).
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Interrupted(_) => 130,
            Error::Usage(_) | Error::BadFile { .. } | Error::Storage { .. } | Error::Env(_) => 2,
            Error::Io { source, .. } if user_caused(source.kind()) => 2,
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

/// I/O failures that come from the paths a user gave (as opposed to a full disk or a failing
/// device, which exit 1).
fn user_caused(kind: ErrorKind) -> bool {
    use ErrorKind::*;
    matches!(
        kind,
        NotFound
            | PermissionDenied
            | IsADirectory
            | NotADirectory
            | AlreadyExists
            | InvalidData
            | InvalidInput
            | ReadOnlyFilesystem
    )
}

/// The cause of an I/O failure in words, without the OS error number.
fn cause(e: &std::io::Error) -> String {
    match e.kind() {
        ErrorKind::NotFound => "no such file or folder".into(),
        ErrorKind::PermissionDenied => "permission denied".into(),
        ErrorKind::IsADirectory => "is a folder, not a file".into(),
        ErrorKind::NotADirectory => "a part of the path is a file, not a folder".into(),
        ErrorKind::AlreadyExists => "exists already (as a file, not a folder)".into(),
        ErrorKind::ReadOnlyFilesystem => "read-only file system".into(),
        _ => {
            let text = e.to_string();
            let text = text.split(" (os error").next().unwrap_or(&text);
            let mut c = text.chars();
            c.next()
                .map(|f| f.to_lowercase().chain(c).collect())
                .unwrap_or_default()
        }
    }
}

/// Reads a text file the user named: a folder, unreadable file or bytes that are not UTF-8
/// give one [`Error::Io`] naming the path and the cause (the line of the first bad byte).
pub fn read_text(path: &Path) -> Result<String> {
    if path.is_dir() {
        return Err(Error::io(
            path,
            std::io::Error::from(ErrorKind::IsADirectory),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let line = e.as_bytes()[..at].iter().filter(|&&b| b == b'\n').count() + 1;
        let msg = format!("not UTF-8 text (line {line}, byte {at})");
        Error::io(path, std::io::Error::new(ErrorKind::InvalidData, msg))
    })
}
