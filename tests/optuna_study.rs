//! The study file against Python's optuna: optuna loads a study crane-rl wrote (same trials,
//! states, parameters, values and intermediate values), and crane-rl reads a study optuna
//! wrote. Needs CRANE_RL_OPTUNA_PYTHON, an interpreter with optuna installed; skipped with a
//! notice otherwise.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::tmp;

use crane_rl::store::db::Location;
use crane_rl::store::{Ask, Direction, Storage, StoredParam, TrialState};
use crane_rl::tune::space::{distribution_json, Distribution};
use serde_json::{json, Value};

fn python() -> Option<String> {
    match std::env::var("CRANE_RL_OPTUNA_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            eprintln!(
                "skipped: set CRANE_RL_OPTUNA_PYTHON to a Python with optuna to run the interop test"
            );
            None
        }
    }
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/optuna/check_study.py")
}

fn space() -> Vec<(&'static str, Distribution)> {
    vec![
        (
            "ppo.actor_lr",
            Distribution::Float {
                low: 1e-5,
                high: 1e-2,
                log: true,
                step: None,
            },
        ),
        (
            "ppo.n_epochs",
            Distribution::Int {
                low: 5,
                high: 20,
                log: false,
                step: 5,
            },
        ),
        (
            "policy.actor_hidden",
            Distribution::Categorical {
                choices: vec![
                    toml::Value::Array(vec![64.into(), 64.into()]),
                    toml::Value::Array(vec![128.into(), 128.into()]),
                ],
            },
        ),
        (
            "policy.distribution",
            Distribution::Categorical {
                choices: vec!["gaussian".into(), "kumaraswamy".into()],
            },
        ),
    ]
}

/// A trial to write: internal values, final state, value, intermediate values.
type Planned = (Vec<f64>, TrialState, Option<f64>, Vec<(u64, f64)>);

#[test]
fn optuna_loads_a_study_crane_rl_wrote() {
    let Some(py) = python() else { return };
    let dir = tmp("optuna-read");
    let db = dir.join("study.db");
    let mut s = Storage::open(&Location::Sqlite(db.clone())).unwrap();
    let id = s.study("interop", Direction::Maximize).unwrap();
    let sp = space();
    // (internal values, final state, value, intermediate values)
    let plan: Vec<Planned> = vec![
        (
            vec![3e-4, 10.0, 1.0, 0.0],
            TrialState::Complete,
            Some(120.5),
            vec![(1, 10.0), (2, 80.25)],
        ),
        (
            vec![1e-5, 20.0, 0.0, 1.0],
            TrialState::Pruned,
            Some(-40.0),
            vec![(1, -50.0), (2, -40.0)],
        ),
        (
            vec![1e-2, 5.0, 0.0, 0.0],
            TrialState::Fail,
            None,
            vec![(1, f64::NAN)],
        ),
        (
            vec![2e-3, 15.0, 1.0, 1.0],
            TrialState::Complete,
            Some(200.0),
            vec![(1, f64::INFINITY)],
        ),
        (vec![5e-4, 5.0, 1.0, 0.0], TrialState::Running, None, vec![]),
    ];
    let mut expected = Vec::new();
    for (values, state, value, inter) in &plan {
        let params: Vec<(String, StoredParam)> = sp
            .iter()
            .zip(values)
            .map(|((k, d), &x)| {
                (
                    k.to_string(),
                    StoredParam {
                        internal: x,
                        distribution_json: distribution_json(d),
                    },
                )
            })
            .collect();
        let Ask::Run(c) = s.ask(id, 100, |_, _| Ok(params.clone())).unwrap() else {
            panic!("no trial")
        };
        for (step, v) in inter {
            s.report(c.trial_id, *step, *v).unwrap();
        }
        if *state != TrialState::Running {
            let reason = (*state == TrialState::Fail).then_some("diverged");
            assert!(s.finish(c.trial_id, *state, *value, reason).unwrap());
        }
        let ext: serde_json::Map<String, Value> = sp
            .iter()
            .zip(values)
            .map(|((k, d), &x)| (k.to_string(), d.json_value(x)))
            .collect();
        // Arrays are stored as their TOML text (Optuna's choices must be scalars).
        let mut ext = ext;
        ext["policy.actor_hidden"] = json!(if values[2] == 0.0 {
            "[64, 64]"
        } else {
            "[128, 128]"
        });
        let inter: serde_json::Map<String, Value> = inter
            .iter()
            .map(|(k, v)| {
                (
                    k.to_string(),
                    if v.is_finite() {
                        json!(v)
                    } else {
                        json!(v.to_string())
                    },
                )
            })
            .collect();
        expected.push(json!({
            "number": c.number, "state": state.name(), "params": ext, "value": value,
            "intermediate": inter,
        }));
    }
    let n = s
        .enqueue(
            id,
            &serde_json::Map::from_iter([("ppo.actor_lr".to_string(), json!(1e-3))]),
        )
        .unwrap();
    expected.push(
        json!({"number": n, "state": "WAITING", "params": {}, "value": null, "intermediate": {}}),
    );
    // JSON cannot hold NaN or inf: the script compares those as Python floats.
    let text = serde_json::to_string(&json!({
        "study": "interop", "direction": "MAXIMIZE", "best": 3, "trials": expected,
    }))
    .unwrap()
    .replace("\"NaN\"", "NaN")
    .replace("\"inf\"", "Infinity");
    std::fs::write(dir.join("expected.json"), text).unwrap();
    let out = Command::new(&py)
        .arg(script())
        .arg("read")
        .arg(&db)
        .arg(dir.join("expected.json"))
        .output()
        .unwrap();
    let msg = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{msg}");
    eprintln!("{msg}");
}

#[test]
fn crane_rl_reads_a_study_optuna_wrote() {
    let Some(py) = python() else { return };
    let dir = tmp("optuna-write");
    let db = dir.join("study.db");
    let out = Command::new(&py)
        .arg(script())
        .arg("write")
        .arg(&db)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let want: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    let mut s = Storage::open(&Location::Sqlite(db.clone())).unwrap();
    let id = s.study("from-optuna", Direction::Maximize).unwrap();
    assert!(s.study("from-optuna", Direction::Minimize).is_err());
    let got = s.trials(id).unwrap();
    assert_eq!(got.len(), want.len());
    let lr = Distribution::Float {
        low: 1e-5,
        high: 1e-2,
        log: true,
        step: None,
    };
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(g.number, w["number"].as_u64().unwrap());
        assert_eq!(g.state.name(), w["state"].as_str().unwrap());
        assert_eq!(g.value, w["value"].as_f64());
        for (k, v) in w["intermediate"].as_object().unwrap() {
            assert_eq!(
                g.intermediate[&k.parse::<u64>().unwrap()],
                v.as_f64().unwrap()
            );
        }
        if let Some(x) = w["params"].get("ppo.actor_lr") {
            let p = &g.params["ppo.actor_lr"];
            assert_eq!(p.internal, x.as_f64().unwrap());
            // Optuna's distribution JSON means the same distribution as ours.
            assert!(crane_rl::store::optuna_json::same_distribution(
                &p.distribution_json,
                &distribution_json(&lr)
            ));
        }
    }
    assert_eq!(got.last().unwrap().state, TrialState::Waiting);
    assert_eq!(
        got.last().unwrap().system_attrs["fixed_params"],
        json!({"ppo.actor_lr": 0.001})
    );
    // A study Optuna started can be continued by crane-rl: the next trial is the enqueued one.
    let Ask::Run(c) = s.ask(id, 10, |_, _| Ok(vec![])).unwrap() else {
        panic!()
    };
    assert_eq!(c.number, want.len() as u64 - 1);
}
