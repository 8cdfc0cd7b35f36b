//! Writing files that matter: whole files atomically (temporary file, fsync, rename), and CSV
//! logs that a resumed run cuts back to its checkpoint.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// Replaces `path` with `bytes` so that a reader sees the old file or the new one, never a mix.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let tmp: PathBuf = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)?;
        // Make the rename itself durable.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    result.map_err(|e: std::io::Error| {
        let _ = fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// Removes the temporary files [`write_atomic`] leaves in `dir` when a process is killed
/// between creating and renaming one (`.NAME.tmp-PID`), for processes no longer running.
/// Only where `/proc` tells which are (Linux); elsewhere they stay, as harmless as before.
pub fn remove_stale_temporaries(dir: &Path) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let pid = name
            .strip_prefix('.')
            .and_then(|n| n.rsplit_once(".tmp-"))
            .and_then(|(_, pid)| pid.parse::<u32>().ok());
        if let Some(pid) = pid {
            let gone = pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists();
            if gone {
                let _ = fs::remove_file(e.path());
            }
        }
    }
}

/// A CSV log with a fixed header, appended one row at a time.
pub struct CsvLog {
    path: PathBuf,
    file: File,
}

impl CsvLog {
    /// Creates (or empties) the file, writing its header.
    pub fn create(path: &Path, header: &[&str]) -> Result<Self> {
        write_atomic(path, format!("{}\n", header.join(",")).as_bytes())?;
        Self::open(path)
    }

    /// Opens an existing log for appending.
    pub fn open(path: &Path) -> Result<Self> {
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        Ok(CsvLog {
            path: path.to_path_buf(),
            file,
        })
    }

    pub fn row(&mut self, fields: &[String]) -> Result<()> {
        let line = format!("{}\n", fields.join(","));
        self.file
            .write_all(line.as_bytes())
            .and_then(|()| self.file.flush())
            .map_err(|e| Error::io(&self.path, e))
    }

    /// Makes the rows written so far durable: called before each checkpoint, so a machine
    /// that crashes after one cannot leave it without the rows that came before it.
    pub fn sync(&self) -> Result<()> {
        self.file.sync_data().map_err(|e| Error::io(&self.path, e))
    }
}

/// A log's text with the header and the rows whose integer column `col` is at most `limit`,
/// without what a killed run wrote after its last checkpoint (and any half-written last line).
/// Only reads: the caller writes it back once nothing can refuse the resume any more.
pub fn rows_up_to(path: &Path, col: &str, limit: u64) -> Result<String> {
    let text = crate::error::read_text(path)?;
    let mut lines = text.split_inclusive('\n');
    let header = lines.next().unwrap_or("");
    let idx = column(path, header, col)?;
    let mut out = String::from(header);
    for l in lines {
        if !l.ends_with('\n') {
            break;
        }
        let v = l
            .split(',')
            .nth(idx)
            .and_then(|v| v.trim().parse::<u64>().ok());
        match v {
            Some(v) if v <= limit => out.push_str(l),
            _ => {}
        }
    }
    Ok(out)
}

/// `text` (the log at `path`) without the rows whose columns read the given values, all of
/// them (a resumed run redoes the final evaluation of its end, so the row a killed run left
/// for it must go).
pub fn without_rows(path: &Path, text: &str, cells: &[(&str, &str)]) -> Result<String> {
    let mut lines = text.split_inclusive('\n');
    let header = lines.next().unwrap_or("");
    let wanted = cells
        .iter()
        .map(|(col, value)| Ok((column(path, header, col)?, *value)))
        .collect::<Result<Vec<_>>>()?;
    let mut out = String::from(header);
    for l in lines {
        let fields: Vec<&str> = l.trim_end().split(',').collect();
        if !wanted.iter().all(|(i, v)| fields.get(*i) == Some(v)) {
            out.push_str(l);
        }
    }
    Ok(out)
}

/// The index of column `col` in a log's header line.
pub fn column(path: &Path, header: &str, col: &str) -> Result<usize> {
    header
        .trim_end()
        .split(',')
        .position(|c| c == col)
        .ok_or_else(|| Error::BadFile {
            path: path.into(),
            message: format!("no `{col}` column in the header"),
        })
}

/// A number for a CSV cell: empty for NaN (a metric the environment does not report).
pub fn cell(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        format!("{x}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncation_keeps_rows_up_to_the_checkpoint() {
        let dir = std::env::temp_dir().join(format!("crane-rl-files-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let p = dir.join("progress.csv");
        let mut log = CsvLog::create(&p, &["update", "x"]).unwrap();
        for u in 1..=5u64 {
            log.row(&[u.to_string(), "0.5".into()]).unwrap();
        }
        drop(log);
        // A half-written line, as a kill leaves it.
        fs::OpenOptions::new()
            .append(true)
            .open(&p)
            .unwrap()
            .write_all(b"6,0.")
            .unwrap();
        let before = fs::read(&p).unwrap();
        let kept = rows_up_to(&p, "update", 3).unwrap();
        assert_eq!(kept, "update,x\n1,0.5\n2,0.5\n3,0.5\n");
        assert_eq!(fs::read(&p).unwrap(), before, "rows_up_to only reads");
        let fewer = without_rows(&p, &kept, &[("x", "0.5"), ("update", "2")]).unwrap();
        assert_eq!(fewer, "update,x\n1,0.5\n3,0.5\n");
        assert!(without_rows(&p, &kept, &[("y", "1")]).is_err());
        assert!(rows_up_to(&p, "y", 3).is_err());
        fs::remove_dir_all(&dir).unwrap();
    }
}
