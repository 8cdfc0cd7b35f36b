//! A tiny synthetic sweep in the layout `crane-rl eval` writes (no training: plausible numbers
//! drawn from a seeded [`Rng`]), for the report's tests: test support, not part of the
//! library. The end-to-end tests reach it as `common::fixture`; the report's unit tests
//! include this file too (`src/report/mod.rs`), where `crane_rl` names the crate itself.
//!
//! runs.csv is derived from episodes.csv and eval.csv as the layout defines it, and
//! summary.csv from runs.csv with [`stats::summarize`], so a report on the fixture can be
//! checked against both.

use std::fmt::Write as _;
use std::path::Path;

use crane_rl::error::{Error, Result};
use crane_rl::eval::stats;
use crane_rl::rng::Rng;

use crane_rl::report::data::RUN_METRICS;

/// What to generate.
pub struct Spec<'a> {
    /// `lunar` or `crane`.
    pub env: &'a str,
    /// Family of the `base` variant.
    pub base: &'a str,
    /// Family of the `swap-<family>` variant, if any.
    pub swap: Option<&'a str>,
    pub seeds: &'a [u64],
    /// Test episodes per (seed, model, mode).
    pub episodes: usize,
    /// Seed of the generator.
    pub seed: u64,
}

const EPISODES_HEADER: &str = "variant,distribution,env,seed,model,mode,episode,episode_seed,\
return,length,success,collision,wall_s";
const EVAL_HEADER: &str = "timesteps,update,episodes,return_mean,return_std,length_mean,\
success_rate,collision_rate,success_length_mean,final,wall_s";
const PROGRESS_HEADER: &str = "update,timesteps,episodes,ep_return_mean,ep_length_mean,\
ep_success_rate,policy_loss,value_loss,entropy,approx_kl,clip_fraction,explained_variance,\
grad_norm,grad_var,epochs_done,actor_lr,critic_lr,steps_per_s,rollout_s,env_s,update_s,wall_s";

fn put(path: &Path, text: &str) -> Result<()> {
    if let Some(p) = path.parent() {
        std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))?;
    }
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

fn num(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        format!("{x}")
    }
}

/// One test episode: (return, length, success, collision).
fn episode(rng: &mut Rng, crane: bool, skill: f64, stochastic: bool) -> (f64, f64, f64, f64) {
    let noise = if stochastic { 1.5 } else { 1.0 };
    if crane {
        let success = f64::from(rng.uniform() < skill);
        let collision = f64::from(success == 0.0 && rng.uniform() < 0.3);
        let length = if success == 1.0 {
            (300.0 + 80.0 * noise * rng.normal())
                .clamp(100.0, 999.0)
                .round()
        } else {
            1000.0
        };
        (
            40.0 * success - 5.0 * collision + rng.normal(),
            length,
            success,
            collision,
        )
    } else {
        let ret = 120.0 + 130.0 * skill + 25.0 * noise * rng.normal();
        let length = (250.0 + 60.0 * rng.normal().abs() * noise).round();
        let landed = f64::from(ret > 200.0);
        (ret, length, landed, f64::from(ret < 0.0))
    }
}

/// A drawn test episode: ((return, length, success, collision), wall seconds).
type Drawn = ((f64, f64, f64, f64), f64);

/// (variant, distribution, model, mode).
type CondKey = (String, String, String, String);

/// Writes the sweep into `dir` (created; files in it replaced).
pub fn write_sweep(dir: &Path, spec: &Spec) -> Result<()> {
    let crane = spec.env == "crane";
    let dt = if crane { 0.05 } else { 0.02 };
    let mut rng = Rng::seed_from(spec.seed);
    let mut variants = vec![("base".to_string(), spec.base)];
    if let Some(s) = spec.swap {
        variants.push((format!("swap-{s}"), s));
    }
    let seeds_text: Vec<String> = spec.seeds.iter().map(|s| s.to_string()).collect();
    let mut meta = format!(
        "config = \"\"\"\n[env]\nid = \"{}\"\n\n[policy]\ndistribution = \"{}\"\n\"\"\"\nseeds = [{}]\nepisodes = {}\n",
        spec.env,
        spec.base,
        seeds_text.join(", "),
        spec.episodes
    );
    if let Some(s) = spec.swap {
        let _ = writeln!(meta, "swap = \"{s}\"");
    }
    put(&dir.join("sweep.toml"), &meta)?;
    let mut episodes = format!("{EPISODES_HEADER}\n");
    let mut runs = format!(
        "variant,distribution,env,seed,model,mode,{}\n",
        RUN_METRICS.join(",")
    );
    // (variant, distribution, model, mode) -> per-seed metric rows, for summary.csv.
    let mut per_cond: Vec<(CondKey, Vec<Vec<f64>>)> = Vec::new();
    for (vi, (variant, dist)) in variants.iter().enumerate() {
        for &seed in spec.seeds {
            let skill = (0.55 + 0.3 * rng.uniform() - 0.15 * vi as f64).clamp(0.0, 1.0);
            // A crane seed that never succeeds: its completion time is empty.
            let skill = if crane && seed == spec.seeds[0] && vi == 1 {
                0.0
            } else {
                skill
            };
            let (auc, approx_kl, grad_var) = write_run(
                &dir.join(variant).join(format!("seed{seed}")),
                crane,
                skill,
                &mut rng,
            )?;
            for model in ["final", "best"] {
                for mode in ["deterministic", "stochastic"] {
                    let mut eps = Vec::new();
                    for j in 0..spec.episodes {
                        let e = episode(&mut rng, crane, skill, mode == "stochastic");
                        let wall = 0.001 * e.1 * (1.0 + 0.1 * rng.uniform());
                        let _ = writeln!(
                            episodes,
                            "{variant},{dist},{},{seed},{model},{mode},{j},{},{},{},{},{},{}",
                            spec.env,
                            3_000_000_000u64 + j as u64,
                            num(e.0),
                            e.1,
                            e.2,
                            e.3,
                            num(wall)
                        );
                        eps.push((e, wall));
                    }
                    let col =
                        |f: &dyn Fn(&Drawn) -> f64| -> Vec<f64> { eps.iter().map(f).collect() };
                    let returns = col(&|e| e.0 .0);
                    let ok: Vec<f64> = eps
                        .iter()
                        .filter(|e| e.0 .2 == 1.0)
                        .map(|e| e.0 .1)
                        .collect();
                    let completion = stats::mean(&ok);
                    let n = returns.len() as f64;
                    let pop_std = (returns
                        .iter()
                        .map(|r| (r - stats::mean(&returns)).powi(2))
                        .sum::<f64>()
                        / n)
                        .sqrt();
                    let metrics = [
                        n,
                        stats::mean(&returns),
                        pop_std,
                        stats::mean(&col(&|e| e.0 .2)),
                        stats::mean(&col(&|e| e.0 .3)),
                        completion,
                        completion * dt,
                        stats::mean(&col(&|e| e.0 .1)),
                        auc,
                        approx_kl.0,
                        approx_kl.1,
                        grad_var,
                        600.0 + 100.0 * rng.uniform(),
                        stats::mean(&col(&|e| e.1)),
                    ];
                    let _ = writeln!(
                        runs,
                        "{variant},{dist},{},{seed},{model},{mode},{}",
                        spec.env,
                        metrics
                            .iter()
                            .map(|m| num(*m))
                            .collect::<Vec<_>>()
                            .join(",")
                    );
                    let key = (
                        variant.clone(),
                        dist.to_string(),
                        model.to_string(),
                        mode.to_string(),
                    );
                    match per_cond.iter_mut().find(|(k, _)| *k == key) {
                        Some((_, v)) => v.push(metrics.to_vec()),
                        None => per_cond.push((key, vec![metrics.to_vec()])),
                    }
                }
            }
        }
    }
    put(&dir.join("episodes.csv"), &episodes)?;
    put(&dir.join("runs.csv"), &runs)?;
    let mut summary = String::from(
        "variant,distribution,env,model,mode,metric,n,mean,std,ci95_low,ci95_high,iqm,iqm_low,iqm_high\n",
    );
    for ((variant, dist, model, mode), rows) in &per_cond {
        for (m, name) in RUN_METRICS.iter().enumerate() {
            let v: Vec<f64> = rows.iter().map(|r| r[m]).collect();
            let s = stats::summarize(&v);
            let _ = writeln!(
                summary,
                "{variant},{dist},{},{model},{mode},{name},{},{},{},{},{},{},{},{}",
                spec.env,
                s.n,
                num(s.mean),
                num(s.std),
                num(s.ci95_low),
                num(s.ci95_high),
                num(s.iqm),
                num(s.iqm_low),
                num(s.iqm_high)
            );
        }
    }
    put(&dir.join("summary.csv"), &summary)
}

/// A run's test_actions.csv: 40 bins on [-1, 1] per model, mode and action component, with
/// counts peaked where a skilled policy would act.
fn test_actions(crane: bool, rng: &mut Rng) -> String {
    let mut t = String::from("model,mode,action,dim,bin,low,high,count\n");
    let dims = if crane { 4 } else { 2 };
    for model in ["final", "best"] {
        for (mode, action) in [("deterministic", "mean"), ("stochastic", "sample")] {
            for dim in 0..dims {
                let centre = rng.uniform_range(-0.8, 0.8);
                for bin in 0..40 {
                    let (lo, hi) = (-1.0 + 0.05 * bin as f64, -0.95 + 0.05 * bin as f64);
                    let z = (0.5 * (lo + hi) - centre) / 0.3;
                    let count = (200.0 * (-0.5 * z * z).exp() * rng.uniform()).floor();
                    let _ = writeln!(t, "{model},{mode},{action},{dim},{bin},{lo},{hi},{count}");
                }
            }
        }
    }
    t
}

/// One run folder's eval.csv, progress.csv and test_actions.csv; returns (auc, (kl mean, kl max), grad_var mean).
fn write_run(dir: &Path, crane: bool, skill: f64, rng: &mut Rng) -> Result<(f64, (f64, f64), f64)> {
    let mut eval = format!("{EVAL_HEADER}\n");
    let mut scores = Vec::new();
    let evals = 6;
    for k in 0..=evals {
        let t = k as f64 / evals as f64;
        let steps = k * 20_000;
        let (ret, succ) = if crane {
            let s = (skill * t + 0.05 * rng.normal()).clamp(0.0, 1.0);
            (40.0 * s, s)
        } else {
            (
                -150.0 + (270.0 + 130.0 * skill) * t.sqrt() + 15.0 * rng.normal(),
                f64::NAN,
            )
        };
        if k > 0 {
            scores.push(if crane { succ } else { ret });
        }
        let _ = writeln!(
            eval,
            "{steps},{},10,{},{},300,{},0,,0,{}",
            k * 2,
            num(ret),
            num(10.0 + rng.uniform()),
            num(succ),
            num(k as f64 * 3.0)
        );
    }
    let _ = writeln!(
        eval,
        "{},{},25,{},5,300,{},0,,1,30",
        evals * 20_000,
        evals * 2,
        num(scores[scores.len() - 1]),
        num(if crane { skill } else { f64::NAN })
    );
    let mut progress = format!("{PROGRESS_HEADER}\n");
    let (mut kls, mut gvs) = (Vec::new(), Vec::new());
    for u in 1..=12 {
        let kl = 0.02 * (-(u as f64) / 8.0).exp() + 0.002 * rng.uniform();
        let gv = 0.5 * (-(u as f64) / 5.0).exp() * (1.0 + 0.2 * rng.uniform());
        kls.push(kl);
        gvs.push(gv);
        let _ = writeln!(
            progress,
            "{u},{},{},0,0,0,0,0,0,{},0.1,0.5,0.4,{},4,0.0003,0.0003,1000,1,0.5,0.5,{}",
            u * 10_000,
            u * 16,
            num(kl),
            num(gv),
            u
        );
    }
    put(&dir.join("eval.csv"), &eval)?;
    put(&dir.join("progress.csv"), &progress)?;
    put(&dir.join("test_actions.csv"), &test_actions(crane, rng))?;
    let kl_max = kls.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Ok((
        stats::mean(&scores),
        (stats::mean(&kls), kl_max),
        stats::mean(&gvs),
    ))
}
