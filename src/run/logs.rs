//! The run's logs: progress.csv (one row per update) and eval.csv (one row per evaluation),
//! their columns, and the moving window of finished training episodes the `ep_*` columns
//! average over.

use std::collections::VecDeque;

use super::files::cell;
use crate::ppo::UpdateStats;

pub const PROGRESS_HEADER: &[&str] = &[
    "update",
    "timesteps",
    "episodes",
    "ep_return_mean",
    "ep_length_mean",
    "ep_success_rate",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_fraction",
    "explained_variance",
    "grad_norm",
    "grad_var",
    "epochs_done",
    "actor_lr",
    "critic_lr",
    "steps_per_s",
    "rollout_s",
    "env_s",
    "update_s",
    "wall_s",
];

pub const EVAL_HEADER: &[&str] = &[
    "timesteps",
    "update",
    "episodes",
    "return_mean",
    "return_std",
    "length_mean",
    "success_rate",
    "collision_rate",
    "success_length_mean",
    "final",
    "wall_s",
];

/// How many finished training episodes the `ep_*` columns average over (SB3: 100).
const WINDOW: usize = 100;

/// One update, as logged.
#[derive(Clone, Debug)]
pub struct ProgressRow {
    pub update: u64,
    pub timesteps: u64,
    pub total_timesteps: u64,
    pub episodes: u64,
    pub ep_return_mean: f64,
    pub ep_length_mean: f64,
    pub ep_success_rate: f64,
    pub stats: UpdateStats,
    pub lrs: (f64, f64),
    pub steps_per_s: f64,
    pub rollout_s: f64,
    pub env_s: f64,
    pub update_s: f64,
    pub wall_s: f64,
}

impl ProgressRow {
    /// The row's progress.csv cells, in [`PROGRESS_HEADER`] order.
    pub fn cells(&self) -> Vec<String> {
        let s = &self.stats;
        vec![
            self.update.to_string(),
            self.timesteps.to_string(),
            self.episodes.to_string(),
            cell(self.ep_return_mean),
            cell(self.ep_length_mean),
            cell(self.ep_success_rate),
            cell(s.policy_loss),
            cell(s.value_loss),
            cell(s.entropy),
            cell(s.approx_kl),
            cell(s.clip_fraction),
            cell(s.explained_variance),
            cell(s.grad_norm),
            cell(s.grad_var),
            s.epochs_done.to_string(),
            cell(self.lrs.0),
            cell(self.lrs.1),
            format!("{:.1}", self.steps_per_s),
            format!("{:.4}", self.rollout_s),
            format!("{:.4}", self.env_s),
            format!("{:.4}", self.update_s),
            format!("{:.3}", self.wall_s),
        ]
    }
}

#[derive(Clone, Debug, Default)]
pub(super) struct Window {
    pub(super) returns: VecDeque<f64>,
    pub(super) lengths: VecDeque<f64>,
    pub(super) success: VecDeque<f64>,
}

impl Window {
    pub(super) fn push(&mut self, r: f64, l: f64, s: f64) {
        for (q, v) in [
            (&mut self.returns, r),
            (&mut self.lengths, l),
            (&mut self.success, s),
        ] {
            q.push_back(v);
            if q.len() > WINDOW {
                q.pop_front();
            }
        }
    }

    pub(super) fn mean(q: &VecDeque<f64>) -> f64 {
        if q.is_empty() {
            f64::NAN
        } else {
            q.iter().sum::<f64>() / q.len() as f64
        }
    }
}
