//! The study as an artifact store: the files of sweep runs kept in the study's database, so
//! that workers without a shared disk hand their runs to the sweeper (as Optuna's artifact
//! stores keep a trial's files beside its study).
//!
//! One table, `crane_rl_artifacts`, which Optuna and optuna-dashboard ignore: one row per file
//! of a sweep (`sweep.toml`, `<variant>/seed<k>/<file>`) with its size and SHA-256. A batch of
//! files is stored in one transaction, so a reader sees all of them or none (a connection cut
//! mid-upload stores nothing), and every read is checked against the stored size and hash.

use std::time::Duration;

use sha2::{Digest, Sha256};

use super::db::{Db, DbError, DbResult, Location, Lock, Val};
use crate::error::{Error, Result};

pub const TABLE: &str = "crane_rl_artifacts";

/// The largest file the study takes. A model of the paper's largest crane networks is about
/// 1 MB, a checkpoint 3 MB; a file over this is a mistake, not a result.
pub const MAX_FILE_BYTES: usize = 256 << 20;

/// Attempts at a transfer before it is given up (the connection is made anew between them).
const ATTEMPTS: u32 = 3;

const SQLITE_TABLE: &str = "CREATE TABLE IF NOT EXISTS crane_rl_artifacts (
    artifact_id INTEGER PRIMARY KEY,
    study_id INTEGER NOT NULL REFERENCES studies (study_id) ON DELETE CASCADE,
    sweep TEXT NOT NULL,
    path TEXT NOT NULL,
    size INTEGER NOT NULL,
    sha256 TEXT NOT NULL,
    data BLOB NOT NULL,
    UNIQUE (study_id, sweep, path)
);";

const PG_TABLE: &str = "CREATE TABLE IF NOT EXISTS crane_rl_artifacts (
    artifact_id SERIAL PRIMARY KEY,
    study_id INTEGER NOT NULL REFERENCES studies (study_id) ON DELETE CASCADE,
    sweep TEXT NOT NULL,
    path TEXT NOT NULL,
    size BIGINT NOT NULL,
    sha256 TEXT NOT NULL,
    data BYTEA NOT NULL,
    UNIQUE (study_id, sweep, path)
);";

/// A stored file, without its bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StoredFile {
    pub path: String,
    pub size: u64,
    pub sha256: String,
}

/// The SHA-256 of `bytes`, in lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The files of one study's sweeps, on its own connection.
pub struct ArtifactStore {
    db: Db,
    at: Location,
    study: i64,
}

impl ArtifactStore {
    /// Connects to the study database at `at` (which holds study `study`) and creates the
    /// artifact table if it is not there.
    pub fn open(at: &Location, study: i64) -> Result<Self> {
        let mut store = ArtifactStore {
            db: Db::connect(at)?,
            at: at.clone(),
            study,
        };
        store.retried("create the artifact table", |db| {
            db.transaction(Lock::Global, |db| db.create(SQLITE_TABLE, PG_TABLE))
        })?;
        Ok(store)
    }

    /// Stores `files` (path within the sweep, bytes) of sweep `sweep`, replacing files of the
    /// same paths, all in one transaction.
    pub fn put(&mut self, sweep: &str, files: &[(String, Vec<u8>)]) -> Result<()> {
        for (path, bytes) in files {
            if bytes.len() > MAX_FILE_BYTES {
                return Err(Error::Runtime(format!(
                    "{path}: {} bytes, more than the study stores per file ({} MiB)",
                    bytes.len(),
                    MAX_FILE_BYTES >> 20
                )));
            }
        }
        let study = self.study;
        self.retried("store the run's files", |db| {
            db.transaction(Lock::None, |db| {
                for (path, bytes) in files {
                    db.execute(
                        "INSERT INTO crane_rl_artifacts (study_id, sweep, path, size, sha256, data)
                         VALUES (?1, ?2, ?3, ?4, ?5, ?6)
                         ON CONFLICT (study_id, sweep, path) DO UPDATE SET
                             size = excluded.size, sha256 = excluded.sha256, data = excluded.data",
                        &[
                            study.into(),
                            sweep.into(),
                            path.as_str().into(),
                            (bytes.len() as i64).into(),
                            sha256_hex(bytes).into(),
                            Val::Blob(bytes.clone()),
                        ],
                    )?;
                }
                Ok(())
            })
        })
    }

    /// The files stored for sweep `sweep`, by path.
    pub fn list(&mut self, sweep: &str) -> Result<Vec<StoredFile>> {
        let study = self.study;
        let rows = self.retried("list the sweep's files", |db| {
            db.query(
                "SELECT path, size, sha256 FROM crane_rl_artifacts
                 WHERE study_id = ?1 AND sweep = ?2 ORDER BY path",
                &[study.into(), sweep.into()],
            )
        })?;
        Ok(rows
            .iter()
            .filter_map(|r| {
                Some(StoredFile {
                    path: r.first()?.text()?.to_owned(),
                    size: u64::try_from(r.get(1)?.int()?).ok()?,
                    sha256: r.get(2)?.text()?.to_owned(),
                })
            })
            .collect())
    }

    /// The bytes of file `path` of sweep `sweep`, checked against its stored size and hash;
    /// `None` if the study holds no such file.
    pub fn get(&mut self, sweep: &str, path: &str) -> Result<Option<Vec<u8>>> {
        let study = self.study;
        let rows = self.retried("fetch a run's file", |db| {
            db.query(
                "SELECT size, sha256, data FROM crane_rl_artifacts
                 WHERE study_id = ?1 AND sweep = ?2 AND path = ?3",
                &[study.into(), sweep.into(), path.into()],
            )
        })?;
        let Some(row) = rows.first() else {
            return Ok(None);
        };
        let size = row.first().and_then(Val::int);
        let sha = row.get(1).and_then(Val::text);
        let data = row.get(2).and_then(Val::blob).unwrap_or_default();
        if size != Some(data.len() as i64) || sha != Some(sha256_hex(data).as_str()) {
            return Err(Error::Storage {
                at: self.at.to_string(),
                message: format!(
                    "the stored file {path} of sweep {sweep} is damaged (its size or SHA-256 \
                     is not the one stored with it)"
                ),
            });
        }
        Ok(Some(data.to_vec()))
    }

    /// Runs `f`, and again on a new connection after a failure, up to [`ATTEMPTS`] times.
    fn retried<T>(&mut self, what: &str, f: impl Fn(&mut Db) -> DbResult<T>) -> Result<T> {
        let mut attempt = 1;
        loop {
            match f(&mut self.db) {
                Ok(v) => return Ok(v),
                Err(e) if attempt < ATTEMPTS && !e.damaged => {
                    std::thread::sleep(Duration::from_millis(500 << attempt));
                    attempt += 1;
                    if let Ok(db) = Db::connect(&self.at) {
                        self.db = db;
                    }
                }
                Err(e) => return Err(self.err(what, e)),
            }
        }
    }

    fn err(&self, what: &str, e: DbError) -> Error {
        if e.damaged {
            Error::Storage {
                at: self.at.to_string(),
                message: format!("{}: the study file is damaged", e.message),
            }
        } else {
            Error::Runtime(format!(
                "{}: cannot {what} after {ATTEMPTS} attempts ({}); the study is kept, run the \
                 same command again",
                self.at, e.message
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::Direction;
    use crate::store::Storage;

    fn store(name: &str) -> (std::path::PathBuf, ArtifactStore) {
        let dir = std::env::temp_dir().join(format!("crane-rl-art-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let at = Location::Sqlite(dir.join("study.db"));
        let id = Storage::open(&at)
            .unwrap()
            .study("s", Direction::Maximize)
            .unwrap();
        (dir, ArtifactStore::open(&at, id).unwrap())
    }

    #[test]
    fn files_come_back_as_stored_and_replace_their_older_copies() {
        let (dir, mut s) = store("round");
        let model: Vec<u8> = (0..70_000u32).map(|i| (i * 7 % 251) as u8).collect();
        s.put(
            "/x",
            &[
                ("a/model".into(), model.clone()),
                ("b".into(), b"1".to_vec()),
            ],
        )
        .unwrap();
        s.put("/x", &[("b".into(), b"22".to_vec())]).unwrap();
        assert_eq!(s.get("/x", "a/model").unwrap(), Some(model));
        assert_eq!(s.get("/x", "b").unwrap(), Some(b"22".to_vec()));
        assert_eq!(s.get("/y", "b").unwrap(), None);
        let listed: Vec<(String, u64)> = s
            .list("/x")
            .unwrap()
            .into_iter()
            .map(|f| (f.path, f.size))
            .collect();
        assert_eq!(listed, [("a/model".into(), 70_000), ("b".into(), 2)]);
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_refused_batch_stores_none_of_its_files_and_damage_is_named() {
        let (dir, mut s) = store("batch");
        let big = vec![0u8; MAX_FILE_BYTES + 1];
        let e = s
            .put("/x", &[("ok".into(), b"1".to_vec()), ("big".into(), big)])
            .unwrap_err();
        assert!(e.to_string().contains("more than the study stores"), "{e}");
        assert!(s.list("/x").unwrap().is_empty());
        s.put("/x", &[("m".into(), b"model".to_vec())]).unwrap();
        let c = rusqlite::Connection::open(dir.join("study.db")).unwrap();
        c.execute("UPDATE crane_rl_artifacts SET data = X'00'", [])
            .unwrap();
        let e = s.get("/x", "m").unwrap_err();
        assert!(e.to_string().contains("is damaged"), "{e}");
        let _ = std::fs::remove_dir_all(dir);
    }
}
