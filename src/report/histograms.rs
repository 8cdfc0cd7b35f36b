//! Per-action histograms of the test episodes (the paper's future work): for each action
//! component and each test mode of the final model, the share of test actions per bin, all
//! seeds of a group pooled, one line per distribution.

use std::collections::BTreeMap;

use super::data::Cond;
use super::figures::{render, Figure};
use super::plots::{Grid, LinePanel, Series};
use super::{EnvReport, Group};
use crate::error::Result;

/// The names of the environment's action components.
fn action_names(env: &str) -> &'static [&'static str] {
    crate::env::kind::kind(env).map_or(&[], |k| k.action_names)
}

/// A bin's edges as exact keys (the bins of every run of a sweep are the same numbers).
type Edges = (u64, u64);

/// The pooled histogram of `g` for one condition and action component: (low, high, share),
/// ascending; empty when the group recorded no actions.
pub fn pooled(g: &Group, cond: &Cond, dim: usize) -> Vec<(f64, f64, f64)> {
    let mut bins: BTreeMap<Edges, (f64, f64, f64)> = BTreeMap::new();
    for seed in g.seeds() {
        let Some(run) = g.sweep.actions.get(&(g.variant.clone(), seed)) else {
            continue;
        };
        for b in run.iter().filter(|b| &b.cond == cond && b.dim == dim) {
            let key = (b.low.to_bits() ^ (1 << 63), b.high.to_bits() ^ (1 << 63));
            bins.entry(key).or_insert((b.low, b.high, 0.0)).2 += b.count;
        }
    }
    let mut v: Vec<(f64, f64, f64)> = bins.into_values().collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = v.iter().map(|b| b.2).sum();
    if total > 0.0 {
        for b in &mut v {
            b.2 /= total;
        }
    }
    v
}

/// A histogram as a step line: each bin's share drawn flat across the bin.
fn steps(bins: &[(f64, f64, f64)]) -> Vec<(f64, f64, f64, f64)> {
    bins.iter()
        .flat_map(|&(lo, hi, share)| {
            let pct = 100.0 * share;
            [(lo, pct, f64::NAN, f64::NAN), (hi, pct, f64::NAN, f64::NAN)]
        })
        .collect()
}

/// The figure of one environment: rows = test modes of the final model, columns = action
/// components.
pub fn action_histograms(env: &EnvReport) -> Result<Figure> {
    let names = action_names(&env.env);
    let colours = super::plots::colours(env);
    let mut panels = Vec::new();
    for mode in ["deterministic", "stochastic"] {
        let cond = Cond {
            model: "final".into(),
            mode: mode.into(),
        };
        for (dim, name) in names.iter().enumerate() {
            let series = env
                .groups
                .iter()
                .zip(&colours)
                .map(|(g, &colour)| Series {
                    label: g.label(),
                    colour,
                    points: steps(&pooled(g, &cond, dim)),
                })
                .filter(|s| !s.points.is_empty())
                .collect();
            panels.push(LinePanel {
                title: format!("{name} · {mode}"),
                x_desc: "action".into(),
                y_desc: "share of test actions (%)".into(),
                series,
                log_y: false,
                y_range: None,
                empty_note: "no test_actions.csv in the runs".into(),
            });
        }
    }
    let cols = names.len();
    render(
        &format!("{}-action-histograms", env.env),
        "Per-action histograms of the test episodes (the paper's future work): the share of all \
         test actions of the final model falling in each bin of width 0.05 on [-1, 1], every \
         seed's test episodes pooled; top row acting deterministically, bottom row sampling \
         the policy. Actions are those sent to the environment, after the family's mapping to \
         [-1, 1].",
        (520 * cols as u32, 900),
        &Grid { panels, cols },
    )
}
