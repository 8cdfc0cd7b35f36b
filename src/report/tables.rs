//! The paper's tables: Table 5 (LunarLander test score) and Table 6 (crane success, collision
//! and completion time), one per environment over all its sweeps, in Markdown and CSV, plus a
//! diagnostics table (approx KL, gradient variance, wall times).
//!
//! Every cell is [`stats::summarize`] of one runs.csv metric across seeds: the function
//! `crane-rl eval` uses for summary.csv, so the two agree; [`check_summary`] verifies it.

use std::fmt::Write as _;

use super::data::{Cond, SUMMARY_VALUES};
use super::{EnvReport, Group};
use crate::eval::stats::{self, Summary};

/// One metric column of a table.
#[derive(Clone, Copy, Debug)]
pub struct Column {
    /// The runs.csv column.
    pub metric: &'static str,
    /// Header text, with the unit.
    pub label: &'static str,
    /// Decimals printed in Markdown (the CSV keeps full precision).
    pub digits: usize,
    /// Whether the IQM and its bootstrap interval are shown in Markdown.
    pub iqm: bool,
}

const fn col(metric: &'static str, label: &'static str, digits: usize, iqm: bool) -> Column {
    Column {
        metric,
        label,
        digits,
        iqm,
    }
}

/// Table 5: LunarLander test score.
pub const TABLE5: [Column; 2] = [
    col("return_mean", "Test score (return)", 1, true),
    col("auc", "AUC (mean validation return)", 1, false),
];

/// Table 6: the crane's success, collisions and completion time.
pub const TABLE6: [Column; 5] = [
    col("success_rate", "Success rate", 3, true),
    col("collision_rate", "Collision rate", 3, false),
    col("completion_steps", "Completion (steps)", 1, false),
    col("completion_s", "Completion (s)", 2, false),
    col("auc", "AUC (mean validation success rate)", 3, false),
];

/// What the paper reports beside its tables: KL, gradient variance, wall times.
pub const DIAGNOSTICS: [Column; 7] = [
    col("approx_kl_mean", "Approx KL per update, mean", 4, false),
    col("approx_kl_max", "Approx KL per update, max", 4, false),
    col("grad_var_mean", "Gradient variance, mean", 4, false),
    col("length_mean", "Test episode length (steps)", 1, false),
    col("episode_wall_s", "Wall time per episode (s)", 4, false),
    // A swap row and its base row share the network: their ratio is the families' cost.
    col(
        super::data::ACTING_MS,
        "Wall time per 1,000 test steps (ms)",
        2,
        false,
    ),
    col("train_wall_s", "Wall time per run (s)", 0, false),
];

/// The main table's columns for an environment.
pub fn main_columns(env: &str) -> &'static [Column] {
    if crate::env::kind::reports_success(env) {
        &TABLE6
    } else {
        &TABLE5
    }
}

/// One row: a group (sweep, variant) under one test condition, one [`Summary`] per column.
pub struct Row<'a> {
    pub group: &'a Group<'a>,
    pub cond: Cond,
    pub cells: Vec<Summary>,
}

/// Rows of `columns` for every group of `env` and every condition it has, final model before
/// best, deterministic before stochastic.
pub fn rows<'a>(env: &'a EnvReport<'a>, columns: &[Column]) -> Vec<Row<'a>> {
    let mut out = Vec::new();
    for cond in env.conds() {
        for g in &env.groups {
            let runs = g.runs(&cond);
            if runs.is_empty() {
                continue;
            }
            let cells = columns
                .iter()
                .map(|c| {
                    stats::summarize(&runs.iter().map(|r| r.metric(c.metric)).collect::<Vec<_>>())
                })
                .collect();
            out.push(Row {
                group: g,
                cond: cond.clone(),
                cells,
            });
        }
    }
    out
}

fn num(x: f64, digits: usize) -> String {
    if x.is_nan() {
        "–".into()
    } else {
        format!("{x:.digits$}")
    }
}

/// `mean ± std`, `[low, high]` and `IQM [low, high]` texts of a cell.
fn cell_texts(s: &Summary, c: &Column) -> Vec<String> {
    let d = c.digits;
    let mut v = vec![
        if s.n == 0 {
            "–".into()
        } else if s.std.is_nan() {
            num(s.mean, d)
        } else {
            format!("{} ± {}", num(s.mean, d), num(s.std, d))
        },
        if s.ci95_low.is_nan() {
            "–".into()
        } else {
            format!("[{}, {}]", num(s.ci95_low, d), num(s.ci95_high, d))
        },
    ];
    if c.iqm {
        v.push(if s.n == 0 {
            "–".into()
        } else {
            format!(
                "{} [{}, {}]",
                num(s.iqm, d),
                num(s.iqm_low, d),
                num(s.iqm_high, d)
            )
        });
    }
    v
}

/// A Markdown table of `rows` (all of one condition or mixed; the condition is a column).
pub fn markdown(rows: &[Row], columns: &[Column]) -> String {
    let mut head = [
        "Sweep",
        "Variant",
        "Distribution",
        "Model",
        "Test mode",
        "Seeds",
    ]
    .into_iter()
    .map(String::from)
    .collect::<Vec<_>>();
    for c in columns {
        head.push(format!("{} mean ± std", c.label));
        head.push("95% CI".into());
        if c.iqm {
            head.push("IQM [95% bootstrap CI]".into());
        }
    }
    let mut s = format!("| {} |\n", head.join(" | "));
    let _ = writeln!(s, "|{}", "---|".repeat(head.len()));
    for r in rows {
        let n = r.cells.first().map(|c| c.n).unwrap_or(0);
        let mut f = vec![
            r.group.sweep.name.clone(),
            r.group.variant.clone(),
            r.group.distribution.clone(),
            r.cond.model.clone(),
            r.cond.mode.clone(),
            n.to_string(),
        ];
        for (cell, c) in r.cells.iter().zip(columns) {
            let mut t = cell_texts(cell, c);
            // A column over fewer seeds (completion time of seeds without success) says so.
            if cell.n != n {
                t[0] = format!("{} (n = {})", t[0], cell.n);
            }
            f.extend(t);
        }
        let _ = writeln!(s, "| {} |", f.join(" | "));
    }
    s
}

/// Full-precision CSV of `rows`: keys, then `<metric>_<n|mean|std|ci95_low|...>` per column.
pub fn csv(rows: &[Row], columns: &[Column]) -> String {
    let mut head: Vec<String> = ["sweep", "variant", "distribution", "env", "model", "mode"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    for c in columns {
        head.extend(SUMMARY_VALUES.iter().map(|v| format!("{}_{v}", c.metric)));
    }
    let mut s = head.join(",") + "\n";
    for r in rows {
        let mut f = vec![
            r.group.sweep.name.clone(),
            r.group.variant.clone(),
            r.group.distribution.clone(),
            r.group.env.clone(),
            r.cond.model.clone(),
            r.cond.mode.clone(),
        ];
        for cell in &r.cells {
            f.extend(summary_values(cell).iter().map(|v| csv_num(*v)));
        }
        s += &(f.join(",") + "\n");
    }
    s
}

/// A number as the CSV prints it: shortest round-trip text, empty for NaN.
pub fn csv_num(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        format!("{x}")
    }
}

/// The [`SUMMARY_VALUES`] of a summary, in that order.
pub fn summary_values(s: &Summary) -> [f64; 8] {
    [
        s.n as f64,
        s.mean,
        s.std,
        s.ci95_low,
        s.ci95_high,
        s.iqm,
        s.iqm_low,
        s.iqm_high,
    ]
}

/// Compares `rows` with the sweeps' summary.csv. Returns (values compared, mismatches as
/// sentences); a value agrees when both are NaN or they differ by at most 1e-6 relative
/// (summary.csv may print fewer digits).
pub fn check_summary(rows: &[Row], columns: &[Column]) -> (usize, Vec<String>) {
    let (mut compared, mut bad) = (0, Vec::new());
    for r in rows {
        for (cell, c) in r.cells.iter().zip(columns) {
            let found =
                r.group.sweep.summary.iter().find(|s| {
                    s.variant == r.group.variant && s.cond == r.cond && s.metric == c.metric
                });
            let Some(found) = found else { continue };
            for (name, ours) in SUMMARY_VALUES.iter().zip(summary_values(cell)) {
                let theirs = found.values.get(name).copied().unwrap_or(f64::NAN);
                compared += 1;
                let same = (ours.is_nan() && theirs.is_nan())
                    || (ours - theirs).abs() <= 1e-6 * ours.abs().max(theirs.abs()).max(1e-12);
                if !same {
                    bad.push(format!(
                        "{}/summary.csv: {} {} {} {} {}: table {} vs summary {}",
                        r.group.sweep.name,
                        r.group.variant,
                        r.cond.model,
                        r.cond.mode,
                        c.metric,
                        name,
                        csv_num(ours),
                        csv_num(theirs)
                    ));
                }
            }
        }
    }
    (compared, bad)
}
