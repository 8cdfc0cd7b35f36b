//! The sweep's tables: every test episode (`episodes.csv`), one row per run, model and mode
//! (`runs.csv`), and the across-seed statistics (`summary.csv`, `summary.md`).
//!
//! Per run: the crane's success rate, collision rate and completion time (steps and seconds
//! of the successful episodes); LunarLander's return mean and std; the AUC, which is the mean
//! validation score (crane: success rate, LunarLander: return mean) over the periodic
//! evaluations of `eval.csv` (the final evaluation excluded); approx KL per update (mean and
//! max) and the policy-gradient variance from `progress.csv`; wall time of the training run
//! and per test episode.

use std::collections::BTreeMap;
use std::path::Path;

use super::RunJob;
use crate::config::{Config, EnvConfig};
use crate::error::Result;
use crate::eval::stats;
use crate::run::files::write_atomic;
use crate::run::table::Table;

/// The control period of the environment (s), for completion times in seconds.
fn dt_s(cfg: &Config) -> f64 {
    match &cfg.env {
        EnvConfig::Crane(c) => c.dt_s,
        EnvConfig::Lunar(_) => 1.0 / 50.0,
    }
}

fn mean(x: &[f64]) -> f64 {
    stats::mean(x)
}

/// Standard deviation with divisor n, as `eval.csv` and SB3's `evaluate_policy` report the
/// spread of one run's episode returns.
fn std_population(x: &[f64]) -> f64 {
    let m = mean(x);
    mean(&x.iter().map(|v| (v - m).powi(2)).collect::<Vec<f64>>()).sqrt()
}

/// Means of the non-NaN values (NaN if there are none).
fn mean_finite(x: &[f64]) -> f64 {
    let v: Vec<f64> = x.iter().copied().filter(|v| !v.is_nan()).collect();
    if v.is_empty() {
        f64::NAN
    } else {
        mean(&v)
    }
}

/// What a run's training logs say, for every row of it in runs.csv.
struct TrainingFacts {
    auc: f64,
    kl_mean: f64,
    kl_max: f64,
    grad_var_mean: f64,
    wall_s: f64,
}

fn training_facts(job: &RunJob) -> Result<TrainingFacts> {
    let ev_path = job.dir.join("eval.csv");
    let ev = Table::read(&ev_path)?;
    let metric = if job.cfg.env.kind().reports_success {
        "success_rate"
    } else {
        "return_mean"
    };
    let finals = ev.nums("final")?;
    let scores = ev.nums(metric)?;
    let periodic: Vec<f64> = scores
        .iter()
        .zip(&finals)
        .filter(|(_, f)| **f == 0.0)
        .map(|(s, _)| *s)
        .collect();
    let walls = ev.nums("wall_s")?;
    let pr_path = job.dir.join("progress.csv");
    let pr = Table::read(&pr_path)?;
    let kl = pr.nums("approx_kl")?;
    Ok(TrainingFacts {
        auc: mean_finite(&periodic),
        kl_mean: mean_finite(&kl),
        kl_max: kl
            .iter()
            .copied()
            .filter(|v| !v.is_nan())
            .fold(f64::NAN, f64::max),
        grad_var_mean: mean_finite(&pr.nums("grad_var")?),
        wall_s: walls.last().copied().unwrap_or(f64::NAN),
    })
}

/// A cell: empty for NaN, else the shortest exact text.
fn cell(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        x.to_string()
    }
}

pub const RUNS_HEADER: &str =
    "variant,distribution,env,seed,model,mode,action,episodes,return_mean,\
return_std,success_rate,collision_rate,completion_steps,completion_s,length_mean,auc,\
approx_kl_mean,approx_kl_max,grad_var_mean,train_wall_s,episode_wall_s";

/// The metrics of summary.csv, in the order of the tables.
pub const METRICS: [&str; 9] = [
    "return_mean",
    "return_std",
    "success_rate",
    "collision_rate",
    "completion_steps",
    "completion_s",
    "auc",
    "approx_kl_mean",
    "train_wall_s",
];

/// One (run, model, mode) row of runs.csv.
#[derive(Clone, Debug)]
pub struct RunRow {
    pub variant: String,
    pub distribution: String,
    pub env: String,
    pub seed: u64,
    pub model: String,
    pub mode: String,
    /// `mean`, `mode` or `median` for deterministic episodes, `sample` for stochastic ones.
    pub action: String,
    pub values: BTreeMap<&'static str, f64>,
    pub episodes: usize,
}

fn run_rows(job: &RunJob, episodes_out: &mut String) -> Result<Vec<RunRow>> {
    let facts = training_facts(job)?;
    let path = job.dir.join("test_episodes.csv");
    let t = Table::read(&path)?;
    let (mc, oc, ac) = (t.col("model")?, t.col("mode")?, t.col("action")?);
    let ret = t.nums("return")?;
    let len = t.nums("length")?;
    let succ = t.nums("success")?;
    let coll = t.nums("collision")?;
    let wall = t.nums("wall_s")?;
    let mut groups: BTreeMap<(String, String, String), Vec<usize>> = BTreeMap::new();
    for (i, (_, r)) in t.rows.iter().enumerate() {
        groups
            .entry((r[mc].clone(), r[oc].clone(), r[ac].clone()))
            .or_default()
            .push(i);
        *episodes_out += &format!(
            "{},{},{},{},{}\n",
            job.variant,
            job.cfg.policy.distribution,
            job.cfg.env.id(),
            job.seed,
            r.join(",")
        );
    }
    let dt = dt_s(&job.cfg);
    let mut out = Vec::new();
    for ((model, mode, action), idx) in groups {
        let pick = |v: &[f64]| idx.iter().map(|&i| v[i]).collect::<Vec<f64>>();
        let rets = pick(&ret);
        let ok: Vec<f64> = idx
            .iter()
            .filter(|&&i| succ[i] == 1.0)
            .map(|&i| len[i])
            .collect();
        let completion = mean_finite(&ok);
        let values = BTreeMap::from([
            ("return_mean", mean(&rets)),
            ("return_std", std_population(&rets)),
            ("success_rate", mean(&pick(&succ))),
            ("collision_rate", mean(&pick(&coll))),
            ("completion_steps", completion),
            ("completion_s", completion * dt),
            ("length_mean", mean(&pick(&len))),
            ("auc", facts.auc),
            ("approx_kl_mean", facts.kl_mean),
            ("approx_kl_max", facts.kl_max),
            ("grad_var_mean", facts.grad_var_mean),
            ("train_wall_s", facts.wall_s),
            ("episode_wall_s", mean(&pick(&wall))),
        ]);
        out.push(RunRow {
            variant: job.variant.clone(),
            distribution: job.cfg.policy.distribution.clone(),
            env: job.cfg.env.id().to_string(),
            seed: job.seed,
            model,
            mode,
            action,
            values,
            episodes: idx.len(),
        });
    }
    Ok(out)
}

fn runs_csv(rows: &[RunRow]) -> String {
    let mut s = format!("{RUNS_HEADER}\n");
    let cols: Vec<&str> = RUNS_HEADER.split(',').skip(8).collect();
    for r in rows {
        let vals: Vec<String> = cols
            .iter()
            .map(|c| cell(r.values.get(c).copied().unwrap_or(f64::NAN)))
            .collect();
        s += &format!(
            "{},{},{},{},{},{},{},{},{}\n",
            r.variant,
            r.distribution,
            r.env,
            r.seed,
            r.model,
            r.mode,
            r.action,
            r.episodes,
            vals.join(",")
        );
    }
    s
}

/// Across-seed statistics of one metric of one (variant, model, mode).
#[derive(Clone, Debug)]
pub struct SummaryRow {
    pub variant: String,
    pub distribution: String,
    pub env: String,
    pub model: String,
    pub mode: String,
    pub action: String,
    pub metric: &'static str,
    pub stats: stats::Summary,
}

pub const SUMMARY_HEADER: &str = "variant,distribution,env,model,mode,action,metric,n,mean,std,\
ci95_low,ci95_high,iqm,iqm_low,iqm_high";

type GroupKey = (String, String, String, String);

fn key(variant: &str, model: &str, mode: &str, action: &str) -> GroupKey {
    (variant.into(), model.into(), mode.into(), action.into())
}

/// `rows` by `key`, in key order, each group in row order.
fn group<T>(rows: &[T], key: impl Fn(&T) -> GroupKey) -> BTreeMap<GroupKey, Vec<&T>> {
    let mut groups: BTreeMap<GroupKey, Vec<&T>> = BTreeMap::new();
    for r in rows {
        groups.entry(key(r)).or_default().push(r);
    }
    groups
}

fn summary_rows(rows: &[RunRow]) -> Vec<SummaryRow> {
    let mut out = Vec::new();
    for ((variant, model, mode, action), g) in
        group(rows, |r| key(&r.variant, &r.model, &r.mode, &r.action))
    {
        for metric in METRICS {
            let x: Vec<f64> = g
                .iter()
                .map(|r| r.values.get(metric).copied().unwrap_or(f64::NAN))
                .collect();
            if x.iter().all(|v| v.is_nan()) {
                continue;
            }
            out.push(SummaryRow {
                variant: variant.clone(),
                distribution: g[0].distribution.clone(),
                env: g[0].env.clone(),
                model: model.clone(),
                mode: mode.clone(),
                action: action.clone(),
                metric,
                stats: stats::summarize(&x),
            });
        }
    }
    out
}

fn summary_csv(rows: &[SummaryRow]) -> String {
    let mut s = format!("{SUMMARY_HEADER}\n");
    for r in rows {
        let st = &r.stats;
        s += &format!(
            "{},{},{},{},{},{},{},{},{}\n",
            r.variant,
            r.distribution,
            r.env,
            r.model,
            r.mode,
            r.action,
            r.metric,
            st.n,
            [
                st.mean,
                st.std,
                st.ci95_low,
                st.ci95_high,
                st.iqm,
                st.iqm_low,
                st.iqm_high
            ]
            .map(cell)
            .join(",")
        );
    }
    s
}

fn fmt(x: f64) -> String {
    if x.is_nan() {
        "–".into()
    } else if x.abs() >= 100.0 {
        format!("{x:.1}")
    } else if x.abs() >= 1.0 {
        format!("{x:.2}")
    } else {
        format!("{x:.3}")
    }
}

fn summary_md(rows: &[SummaryRow]) -> String {
    let mut s = String::from(
        "Across seeds: mean ± std (sample), 95% CI of the mean (Student t, n − 1 dof), \
         IQM [stratified-bootstrap 95% CI]. Test episodes; `final` is the last model, `best` \
         the best on validation.\n",
    );
    for ((variant, model, mode, action), g) in
        group(rows, |r| key(&r.variant, &r.model, &r.mode, &r.action))
    {
        s += &format!(
            "\n### {variant} ({}, {}): {model} model, {mode} actions ({action})\n\n| metric | n | mean ± std | 95% CI | IQM [95% CI] |\n|---|---|---|---|---|\n",
            g[0].distribution, g[0].env
        );
        for r in g {
            let st = &r.stats;
            s += &format!(
                "| {} | {} | {} ± {} | [{}, {}] | {} [{}, {}] |\n",
                r.metric,
                st.n,
                fmt(st.mean),
                fmt(st.std),
                fmt(st.ci95_low),
                fmt(st.ci95_high),
                fmt(st.iqm),
                fmt(st.iqm_low),
                fmt(st.iqm_high)
            );
        }
    }
    s
}

/// What [`write_sweep`] wrote.
pub struct Written {
    pub markdown: String,
    pub runs: Vec<RunRow>,
    pub summary: Vec<SummaryRow>,
}

/// Writes episodes.csv, runs.csv, summary.csv and summary.md of the finished, scored runs
/// among `jobs` into `dir` (runs that failed or are unscored are left out).
pub fn write_sweep(dir: &Path, jobs: &[RunJob]) -> Result<Written> {
    let mut episodes = format!(
        "variant,distribution,env,seed,{}\n",
        super::TEST_EPISODES_HEADER
    );
    let mut runs = Vec::new();
    for job in jobs {
        if !job.dir.join("test_episodes.csv").exists() {
            continue;
        }
        runs.extend(run_rows(job, &mut episodes)?);
    }
    let summary = summary_rows(&runs);
    let markdown = summary_md(&summary);
    write_atomic(&dir.join("episodes.csv"), episodes.as_bytes())?;
    write_atomic(&dir.join("runs.csv"), runs_csv(&runs).as_bytes())?;
    write_atomic(&dir.join("summary.csv"), summary_csv(&summary).as_bytes())?;
    write_atomic(&dir.join("summary.md"), markdown.as_bytes())?;
    Ok(Written {
        markdown,
        runs,
        summary,
    })
}
