//! A run's or a sweep's CSV files read back: rows of text with their line numbers, and the
//! header's column positions. The sweeper's summary and `report` both read through it, so a
//! damaged file is refused the same way wherever it is read: a missing column, an unreadable
//! line or a cell that is not a number is a [`Error::BadFile`] naming the file and the line.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// A CSV file read into rows of strings, with its header's column positions.
pub struct Table {
    path: PathBuf,
    cols: BTreeMap<String, usize>,
    /// (line number, fields)
    pub rows: Vec<(usize, Vec<String>)>,
}

impl Table {
    /// Reads `path`; fields are trimmed, and every row must have the header's width.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let bad = |message: String| Error::BadFile {
            path: path.into(),
            message,
        };
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let header = reader
            .headers()
            .map_err(|e| bad(format!("header: {e}")))?
            .clone();
        if header.is_empty() || (header.len() == 1 && header[0].is_empty()) {
            return Err(bad("empty file, expected a CSV header".into()));
        }
        let cols = header
            .iter()
            .enumerate()
            .map(|(i, c)| (c.to_string(), i))
            .collect();
        let mut rows = Vec::new();
        for (i, rec) in reader.records().enumerate() {
            let rec = rec.map_err(|e| bad(format!("line {}: {e}", i + 2)))?;
            rows.push((i + 2, rec.iter().map(str::to_string).collect()));
        }
        Ok(Table {
            path: path.into(),
            cols,
            rows,
        })
    }

    /// An error at `line` of this file.
    pub fn bad(&self, line: usize, message: String) -> Error {
        Error::BadFile {
            path: self.path.clone(),
            message: format!("line {line}: {message}"),
        }
    }

    /// Refuses a table that lacks any of these columns, even with no rows to read them from (a
    /// damaged file must not pass as an empty one, its run silently left out).
    pub fn require(&self, names: &[&str]) -> Result<()> {
        names.iter().try_for_each(|n| self.col(n).map(|_| ()))
    }

    /// Column index, or an error naming the missing column.
    pub fn col(&self, name: &str) -> Result<usize> {
        self.cols.get(name).copied().ok_or_else(|| Error::BadFile {
            path: self.path.clone(),
            message: format!("no `{name}` column in the header"),
        })
    }

    /// Column `col` of `row` ("" past its end).
    pub fn text<'a>(&self, row: &'a [String], col: usize) -> &'a str {
        row.get(col).map(String::as_str).unwrap_or("")
    }

    /// A number; an empty field is NaN, anything else unparsable is an error.
    pub fn num(&self, line: usize, row: &[String], name: &str) -> Result<f64> {
        let s = self.text(row, self.col(name)?);
        if s.is_empty() {
            return Ok(f64::NAN);
        }
        s.parse::<f64>()
            .map_err(|_| self.bad(line, format!("`{name}` is not a number: {s:?}")))
    }

    /// Column `name` of every row as numbers, as [`Table::num`] reads each; a missing column
    /// is an error even when there are no rows.
    pub fn nums(&self, name: &str) -> Result<Vec<f64>> {
        self.col(name)?;
        self.rows
            .iter()
            .map(|(line, row)| self.num(*line, row, name))
            .collect()
    }

    /// A field that must not be empty.
    pub fn word(&self, line: usize, row: &[String], name: &str) -> Result<String> {
        let s = self.text(row, self.col(name)?);
        if s.is_empty() {
            return Err(self.bad(line, format!("`{name}` is empty")));
        }
        Ok(s.to_string())
    }

    /// A whole number.
    pub fn whole(&self, line: usize, row: &[String], name: &str) -> Result<u64> {
        let s = self.text(row, self.col(name)?);
        s.parse::<u64>()
            .map_err(|_| self.bad(line, format!("`{name}` is not a whole number: {s:?}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> Result<Table> {
        let dir = std::env::temp_dir().join(format!("crane-rl-table-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(format!("t{}.csv", text.len()));
        std::fs::write(&p, text).unwrap();
        let t = Table::read(&p);
        std::fs::remove_file(&p).unwrap();
        t
    }

    #[test]
    fn cells_are_read_by_column_and_damage_is_named_at_its_line() {
        let t = table("a, b,seed\n1,,3\n2.5,NaN,4\n").unwrap();
        assert_eq!(t.nums("a").unwrap(), [1.0, 2.5]);
        let b = t.nums("b").unwrap();
        assert!(
            b[0].is_nan() && b[1].is_nan(),
            "empty and NaN cells are NaN"
        );
        let (line, row) = &t.rows[1];
        assert_eq!(t.whole(*line, row, "seed").unwrap(), 4);
        let e = t.word(2, &t.rows[0].1, "b").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("`b` is empty"), "{e}");
        let e = t.nums("c").unwrap_err().to_string();
        assert!(e.contains("no `c` column"), "{e}");
        let bad = table("a\n1\nx\n").unwrap();
        let e = bad.nums("a").unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("not a number"), "{e}");
        let e = table("a,b\n1\n")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("line 2"), "a short row is refused: {e}");
        let e = table("junk\n")
            .unwrap()
            .nums("approx_kl")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no `approx_kl` column"),
            "a header alone is checked too: {e}"
        );
        let e = table("").err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("empty file"), "{e}");
    }
}
