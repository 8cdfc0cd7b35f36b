//! The protocol's headline tables in the shape of the paper's Tables 5 and 6: per environment,
//! each family's ranks #1..#k (the study's trial and its value, the test score of the final
//! models with deterministic and with sampled actions across the seeds, with 95% intervals),
//! then the swaps, each row beside what the paper reported. They open the report's index.md.

use std::fmt::Write as _;
use std::path::Path;

use super::{Pair, Protocol};
use crate::config::EvalActions;
use crate::eval::stats::{self, Summary};
use crate::report::data::{Cond, Sweep};

/// One row: a (sweep, variant) of the protocol.
struct Row<'a> {
    label: String,
    trial: String,
    sweep: &'a Sweep,
    variant: String,
    paper: &'static str,
}

/// The Markdown of every environment's table, over the sweeps the report reads.
pub fn markdown(p: &Protocol, sweeps: &[Sweep]) -> String {
    let mut out = String::from("## The protocol's results beside the paper's\n\n");
    let _ = writeln!(
        out,
        "Final models, {} test episodes per seed; mean ± std across the seeds, [95% CI of the \
         mean]. Each family's ranks are its study's best trials, retrained from scratch; a swap \
         retrains a rank's hyperparameters with the other family. Trial values are the \
         study's objective (the final validation evaluation, {} actions).\n",
        p.plan.episodes,
        match p.plan.objective {
            EvalActions::Deterministic => "deterministic",
            EvalActions::Sampled => "sampled",
        }
    );
    for env in ["crane", "lunar"] {
        let rows = rows(p, sweeps, env);
        if rows.is_empty() {
            continue;
        }
        let _ = writeln!(out, "{}", table(env, &rows));
    }
    out
}

fn rows<'a>(p: &Protocol, sweeps: &'a [Sweep], env: &str) -> Vec<Row<'a>> {
    let mut base = Vec::new();
    let mut swaps = Vec::new();
    for pair in &p.plan.pairs {
        for rank in 1..=p.plan.top {
            let dir = p.layout.sweep(&pair.name, rank);
            let Some(sweep) = sweeps.iter().find(|s| same_dir(&s.dir, &dir)) else {
                continue;
            };
            let Some(first) = sweep.runs.iter().find(|r| r.variant == "base") else {
                continue;
            };
            if first.env != env {
                continue;
            }
            let family = first.distribution.clone();
            let trial = trial_of(&p.layout.tune(&pair.name).join(format!("best-{rank}.toml")));
            base.push(Row {
                label: format!("{} #{rank}", title(&family)),
                trial: trial.clone(),
                sweep,
                variant: "base".into(),
                paper: paper(env, &family, rank),
            });
            if let Some(swap) = swap_row(pair, sweep, &family, rank, trial) {
                swaps.push(swap);
            }
        }
    }
    base.sort_by_key(|r| family_order(&r.label));
    base.extend(swaps);
    base
}

fn swap_row<'a>(
    pair: &Pair,
    sweep: &'a Sweep,
    from: &str,
    rank: u64,
    trial: String,
) -> Option<Row<'a>> {
    let to = pair.swap.as_ref()?;
    let variant = format!("swap-{to}");
    sweep
        .runs
        .iter()
        .any(|r| r.variant == variant)
        .then(|| Row {
            label: format!(
                "{} with {} #{rank}'s hyperparameters",
                title(to),
                title(from)
            ),
            trial,
            sweep,
            variant,
            paper: match (
                sweep.runs.first().map(|r| r.env.as_str()),
                to.as_str(),
                rank,
            ) {
                (Some("crane"), "kumaraswamy", 1) => "0.97",
                _ => "",
            },
        })
}

fn table(env: &str, rows: &[Row]) -> String {
    let crane = crate::env::kind::reports_success(env);
    let (metric, what) = if crane {
        ("success_rate", "success")
    } else {
        ("return_mean", "return")
    };
    let mut t = format!(
        "### {}\n\n| | trial (value) | seeds | {what}, deterministic | {what}, sampled |",
        if crane {
            "Crane (the paper's Table 6)"
        } else {
            "LunarLander (the paper's Table 5)"
        }
    );
    t += if crane {
        " seeds at 0 | collisions | completion (s) | paper |\n|---|---|---|---|---|---|---|---|---|\n"
    } else {
        " paper |\n|---|---|---|---|---|---|\n"
    };
    let digits = if crane { 3 } else { 1 };
    for r in rows {
        let det = values(r, "deterministic", metric);
        let smp = values(r, "stochastic", metric);
        let _ = write!(
            t,
            "| {} | {} | {} | {} | {} |",
            r.label,
            r.trial,
            det.len(),
            cell(&stats::summarize(&det), digits),
            cell(&stats::summarize(&smp), digits)
        );
        if crane {
            let zero = det.iter().filter(|v| **v == 0.0).count();
            let coll = stats::summarize(&values(r, "deterministic", "collision_rate"));
            let time = stats::summarize(&values(r, "deterministic", "completion_s"));
            let _ = write!(t, " {zero} | {} | {} |", short(&coll, 3), short(&time, 2));
        }
        let _ = writeln!(t, " {} |", r.paper);
    }
    t
}

/// The row's final models' `metric` per seed under `mode`.
fn values(r: &Row, mode: &str, metric: &str) -> Vec<f64> {
    let cond = Cond {
        model: "final".into(),
        mode: mode.into(),
    };
    let mut runs: Vec<_> = r
        .sweep
        .runs
        .iter()
        .filter(|x| x.variant == r.variant && x.cond == cond)
        .collect();
    runs.sort_by_key(|x| x.seed);
    runs.iter().map(|x| x.metric(metric)).collect()
}

fn cell(s: &Summary, d: usize) -> String {
    if s.n == 0 {
        return "–".into();
    }
    if s.n == 1 {
        return format!("{:.d$}", s.mean);
    }
    format!(
        "{:.d$} ± {:.d$} [{:.d$}, {:.d$}]",
        s.mean, s.std, s.ci95_low, s.ci95_high
    )
}

fn short(s: &Summary, d: usize) -> String {
    match s.n {
        0 => "–".into(),
        _ => format!("{:.d$}", s.mean),
    }
}

/// "trial 37 (0.9600)" from a best-k.toml's first line (`# Trial 37 of study ...: m = v`).
fn trial_of(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let first = text.lines().next().unwrap_or("");
    let number = first
        .strip_prefix("# Trial ")
        .and_then(|r| r.split_whitespace().next());
    let value = first
        .rsplit_once(" = ")
        .and_then(|(_, v)| v.trim().parse::<f64>().ok());
    match (number, value) {
        (Some(n), Some(v)) => format!("{n} ({v:.4})"),
        (Some(n), None) => n.to_string(),
        _ => "–".into(),
    }
}

fn same_dir(a: &Path, b: &Path) -> bool {
    a == b
        || a.canonicalize()
            .ok()
            .is_some_and(|x| b.canonicalize().ok() == Some(x))
}

fn title(family: &str) -> String {
    crate::policy::family(family).map_or_else(|_| family.to_string(), |f| f.title.to_string())
}

/// Rows by family in the paper's order (ranks keep their order within a family).
fn family_order(label: &str) -> usize {
    let reg = crate::policy::REGISTRY;
    reg.iter()
        .position(|f| label.starts_with(f.title))
        .unwrap_or(reg.len())
}

/// What the paper reported for a family's rank (Tables 5 and 6; the crane's ranges span its
/// ranks, so they stand beside #1).
fn paper(env: &str, family: &str, rank: u64) -> &'static str {
    match (env, family, rank) {
        ("lunar", "gaussian", 1) => "244.9 ± 10.9",
        ("lunar", "kumaraswamy", 1) => "240.8 ± 23.8",
        ("lunar", "beta", 1) => "219.8 ± 5.2",
        ("lunar", "beta", 2) => "233.0 ± 14.5",
        ("crane", "gaussian", 1) => "0.93–0.99 (#1–#3), collisions ≤ 0.04",
        ("crane", "kumaraswamy", 1) => "0.80–0.84 (#1–#3), collisions ≤ 0.04",
        ("crane", "beta", 1) => "0.78–0.87 (#1–#3), collisions ≤ 0.04",
        _ => "",
    }
}
