//! What a study holds, as crane-rl reads and writes it: a study's direction, trial states,
//! trials with their parameters and attributes, and what asking for a trial gives.

use std::collections::BTreeMap;

use serde_json::Value;

/// Whether a study maximises or minimises its objective.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    Minimize,
    Maximize,
}

impl Direction {
    /// Optuna's enum name, as stored in `study_directions`.
    pub fn optuna_name(self) -> &'static str {
        match self {
            Direction::Minimize => "MINIMIZE",
            Direction::Maximize => "MAXIMIZE",
        }
    }

    /// True when `a` is strictly better than `b`.
    pub fn better(self, a: f64, b: f64) -> bool {
        match self {
            Direction::Minimize => a < b,
            Direction::Maximize => a > b,
        }
    }
}

/// Optuna's TrialState names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrialState {
    Running,
    Complete,
    Pruned,
    Fail,
    Waiting,
}

impl TrialState {
    pub fn name(self) -> &'static str {
        match self {
            TrialState::Running => "RUNNING",
            TrialState::Complete => "COMPLETE",
            TrialState::Pruned => "PRUNED",
            TrialState::Fail => "FAIL",
            TrialState::Waiting => "WAITING",
        }
    }

    pub(super) fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "RUNNING" => TrialState::Running,
            "COMPLETE" => TrialState::Complete,
            "PRUNED" => TrialState::Pruned,
            "FAIL" => TrialState::Fail,
            "WAITING" => TrialState::Waiting,
            _ => return None,
        })
    }

    /// Finished trials count towards the study's budget (Optuna's MaxTrialsCallback).
    pub fn is_finished_ok(self) -> bool {
        matches!(self, TrialState::Complete | TrialState::Pruned)
    }
}

/// One stored parameter: its internal value and its distribution as Optuna's JSON.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredParam {
    pub internal: f64,
    pub distribution_json: String,
}

/// A trial as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialRecord {
    pub trial_id: i64,
    pub number: u64,
    pub state: TrialState,
    pub value: Option<f64>,
    pub params: BTreeMap<String, StoredParam>,
    pub intermediate: BTreeMap<u64, f64>,
    pub user_attrs: BTreeMap<String, Value>,
    pub system_attrs: BTreeMap<String, Value>,
    pub datetime_start: Option<String>,
    pub datetime_complete: Option<String>,
}

/// A trial a worker now runs.
#[derive(Clone, Debug, PartialEq)]
pub struct Claimed {
    pub trial_id: i64,
    pub number: u64,
}

/// What [`Storage::ask`] found.
#[derive(Clone, Debug, PartialEq)]
pub enum Ask {
    /// A trial to run, with its parameters set.
    Run(Claimed),
    /// The budget is reached by finished plus running trials: wait for the running ones.
    Wait,
    /// The study holds the requested number of finished trials.
    Done,
}
