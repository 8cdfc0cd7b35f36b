//! Logged actions for `play --actions FILE`, one reader for both environments: CSV with one
//! row of action values per step, each in [-1, 1]. Blank lines are skipped; a first row of
//! the right width with no number in it is a header. Every other row must have exactly the
//! action space's width and numbers only; a message names the file, row and column.

use std::path::Path;

use crate::error::{Error, Result};

/// Reads rows of `names.len()` actions (`names` are the components, for messages).
pub fn read(path: &Path, names: &[&str]) -> Result<Vec<Vec<f32>>> {
    let bad = |message: String| Error::BadFile {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut rows = Vec::new();
    for (index, record) in reader.records().enumerate() {
        let record = record.map_err(|e| bad(format!("not valid CSV: {e}")))?;
        let row = record.position().map_or(index as u64 + 1, |p| p.line());
        if record.len() != names.len() {
            return Err(bad(format!(
                "row {row}: expected {} values ({}), got {}",
                names.len(),
                names.join(", "),
                record.len()
            )));
        }
        if index == 0 && record.iter().all(|f| f.parse::<f64>().is_err()) {
            continue;
        }
        let mut a = Vec::with_capacity(names.len());
        for (k, field) in record.iter().enumerate() {
            let col = k + 1;
            let x: f32 = field.parse().map_err(|_| {
                bad(format!(
                    "row {row}, column {col}: `{field}` is not a number"
                ))
            })?;
            if !x.is_finite() {
                return Err(bad(format!(
                    "row {row}, column {col}: {field} is not a finite number"
                )));
            }
            if !(-1.0..=1.0).contains(&x) {
                return Err(bad(format!(
                    "row {row}, column {col}: {field} is outside [-1, 1]"
                )));
            }
            a.push(x);
        }
        rows.push(a);
    }
    if rows.is_empty() {
        return Err(bad("no action rows".into()));
    }
    Ok(rows)
}
