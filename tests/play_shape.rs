//! `crane-rl play` has one shape for both environments: one action-file reader, traces with
//! a step-0 row, --config/--set, refusals before anything is written.

mod common;
use std::process::Output;

use common::{crane_rl, stderr, stdout, tmp};

fn refused(o: &Output, expect: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains(expect), "wanted `{expect}` in: {err}");
    assert!(
        o.stdout.is_empty(),
        "printed before refusing: {}",
        stdout(o)
    );
}

#[test]
fn both_action_readers_apply_the_same_rules() {
    let dir = tmp("actions");
    for (env, width, good) in [("crane", 4, "0,0,0,0"), ("lunar", 2, "0,0")] {
        let semicolons = dir.join(format!("{env}-semicolons.csv"));
        std::fs::write(&semicolons, good.replace(',', ";") + "\n").unwrap();
        let o = crane_rl(&[
            "play",
            "--env",
            env,
            "--actions",
            semicolons.to_str().unwrap(),
        ]);
        refused(&o, &format!("row 1: expected {width} values"));
        let nan = dir.join(format!("{env}-nan.csv"));
        std::fs::write(&nan, format!("{good}\n{}\n", good.replacen('0', "NaN", 1))).unwrap();
        let o = crane_rl(&["play", "--env", env, "--actions", nan.to_str().unwrap()]);
        refused(&o, "row 2, column 1: NaN is not a finite number");
        let header = dir.join(format!("{env}-header.csv"));
        let names = if env == "crane" {
            "slew,luff,telescope,hoist"
        } else {
            "main,lateral"
        };
        std::fs::write(&header, format!("{names}\n{good}\n{good}\n")).unwrap();
        let o = crane_rl(&[
            "play",
            "--env",
            env,
            "--episodes",
            "1",
            "--format",
            "csv",
            "--actions",
            header.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{env}: {}", stderr(&o));
        let row = stdout(&o).lines().nth(1).unwrap().to_string();
        let steps = if env == "crane" {
            row.split(',').nth(3)
        } else {
            row.split(',').nth(2)
        };
        assert_eq!(
            steps,
            Some("2"),
            "{env}: the header is skipped, two rows replayed: {row}"
        );
    }
}

#[test]
fn policy_together_with_actions_is_refused() {
    let dir = tmp("both");
    let a = dir.join("a.csv");
    std::fs::write(&a, "0,0\n").unwrap();
    let o = crane_rl(&[
        "play",
        "--env",
        "lunar",
        "--policy",
        "heuristic",
        "--actions",
        a.to_str().unwrap(),
    ]);
    refused(&o, "--actions");
}

#[test]
fn a_nan_start_or_goal_is_not_a_number() {
    let o = crane_rl(&["play", "--env", "crane", "--start", "nan,0.5,1,1"]);
    refused(&o, "q0 is not a number");
    let o = crane_rl(&["play", "--env", "crane", "--goal", "0,nan,0.5"]);
    refused(&o, "y is not a number");
}

#[test]
fn both_traces_start_with_the_reset_state() {
    let dir = tmp("trace");
    for (env, policy) in [("crane", "scripted"), ("lunar", "heuristic")] {
        let trace = dir.join(format!("{env}.csv"));
        let o = crane_rl(&[
            "play",
            "--env",
            env,
            "--policy",
            policy,
            "--episodes",
            "1",
            "--format",
            "csv",
            "--trace",
            trace.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let steps: usize = stdout(&o)
            .lines()
            .nth(1)
            .unwrap()
            .split(',')
            .nth(if env == "crane" { 3 } else { 2 })
            .unwrap()
            .parse()
            .unwrap();
        let t = std::fs::read_to_string(&trace).unwrap();
        let rows: Vec<&str> = t.lines().skip(1).collect();
        assert_eq!(rows.len(), steps + 1, "{env}: step 0 and every step");
        assert!(rows[0].starts_with("0,"), "{env}: {}", rows[0]);
        assert!(rows[steps].starts_with(&format!("{steps},")));
    }
}

#[test]
fn lunar_writes_nothing_when_a_later_check_fails() {
    let dir = tmp("lunar-late");
    let trace = dir.join("trace.csv");
    // The trace path is fine, the config is not: no header, no trace.
    let o = crane_rl(&[
        "play",
        "--env",
        "lunar",
        "--trace",
        trace.to_str().unwrap(),
        "--set",
        "env.gravity=1",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(o.stdout.is_empty());
    assert!(!trace.exists());
    let o = crane_rl(&[
        "play",
        "--env",
        "lunar",
        "--trace",
        dir.join("missing").join("t.csv").to_str().unwrap(),
    ]);
    refused(&o, "no folder");
}

#[test]
fn set_and_config_change_the_environment_that_is_played() {
    let dir = tmp("config");
    let calm = crane_rl(&[
        "play",
        "--env",
        "lunar",
        "--policy",
        "heuristic",
        "--episodes",
        "2",
        "--format",
        "csv",
    ]);
    let windy = crane_rl(&[
        "play",
        "--env",
        "lunar",
        "--policy",
        "heuristic",
        "--episodes",
        "2",
        "--format",
        "csv",
        "--set",
        "env.enable_wind=true",
        "--set",
        "env.wind_power=20",
    ]);
    assert!(windy.status.success(), "{}", stderr(&windy));
    assert_ne!(stdout(&calm), stdout(&windy), "wind changes the episodes");
    let cfg = dir.join("windy.toml");
    std::fs::write(
        &cfg,
        "[env]\nid = \"lunar\"\nenable_wind = true\nwind_power = 20.0\n",
    )
    .unwrap();
    let from_file = crane_rl(&[
        "play",
        "--config",
        cfg.to_str().unwrap(),
        "--policy",
        "heuristic",
        "--episodes",
        "2",
        "--format",
        "csv",
    ]);
    assert!(from_file.status.success(), "{}", stderr(&from_file));
    assert_eq!(
        stdout(&from_file),
        stdout(&windy),
        "--config and --set give the same env"
    );
    let o = crane_rl(&["play", "--env", "crane", "--config", cfg.to_str().unwrap()]);
    refused(&o, "--env crane");
    let o = crane_rl(&["play", "--env", "crane", "--set", "env.no_such_key=1"]);
    refused(&o, "no_such_key");
    // A key outside [env] would be dropped unseen: refused, naming what to use.
    let o = crane_rl(&["play", "--env", "crane", "--set", "ppo.gamma=0.9"]);
    refused(&o, "play changes the [env] table only");
    let sway = crane_rl(&[
        "play",
        "--env",
        "crane",
        "--policy",
        "scripted",
        "--episodes",
        "1",
        "--set",
        "env.sway=true",
        "--format",
        "csv",
    ]);
    assert!(sway.status.success(), "{}", stderr(&sway));
}
