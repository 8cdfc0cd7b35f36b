//! Rendered test episodes: for each family and variant (the base runs of a distribution, or a
//! swap), the group with the best mean headline score (final model, deterministic actions),
//! and in it the seed with the best score and the seed at the median, each replaying its first
//! test episode as an animated GIF, so a report shows how each distribution drives the task.
//! One group per family and variant keeps a protocol's report (three ranks per family) small
//! enough for git.
//!
//! The episode is played again from the run's `model.safetensors` on test seed 2·10⁹ (the
//! first test episode `eval` scored), acting with the config's deterministic action, and drawn
//! with [`crate::render`]: the same pictures `play --render` makes.

use std::path::Path;

use super::data::Cond;
use super::{EnvReport, Group, Output};
use crate::config::EnvConfig;
use crate::env::crane::Crane;
use crate::env::lunar::LunarLander;
use crate::env::{Env, ResetOptions};
use crate::error::{Error, Result};
use crate::eval::SeedSet;
use crate::render::episode::{self, Played, Recorder};
use crate::render::{self, Format, Recording};
use crate::run::TrainedPolicy;

/// One rendered episode of the report.
pub struct Shown {
    /// The GIF, relative to the report folder.
    pub path: String,
    pub caption: String,
}

/// What the environment section shows: the episodes, and why any are missing.
#[derive(Default)]
pub struct EpisodeSection {
    pub shown: Vec<Shown>,
    pub missing: Vec<String>,
}

/// The seeds shown for a group: (which, seed, its score), best first; one entry when the
/// best and the median seed coincide.
pub fn chosen_seeds(g: &Group, metric: &str) -> Vec<(&'static str, u64, f64)> {
    let cond = Cond {
        model: "final".into(),
        mode: "deterministic".into(),
    };
    let mut scored: Vec<(f64, u64)> = g
        .runs(&cond)
        .iter()
        .map(|r| (r.metric(metric), r.seed))
        .filter(|(s, _)| s.is_finite())
        .collect();
    if scored.is_empty() {
        return Vec::new();
    }
    // Ascending score, ties by seed; best = the highest score, lowest seed among equals.
    scored.sort_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
    let (best_score, best) = scored[scored.len() - 1];
    let (median_score, median) = scored[(scored.len() - 1) / 2];
    let mut out = vec![("best", best, best_score)];
    if median != best {
        out.push(("median", median, median_score));
    }
    out
}

/// The groups whose episodes are shown, with their index in `groups`: for each (distribution,
/// variant), the one with the highest mean `metric` over its seeds (final model, deterministic
/// actions; the first in order among equals), in the order of `groups`.
pub fn shown_groups<'g, 'a>(groups: &'g [Group<'a>], metric: &str) -> Vec<(usize, &'g Group<'a>)> {
    let cond = Cond {
        model: "final".into(),
        mode: "deterministic".into(),
    };
    let mean = |g: &Group| {
        let v: Vec<f64> = g.runs(&cond).iter().map(|r| r.metric(metric)).collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        if m.is_finite() {
            m
        } else {
            f64::NEG_INFINITY
        }
    };
    let scores: Vec<f64> = groups.iter().map(mean).collect();
    let best_of_kind = |i: usize| {
        let g = &groups[i];
        groups.iter().enumerate().all(|(j, h)| {
            h.distribution != g.distribution
                || h.variant != g.variant
                || scores[j] < scores[i]
                || (scores[j] == scores[i] && j >= i)
        })
    };
    (0..groups.len())
        .filter(|&i| best_of_kind(i))
        .map(|i| (i, &groups[i]))
        .collect()
}

/// Plays test episode 0 of the model at `path` with a recording.
fn record(path: &Path) -> Result<(Recording, String)> {
    let policy = TrainedPolicy::load(path)?;
    let seed = SeedSet::Test.seed(0);
    let act = |obs: &[f32], _step: usize| policy.act(obs).map(Some);
    let opts = ResetOptions::default();
    let (rec, outcome) = match &policy.config.env {
        EnvConfig::Crane(c) => {
            let mut env = Crane::new(c.clone())?;
            let p = episode::play(&mut env, seed, &opts, act, true)?;
            let o = outcome(&p);
            (p.recording.map(Recording::Crane), o)
        }
        EnvConfig::Lunar(c) => {
            let mut env = LunarLander::new(c.clone())?;
            let p = episode::play(&mut env, seed, &opts, act, true)?;
            let o = outcome(&p);
            (p.recording.map(Recording::Lunar), o)
        }
    };
    let rec = rec.ok_or_else(|| Error::Runtime(format!("{}: nothing recorded", path.display())))?;
    let how = format!(
        "{outcome}; actions: the {} of the policy",
        policy.config.policy.deterministic.name()
    );
    Ok((rec, how))
}

/// "N steps, return R, and the episode's end events".
fn outcome<E: Env, R: Recorder<E>>(p: &Played<R>) -> String {
    let ends: Vec<&str> = p
        .last
        .as_ref()
        .map(|s| s.info.events.iter().map(String::as_str).collect())
        .unwrap_or_default();
    let end = if ends.is_empty() {
        String::new()
    } else {
        format!(", ending with {}", ends.join(", "))
    };
    format!("{} steps, return {:.1}{end}", p.steps, p.ret)
}

/// The GIFs of one environment's groups (every `every`-th step drawn), under `episodes/`.
pub fn env_episodes(env: &EnvReport, every: usize) -> Result<(Vec<Output>, EpisodeSection)> {
    let metric = super::plots::test_metric(&env.env).0;
    let mut out = Vec::new();
    let mut section = EpisodeSection::default();
    for (gi, g) in shown_groups(&env.groups, metric) {
        for (which, seed, score) in chosen_seeds(g, metric) {
            let model = g
                .sweep
                .dir
                .join(&g.variant)
                .join(format!("seed{seed}"))
                .join("model.safetensors");
            if !model.is_file() {
                section
                    .missing
                    .push(format!("{} seed {seed}: no {}", g.label(), model.display()));
                continue;
            }
            let (rec, how) = record(&model)?;
            let bytes = render::render_episode(&rec, Format::Gif, every)
                .map_err(|e| Error::Runtime(format!("{}: {e}", model.display())))?;
            let path = format!(
                "episodes/{}-{gi}-{}-{}-seed{seed}.gif",
                env.env, g.distribution, g.variant
            );
            out.push(Output {
                path: path.clone().into(),
                bytes,
            });
            section.shown.push(Shown {
                path,
                caption: format!(
                    "{}, {which} seed ({seed}, {metric} {score:.3}), final model, first test \
                     episode: {how}.",
                    g.label()
                ),
            });
        }
    }
    Ok((out, section))
}
