//! One connection to a study database, an SQLite file or a PostgreSQL server, behind the few
//! calls the study storage makes: statements with `?N` placeholders, rows of [`Val`]s, and
//! transactions that take the study's lock.
//!
//! The storage writes its SQL once for both. What differs is kept here: PostgreSQL's
//! placeholders (`$N`); its typed binary protocol (an integer goes out as INT4 or INT8 as the
//! column wants, an enum or a timestamp from its text); how a write transaction locks (SQLite's
//! `BEGIN IMMEDIATE` locks the file; on PostgreSQL the study's row is locked `FOR UPDATE`, as
//! Optuna's RDB storage does while it numbers a trial); and the clock heartbeats are read
//! from (the server's, so that the hosts' clocks need not agree).

use std::collections::HashMap;
use std::error::Error as StdError;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use bytes::BytesMut;
use postgres::types::{FromSql, IsNull, Kind, ToSql, Type};
use rusqlite::types::{ToSqlOutput, ValueRef};

use crate::error::{Error, Result};

/// Where a study lives: `--storage FILE`, `sqlite:///FILE` or `postgresql://user@host/db`.
#[derive(Clone, Debug)]
pub enum Location {
    Sqlite(PathBuf),
    Postgres(Box<PgTarget>),
}

/// A PostgreSQL server and database, with the password (if any) kept out of its display.
#[derive(Clone)]
pub struct PgTarget {
    config: postgres::Config,
    shown: String,
    tls: super::tls::Tls,
}

impl fmt::Debug for PgTarget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.shown)
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Sqlite(p) => write!(f, "{}", p.display()),
            Location::Postgres(t) => f.write_str(&t.shown),
        }
    }
}

impl Location {
    /// Reads `--storage`: a `postgresql://` or `postgres://` URL, `sqlite:///PATH`, or a path.
    pub fn parse(s: &str) -> Result<Self> {
        if let Some(p) = s.strip_prefix("sqlite:///") {
            return Ok(Location::Sqlite(PathBuf::from(p)));
        }
        if !(s.starts_with("postgresql://") || s.starts_with("postgres://")) {
            // Another database's URL (mysql://, sqlite:// with a relative path) is not a file
            // name: it would become folders named after the URL.
            if let Some((scheme, _)) = s.split_once("://") {
                return Err(Error::usage(format!(
                    "--storage {}: {scheme}:// is not a storage crane-rl reads (an SQLite file, sqlite:///PATH, or postgresql://user@host:port/db)",
                    redact_url(s)
                )));
            }
            return Ok(Location::Sqlite(PathBuf::from(s)));
        }
        let (url, tls) = super::tls::split(s)
            .map_err(|e| Error::usage(format!("--storage {}: {e}", redact_url(s))))?;
        let config: postgres::Config = url.parse().map_err(|e: postgres::Error| {
            Error::usage(format!("--storage {}: {}", redact_url(s), one_line(&e)))
        })?;
        let shown = shown(&config);
        Ok(Location::Postgres(Box::new(PgTarget {
            config,
            shown,
            tls,
        })))
    }

    pub fn is_postgres(&self) -> bool {
        matches!(self, Location::Postgres(_))
    }
}

/// A URL with the password between `:` and `@` of its authority replaced by `***`.
fn redact_url(s: &str) -> String {
    let Some((scheme, rest)) = s.split_once("://") else {
        return s.into();
    };
    let (auth, tail) = rest.split_at(rest.find(['/', '?']).unwrap_or(rest.len()));
    match auth.rsplit_once('@') {
        Some((cred, host)) if cred.contains(':') => {
            let user = cred.split(':').next().unwrap_or("");
            format!("{scheme}://{user}:***@{host}{tail}")
        }
        _ => s.into(),
    }
}

fn host_name(h: &postgres::config::Host) -> String {
    match h {
        postgres::config::Host::Tcp(s) => s.clone(),
        postgres::config::Host::Unix(p) => p.display().to_string(),
    }
}

/// `postgresql://user@host:port/db`, never the password.
fn shown(c: &postgres::Config) -> String {
    let host = c.get_hosts().first().map_or("localhost".into(), host_name);
    let port = c.get_ports().first().copied().unwrap_or(5432);
    let user = c.get_user().map(|u| format!("{u}@")).unwrap_or_default();
    let db = c.get_dbname().unwrap_or("");
    format!("postgresql://{user}{host}:{port}/{db}")
}

/// An error and its causes on one line.
fn one_line(e: &dyn StdError) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let t = c.to_string();
        if !s.contains(&t) {
            s = format!("{s}: {t}");
        }
        cause = c.source();
    }
    s.replace('\n', "; ")
}

/// A value going to or coming from the database.
#[derive(Clone, Debug, PartialEq)]
pub enum Val {
    Null,
    Int(i64),
    Float(f64),
    Text(String),
    /// Bytes: a run's files in the study's artifact table (`BLOB`, `BYTEA`).
    Blob(Vec<u8>),
}

impl Val {
    pub fn int(&self) -> Option<i64> {
        match self {
            Val::Int(i) => Some(*i),
            _ => None,
        }
    }

    pub fn float(&self) -> Option<f64> {
        match self {
            Val::Float(f) => Some(*f),
            Val::Int(i) => Some(*i as f64),
            _ => None,
        }
    }

    pub fn text(&self) -> Option<&str> {
        match self {
            Val::Text(s) => Some(s),
            _ => None,
        }
    }

    pub fn blob(&self) -> Option<&[u8]> {
        match self {
            Val::Blob(b) => Some(b),
            _ => None,
        }
    }
}

impl From<i64> for Val {
    fn from(v: i64) -> Self {
        Val::Int(v)
    }
}
impl From<f64> for Val {
    fn from(v: f64) -> Self {
        Val::Float(v)
    }
}
impl From<&str> for Val {
    fn from(v: &str) -> Self {
        Val::Text(v.into())
    }
}
impl From<String> for Val {
    fn from(v: String) -> Self {
        Val::Text(v)
    }
}
impl<T: Into<Val>> From<Option<T>> for Val {
    fn from(v: Option<T>) -> Self {
        v.map_or(Val::Null, Into::into)
    }
}

impl rusqlite::ToSql for Val {
    fn to_sql(&self) -> rusqlite::Result<ToSqlOutput<'_>> {
        Ok(match self {
            Val::Null => ToSqlOutput::Borrowed(ValueRef::Null),
            Val::Int(i) => ToSqlOutput::Borrowed(ValueRef::Integer(*i)),
            Val::Float(f) => ToSqlOutput::Borrowed(ValueRef::Real(*f)),
            Val::Text(s) => ToSqlOutput::Borrowed(ValueRef::Text(s.as_bytes())),
            Val::Blob(b) => ToSqlOutput::Borrowed(ValueRef::Blob(b)),
        })
    }
}

type BoxError = Box<dyn StdError + Sync + Send>;

/// Microseconds between 1970-01-01 and PostgreSQL's epoch, 2000-01-01.
const PG_EPOCH_US: i64 = 946_684_800_000_000;

/// `YYYY-MM-DD HH:MM:SS[.ffffff]` (UTC) as microseconds since 1970-01-01.
fn parse_timestamp(s: &str) -> Option<i64> {
    let (date, time) = s.trim().split_once(' ')?;
    let mut d = date.splitn(3, '-').map(|x| x.parse::<i64>().ok());
    let (y, m, day) = (d.next()??, d.next()??, d.next()??);
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let mut t = hms.splitn(3, ':').map(|x| x.parse::<i64>().ok());
    let (hh, mm, ss) = (t.next()??, t.next()??, t.next()??);
    let digits: String = frac.chars().chain("000000".chars()).take(6).collect();
    let us: i64 = digits.parse().ok()?;
    // Days from civil (H. Hinnant's algorithm).
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let doy = (153 * ((m + 9) % 12) + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some(((days * 86_400 + hh * 3600 + mm * 60 + ss) * 1_000_000) + us)
}

/// Microseconds since 1970-01-01 as `YYYY-MM-DD HH:MM:SS.ffffff`.
fn format_timestamp(us: i64) -> String {
    format_utc(us.div_euclid(1_000_000), us.rem_euclid(1_000_000) as u32)
}

impl ToSql for Val {
    fn to_sql(&self, ty: &Type, out: &mut BytesMut) -> std::result::Result<IsNull, BoxError> {
        match self {
            Val::Null => Ok(IsNull::Yes),
            Val::Int(i) => match *ty {
                Type::INT2 => i16::try_from(*i)?.to_sql(ty, out),
                Type::INT4 => i32::try_from(*i)?.to_sql(ty, out),
                Type::INT8 => i.to_sql(ty, out),
                Type::FLOAT8 => (*i as f64).to_sql(ty, out),
                _ => Err(format!("an integer for a column of type {ty}").into()),
            },
            Val::Float(f) => match *ty {
                Type::FLOAT8 => f.to_sql(ty, out),
                Type::FLOAT4 => (*f as f32).to_sql(ty, out),
                _ => Err(format!("a float for a column of type {ty}").into()),
            },
            Val::Text(s) => match *ty {
                Type::TIMESTAMP => {
                    let us = parse_timestamp(s).ok_or_else(|| format!("`{s}` is not a time"))?;
                    (us - PG_EPOCH_US).to_sql(&Type::INT8, out)
                }
                // Text and enums both travel as their UTF-8 text.
                _ if matches!(ty.kind(), Kind::Enum(_)) => s.as_str().to_sql(&Type::TEXT, out),
                Type::TEXT | Type::VARCHAR | Type::BPCHAR | Type::NAME => {
                    s.as_str().to_sql(ty, out)
                }
                _ => Err(format!("text for a column of type {ty}").into()),
            },
            Val::Blob(b) => match *ty {
                Type::BYTEA => b.as_slice().to_sql(ty, out),
                _ => Err(format!("bytes for a column of type {ty}").into()),
            },
        }
    }

    fn accepts(_: &Type) -> bool {
        true
    }

    postgres::types::to_sql_checked!();
}

impl<'a> FromSql<'a> for Val {
    fn from_sql(ty: &Type, raw: &'a [u8]) -> std::result::Result<Self, BoxError> {
        Ok(match *ty {
            Type::INT2 => Val::Int(i16::from_sql(ty, raw)?.into()),
            Type::INT4 => Val::Int(i32::from_sql(ty, raw)?.into()),
            Type::INT8 => Val::Int(i64::from_sql(ty, raw)?),
            Type::FLOAT4 => Val::Float(f32::from_sql(ty, raw)?.into()),
            Type::FLOAT8 => Val::Float(f64::from_sql(ty, raw)?),
            Type::TIMESTAMP => Val::Text(format_timestamp(
                i64::from_sql(&Type::INT8, raw)? + PG_EPOCH_US,
            )),
            Type::BOOL => Val::Int(bool::from_sql(ty, raw)?.into()),
            Type::BYTEA => Val::Blob(raw.to_vec()),
            _ => Val::Text(std::str::from_utf8(raw)?.to_owned()),
        })
    }

    fn from_sql_null(_: &Type) -> std::result::Result<Self, BoxError> {
        Ok(Val::Null)
    }

    fn accepts(_: &Type) -> bool {
        true
    }
}

/// A database error, its causes on one line; `lost` when the connection is gone.
#[derive(Debug)]
pub struct DbError {
    pub message: String,
    pub lost: bool,
    /// The database file itself is damaged (SQLite: corrupt, or not a database): bad input.
    pub damaged: bool,
}

impl fmt::Display for DbError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl From<rusqlite::Error> for DbError {
    fn from(e: rusqlite::Error) -> Self {
        let damaged = matches!(
            e.sqlite_error_code(),
            Some(rusqlite::ErrorCode::DatabaseCorrupt | rusqlite::ErrorCode::NotADatabase)
        );
        DbError {
            message: one_line(&e),
            lost: false,
            damaged,
        }
    }
}

impl From<postgres::Error> for DbError {
    fn from(e: postgres::Error) -> Self {
        let lost = e.is_closed()
            || e.as_db_error().is_some_and(|d| {
                // Class 57: the server is shutting down or the operator ended the session.
                d.code().code().starts_with("57") || d.code().code().starts_with("08")
            })
            || e.as_db_error().is_none() && e.to_string().starts_with("error communicating");
        let message = match e.as_db_error() {
            Some(d) => one_line(d),
            None => one_line(&e),
        };
        DbError {
            message,
            lost,
            damaged: false,
        }
    }
}

pub type DbResult<T> = std::result::Result<T, DbError>;

/// What a write transaction locks.
#[derive(Clone, Copy, Debug)]
pub enum Lock {
    /// Nothing beyond what the statements lock (SQLite still locks the file).
    None,
    /// Schema and study creation: one writer at a time in the whole database.
    Global,
    /// The study's row (and with it the numbering of its trials).
    Study(i64),
    /// The study that holds this trial.
    StudyOf(i64),
}

/// An open connection.
pub enum Db {
    Sqlite(rusqlite::Connection),
    Postgres {
        client: Box<postgres::Client>,
        statements: HashMap<String, postgres::Statement>,
    },
}

/// A key for `pg_advisory_xact_lock` that serialises schema and study creation.
const CREATE_LOCK: i64 = 0x6372_616e_652d_726c; // "crane-rl"

/// `?N` placeholders as PostgreSQL's `$N`.
fn pg_placeholders(sql: &str) -> String {
    let mut out = String::with_capacity(sql.len());
    let mut chars = sql.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '?' && chars.peek().is_some_and(|d| d.is_ascii_digit()) {
            out.push('$');
        } else {
            out.push(c);
        }
    }
    out
}

impl Db {
    /// Opens the file or connects to the server. Connection failures (an unreachable host, a
    /// refused password) name the server, never the password.
    pub fn connect(loc: &Location) -> Result<Self> {
        match loc {
            Location::Sqlite(path) => {
                let c = rusqlite::Connection::open(path).map_err(|e| sqlite_open_err(path, e))?;
                c.busy_timeout(Duration::from_secs(120))
                    .map_err(|e| sqlite_open_err(path, e))?;
                Ok(Db::Sqlite(c))
            }
            Location::Postgres(t) => {
                let mut config = t.config.clone();
                if config.get_password().is_none() {
                    if let Some(p) = password_for(&config) {
                        config.password(p);
                    }
                }
                if config.get_connect_timeout().is_none() {
                    config.connect_timeout(Duration::from_secs(10));
                }
                let host = config
                    .get_hosts()
                    .first()
                    .map_or("localhost".into(), host_name);
                let refused = |e: postgres::Error| Error::Storage {
                    at: t.shown.clone(),
                    message: format!(
                        "cannot connect: {}",
                        t.tls.explain(&DbError::from(e).message, &host)
                    ),
                };
                let mut client = connect_with_tls(config, &t.tls).map_err(|e| match e {
                    TlsOr::Tls(m) => Error::Storage {
                        at: t.shown.clone(),
                        message: m,
                    },
                    TlsOr::Pg(e) => refused(e),
                })?;
                client
                    .batch_execute("SET TIME ZONE 'UTC'")
                    .map_err(refused)?;
                Ok(Db::Postgres {
                    client: Box::new(client),
                    statements: HashMap::new(),
                })
            }
        }
    }

    pub fn is_postgres(&self) -> bool {
        matches!(self, Db::Postgres { .. })
    }

    fn pg_statement(
        client: &mut postgres::Client,
        cache: &mut HashMap<String, postgres::Statement>,
        sql: &str,
    ) -> DbResult<postgres::Statement> {
        if let Some(s) = cache.get(sql) {
            return Ok(s.clone());
        }
        let s = client.prepare(&pg_placeholders(sql))?;
        cache.insert(sql.to_owned(), s.clone());
        Ok(s)
    }

    /// Runs a statement; the number of rows it changed.
    pub fn execute(&mut self, sql: &str, params: &[Val]) -> DbResult<u64> {
        match self {
            Db::Sqlite(c) => {
                let mut q = c.prepare_cached(sql)?;
                Ok(q.execute(rusqlite::params_from_iter(params))? as u64)
            }
            Db::Postgres { client, statements } => {
                let st = Self::pg_statement(client, statements, sql)?;
                let p: Vec<&(dyn ToSql + Sync)> =
                    params.iter().map(|v| v as &(dyn ToSql + Sync)).collect();
                Ok(client.execute(&st, &p)?)
            }
        }
    }

    /// Runs a query; its rows.
    pub fn query(&mut self, sql: &str, params: &[Val]) -> DbResult<Vec<Vec<Val>>> {
        match self {
            Db::Sqlite(c) => {
                let mut q = c.prepare_cached(sql)?;
                let n = q.column_count();
                let mut rows = q.query(rusqlite::params_from_iter(params))?;
                let mut out = Vec::new();
                while let Some(r) = rows.next()? {
                    let row = (0..n)
                        .map(|i| {
                            Ok(match r.get_ref(i)? {
                                ValueRef::Null => Val::Null,
                                ValueRef::Integer(i) => Val::Int(i),
                                ValueRef::Real(f) => Val::Float(f),
                                ValueRef::Text(t) => {
                                    Val::Text(String::from_utf8_lossy(t).into_owned())
                                }
                                ValueRef::Blob(b) => Val::Blob(b.to_vec()),
                            })
                        })
                        .collect::<rusqlite::Result<Vec<Val>>>()?;
                    out.push(row);
                }
                Ok(out)
            }
            Db::Postgres { client, statements } => {
                let st = Self::pg_statement(client, statements, sql)?;
                let p: Vec<&(dyn ToSql + Sync)> =
                    params.iter().map(|v| v as &(dyn ToSql + Sync)).collect();
                client
                    .query(&st, &p)?
                    .iter()
                    .map(|r| {
                        (0..r.len())
                            .map(|i| r.try_get::<_, Val>(i).map_err(DbError::from))
                            .collect()
                    })
                    .collect()
            }
        }
    }

    /// The first column of the first row, if any.
    pub fn query_one(&mut self, sql: &str, params: &[Val]) -> DbResult<Option<Val>> {
        Ok(self
            .query(sql, params)?
            .into_iter()
            .next()
            .and_then(|r| r.into_iter().next()))
    }

    fn batch(&mut self, sql: &str) -> DbResult<()> {
        match self {
            Db::Sqlite(c) => Ok(c.execute_batch(sql)?),
            Db::Postgres { client, .. } => Ok(client.batch_execute(sql)?),
        }
    }

    /// Runs `f` in a write transaction holding `lock`; commits when `f` succeeds.
    pub fn transaction<T>(
        &mut self,
        lock: Lock,
        f: impl FnOnce(&mut Db) -> DbResult<T>,
    ) -> DbResult<T> {
        let begin = match self {
            Db::Sqlite(_) => self.batch("BEGIN IMMEDIATE"),
            Db::Postgres { .. } => self.batch("BEGIN").and_then(|()| self.pg_lock(lock)),
        };
        let out = begin.and_then(|()| f(self));
        match out {
            Ok(v) => {
                if let Err(e) = self.batch("COMMIT") {
                    let _ = self.batch("ROLLBACK");
                    return Err(e);
                }
                Ok(v)
            }
            Err(e) => {
                let _ = self.batch("ROLLBACK");
                Err(e)
            }
        }
    }

    fn pg_lock(&mut self, lock: Lock) -> DbResult<()> {
        match lock {
            Lock::None => Ok(Vec::new()),
            Lock::Global => self.query("SELECT pg_advisory_xact_lock(?1)", &[CREATE_LOCK.into()]),
            Lock::Study(id) => self.query(
                "SELECT study_id FROM studies WHERE study_id = ?1 FOR UPDATE",
                &[id.into()],
            ),
            Lock::StudyOf(trial) => self.query(
                "SELECT study_id FROM studies WHERE study_id =
                     (SELECT study_id FROM trials WHERE trial_id = ?1) FOR UPDATE",
                &[trial.into()],
            ),
        }
        .map(|_| ())
    }

    /// The tables of the database (its current schema on PostgreSQL).
    pub fn tables(&mut self) -> DbResult<Vec<String>> {
        let sql = match self {
            Db::Sqlite(_) => "SELECT name FROM sqlite_master WHERE type = 'table'",
            Db::Postgres { .. } => {
                "SELECT CAST(table_name AS TEXT) FROM information_schema.tables
                 WHERE table_schema = current_schema()"
            }
        };
        Ok(self
            .query(sql, &[])?
            .into_iter()
            .filter_map(|r| r.into_iter().next()?.text().map(str::to_owned))
            .collect())
    }

    /// Creates the schema (`sqlite` or `postgres` text) in one batch.
    pub fn create(&mut self, sqlite: &str, postgres: &str) -> DbResult<()> {
        let sql = if self.is_postgres() { postgres } else { sqlite };
        self.batch(sql)
    }

    /// An SQL expression for the current UTC time: the server's clock on PostgreSQL, this
    /// host's on an SQLite file (which lives on this host).
    pub fn now_sql(&self) -> &'static str {
        match self {
            Db::Sqlite(_) => "strftime('%Y-%m-%d %H:%M:%f000', 'now')",
            Db::Postgres { .. } => "LOCALTIMESTAMP",
        }
    }

    /// An SQL condition: heartbeat `h.heartbeat` older than `?N` seconds.
    pub fn older_than_sql(&self, n: usize) -> String {
        match self {
            Db::Sqlite(_) => {
                format!("(julianday('now') - julianday(h.heartbeat)) * 86400.0 > ?{n}")
            }
            Db::Postgres { .. } => {
                format!("h.heartbeat < LOCALTIMESTAMP - make_interval(secs => ?{n})")
            }
        }
    }
}

/// Why a connection could not be made: the TLS settings, or the server.
enum TlsOr {
    Tls(String),
    Pg(postgres::Error),
}

/// Connects with the TLS the settings ask for (none for `sslmode=disable`).
fn connect_with_tls(
    mut config: postgres::Config,
    tls: &super::tls::Tls,
) -> std::result::Result<postgres::Client, TlsOr> {
    use super::tls::SslMode;
    use postgres::config::SslMode as Pg;
    if tls.mode == SslMode::Disable {
        config.ssl_mode(Pg::Disable);
        return config.connect(postgres::NoTls).map_err(TlsOr::Pg);
    }
    config.ssl_mode(match tls.mode {
        SslMode::Prefer => Pg::Prefer,
        _ => Pg::Require,
    });
    let rustls = tls.client_config().map_err(TlsOr::Tls)?;
    let maker = tokio_postgres_rustls::MakeRustlsConnect::new(rustls);
    config.connect(maker).map_err(TlsOr::Pg)
}

fn sqlite_open_err(path: &Path, e: rusqlite::Error) -> Error {
    Error::Storage {
        at: path.display().to_string(),
        message: DbError::from(e).message,
    }
}

/// The password for a connection without one: `PGPASSWORD`, then the password file
/// (`PGPASSFILE` or `~/.pgpass`), as libpq looks them up.
fn password_for(c: &postgres::Config) -> Option<String> {
    if let Ok(p) = std::env::var("PGPASSWORD") {
        return Some(p);
    }
    let file = std::env::var_os("PGPASSFILE")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".pgpass")))?;
    let text = std::fs::read_to_string(&file).ok()?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&file).ok()?.permissions().mode();
        if mode & 0o077 != 0 {
            eprintln!(
                "warning: password file {} has group or world access; it is ignored \
                 (chmod 0600 it)",
                file.display()
            );
            return None;
        }
    }
    let host = c.get_hosts().first().map_or("localhost".into(), host_name);
    let port = c.get_ports().first().copied().unwrap_or(5432).to_string();
    let user = c.get_user().unwrap_or("");
    let db = c.get_dbname().unwrap_or(user);
    pgpass_lookup(&text, [&host, &port, db, user])
}

/// The password of the first `host:port:database:user:password` line that matches (`*`
/// matches anything; `\:` and `\\` escape).
fn pgpass_lookup(text: &str, want: [&str; 4]) -> Option<String> {
    for line in text.lines() {
        if line.trim_start().starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let mut fields = vec![String::new()];
        let mut chars = line.chars();
        while let Some(c) = chars.next() {
            match c {
                '\\' => fields.last_mut()?.extend(chars.next()),
                ':' if fields.len() < 5 => fields.push(String::new()),
                c => fields.last_mut()?.push(c),
            }
        }
        if fields.len() != 5 {
            continue;
        }
        let hit = fields[..4]
            .iter()
            .zip(want)
            .all(|(f, w)| f == "*" || f == w);
        if hit {
            return fields.pop();
        }
    }
    None
}

/// Now in UTC as `YYYY-MM-DD HH:MM:SS.ffffff`.
pub fn now_utc() -> String {
    let d = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    format_utc(d.as_secs() as i64, d.subsec_micros())
}

/// Seconds since 1970-01-01 (UTC) and microseconds as `YYYY-MM-DD HH:MM:SS.ffffff`.
pub fn format_utc(secs: i64, micros: u32) -> String {
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02}:{:02}.{micros:06}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60,
    )
}

/// The inverse of [`format_utc`]: `YYYY-MM-DD HH:MM:SS[.ffffff]` (Optuna's form) as seconds
/// since 1970-01-01 UTC; `None` for anything else.
pub fn parse_utc(text: &str) -> Option<f64> {
    let (date, time) = text.trim().split_once(' ')?;
    let d: Vec<i64> = date
        .split('-')
        .map(|x| x.parse().ok())
        .collect::<Option<_>>()?;
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let t: Vec<i64> = hms
        .split(':')
        .map(|x| x.parse().ok())
        .collect::<Option<_>>()?;
    let (&[y, m, day], &[h, min, sec]) = (d.as_slice(), t.as_slice()) else {
        return None;
    };
    if !(1..=12).contains(&m) || !(1..=31).contains(&day) || h > 23 || min > 59 || sec > 60 {
        return None;
    }
    // Days since 1970-01-01 from a civil date (H. Hinnant's algorithm, as format_utc).
    let y = y - i64::from(m <= 2);
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    let frac: f64 = format!("0.{frac}").parse().ok()?;
    Some((days * 86_400 + h * 3600 + min * 60 + sec) as f64 + frac)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_times_read_back() {
        for secs in [0i64, 951_782_400, 1_798_160_445, 4_107_542_399] {
            let text = format_utc(secs, 250_000);
            assert_eq!(parse_utc(&text), Some(secs as f64 + 0.25), "{text}");
        }
        assert_eq!(parse_utc("2026-12-25 02:30:46"), Some(1_798_165_846.0));
        for bad in [
            "",
            "2026-13-01 00:00:00",
            "2026-12-25T02:30:46",
            "x-y-z 1:2:3",
        ] {
            assert_eq!(parse_utc(bad), None, "{bad}");
        }
    }

    #[test]
    fn placeholders_and_redaction() {
        assert_eq!(
            pg_placeholders("SELECT ?1, '?', ?12 WHERE x = ?2"),
            "SELECT $1, '?', $12 WHERE x = $2"
        );
        assert_eq!(
            redact_url("postgresql://crane:s3cret@db.example:5433/optuna?sslmode=disable"),
            "postgresql://crane:***@db.example:5433/optuna?sslmode=disable"
        );
        assert_eq!(
            redact_url("postgresql://crane@h/db"),
            "postgresql://crane@h/db"
        );
        let Location::Postgres(t) =
            Location::parse("postgresql://crane:s3cret@db.example:5433/optuna").unwrap()
        else {
            panic!()
        };
        assert_eq!(t.shown, "postgresql://crane@db.example:5433/optuna");
        assert!(!format!("{t:?}").contains("s3cret"));
        let e = Location::parse("postgresql://crane:s3cret@db.example:notaport/x")
            .err()
            .unwrap()
            .to_string();
        assert!(!e.contains("s3cret") && e.contains("--storage"), "{e}");
        assert!(matches!(
            Location::parse("sqlite:///runs/study.db").unwrap(),
            Location::Sqlite(p) if p == Path::new("runs/study.db")
        ));
        let e = Location::parse("mysql://crane:s3cret@db/x").err().unwrap();
        let msg = e.to_string();
        assert!(
            msg.contains("mysql:// is not a storage") && !msg.contains("s3cret"),
            "{msg}"
        );
        assert_eq!(e.exit_code(), 2);
    }

    #[test]
    fn timestamps_round_trip_through_postgres_micros() {
        // 2000-01-01 00:00:00 is PostgreSQL's zero; 2026-12-15 11:21:19.000042 by `date -d`.
        assert_eq!(parse_timestamp("2000-01-01 00:00:00"), Some(PG_EPOCH_US));
        let us = parse_timestamp("2026-12-15 11:21:19.000042").unwrap();
        assert_eq!(us, 1_797_333_679_000_042);
        assert_eq!(format_timestamp(us), "2026-12-15 11:21:19.000042");
        assert_eq!(parse_timestamp("1969-12-31 23:59:59.5"), Some(-500_000));
        assert_eq!(parse_timestamp("yesterday"), None);
    }

    #[test]
    fn pgpass_lines_match_as_libpq_matches_them() {
        let text = "# comment\n\
                    other:5432:*:crane:wrong\n\
                    db.example:5433:optuna:crane:pa\\:ss\n\
                    *:*:*:crane:fallback\n";
        let get = |h: &str, p: &str| pgpass_lookup(text, [h, p, "optuna", "crane"]);
        assert_eq!(get("db.example", "5433").as_deref(), Some("pa:ss"));
        assert_eq!(get("db.example", "5432").as_deref(), Some("fallback"));
        assert_eq!(pgpass_lookup(text, ["x", "1", "d", "nobody"]), None);
    }
}
