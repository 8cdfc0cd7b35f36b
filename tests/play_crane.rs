//! `crane-rl play --env crane` end to end: CSV output, pinned episodes, action replay, traces
//! and the errors for bad action files.

mod common;
use common::{crane_rl, stderr, stdout, tmp};

#[test]
fn crane_csv_has_header_and_one_row_per_episode() {
    let o = crane_rl(&[
        "play",
        "--env",
        "crane",
        "--policy",
        "scripted",
        "--episodes",
        "3",
        "--seed",
        "5",
        "--format",
        "csv",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "seed,success,collision,steps,return");
    assert_eq!(lines.len(), 4);
    for (i, line) in lines[1..].iter().enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 5, "{line}");
        assert_eq!(f[0], (5 + i).to_string());
        assert_eq!((f[1], f[2]), ("1", "0"), "scripted episode {line}");
        let steps: u32 = f[3].parse().unwrap();
        assert!(steps > 50 && steps < 2048);
        let ret: f64 = f[4].parse().unwrap();
        assert!(ret > 100.0, "{line}");
    }
    // Same command, same bytes.
    let again = crane_rl(&[
        "play",
        "--env",
        "crane",
        "--policy",
        "scripted",
        "--episodes",
        "3",
        "--seed",
        "5",
        "--format",
        "csv",
    ]);
    assert_eq!(stdout(&again), text);
}

#[test]
fn crane_table_has_summary_and_pinned_start_and_goal() {
    let o = crane_rl(&[
        "play",
        "--env",
        "crane",
        "--policy",
        "scripted",
        "--episodes",
        "2",
        "--start",
        "-0.5,0.5,1.0,1.0",
        "--goal",
        "0.2,3.0,0.4",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("success_rate 1.000 (2/2)"), "{text}");
    assert!(text.contains("collision_rate 0.000 (0/2)"), "{text}");
    // Both start and goal are pinned, so the seed no longer matters.
    let rows: Vec<&str> = text.lines().skip(1).take(2).collect();
    let fields = |r: &str| r.split_whitespace().skip(1).collect::<Vec<_>>().join(" ");
    assert_eq!(fields(rows[0]), fields(rows[1]));

    let o = crane_rl(&["play", "--env", "crane", "--start", "0,2,1,1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("start"), "{}", stderr(&o));
    let o = crane_rl(&["play", "--env", "crane", "--policy", "heuristic"]);
    assert_eq!(o.status.code(), Some(2));
    // A tuner's config plays its environment (its [tune] table skipped).
    let o = crane_rl(&[
        "play",
        "--config",
        "configs/tune/crane-beta.toml",
        "--policy",
        "scripted",
        "--episodes",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Seeds past u64::MAX used to wrap to 0, 1, ...
    let max = u64::MAX.to_string();
    let o = crane_rl(&["play", "--env", "crane", "--seed", &max, "--episodes", "3"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--seed"), "{}", stderr(&o));
    let o = crane_rl(&["play", "--env", "crane", "--seed", &max, "--episodes", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn crane_replay_writes_trace() {
    let dir = tmp("replay");
    let actions = dir.join("actions.csv");
    let mut text = String::from("slew,luff,telescope,hoist\n");
    for _ in 0..10 {
        text.push_str("0.5, 0, 0, -0.25\n");
    }
    std::fs::write(&actions, text).unwrap();
    let trace = dir.join("trace.csv");
    let o = crane_rl(&[
        "play",
        "--env",
        "crane",
        "--episodes",
        "1",
        "--format",
        "csv",
        "--start",
        "-0.5,0.5,1.0,1.0",
        "--actions",
        actions.to_str().unwrap(),
        "--trace",
        trace.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).lines().nth(1).unwrap().starts_with("0,0,0,10,"));
    let t = std::fs::read_to_string(&trace).unwrap();
    let lines: Vec<&str> = t.lines().collect();
    assert_eq!(
        lines[0],
        "step,q0,q1,q2,q3,v0,v1,v2,v3,tip_x,tip_y,tip_z,hook_x,hook_y,hook_z,distance,reward,events"
    );
    assert_eq!(lines.len(), 12, "header, the start, 10 steps");
    let last: Vec<f64> = lines[11]
        .split(',')
        .take(17)
        .map(|x| x.parse().unwrap())
        .collect();
    assert_eq!(last[0], 10.0);
    // Slew at half command: v = 0.25 rad/s reached in step 1, 0.05 + 9 × 0.0125 rad in all.
    assert!(
        (last[1] - (-0.5 + 0.00625 + 9.0 * 0.0125)).abs() < 1e-5,
        "q0 {}",
        last[1]
    );
    assert!((last[5] - 0.25).abs() < 1e-6);
    assert!((last[8] + 0.2).abs() < 1e-6, "v3 {}", last[8]);
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
    assert_eq!(leftovers.len(), 2, "no temporary file left behind");
}

#[test]
fn crane_bad_action_files_exit_2_naming_the_row() {
    let dir = tmp("bad");
    for (name, body, expect) in [
        (
            "columns.csv",
            "0,0,0,0\n0,0,0\n",
            "row 2: expected 4 values",
        ),
        (
            "word.csv",
            "q0,q1,q2,q3\n0,0,0,0\n0,up,0,0\n",
            "row 3, column 2: `up` is not a number",
        ),
        (
            "nan.csv",
            "0,0,0,NaN\n",
            "row 1, column 4: NaN is not a finite number",
        ),
        (
            "range.csv",
            "0,0,0,0\n0,0,0,0\n1.5,0,0,0\n",
            "row 3, column 1: 1.5 is outside [-1, 1]",
        ),
        ("empty.csv", "a,b,c,d\n", "no action rows"),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, body).unwrap();
        let trace = dir.join(format!("{name}.trace"));
        let o = crane_rl(&[
            "play",
            "--env",
            "crane",
            "--actions",
            path.to_str().unwrap(),
            "--trace",
            trace.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
        let err = stderr(&o);
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(name) && err.contains(expect), "{name}: {err}");
        assert!(!trace.exists(), "{name}: trace written despite the error");
    }
    let o = crane_rl(&[
        "play",
        "--env",
        "crane",
        "--actions",
        dir.join("missing.csv").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("missing.csv"));
}

/// `--critic` adds the model's value of every traced state, whoever acts: the same state (the
/// reset of one seed) gets the same value under two controllers; a critic without a trace, a
/// crane model on the lander and a damaged model file are refused.
#[test]
fn crane_trace_with_a_critic_adds_its_values() {
    let dir = tmp("critic");
    let run = common::train_tiny_crane("configs/crane-gaussian.toml", &dir.join("run"));
    let model = run.join("model.safetensors");
    let traced = |policy: &str, name: &str| {
        let trace = dir.join(name);
        let o = crane_rl(&[
            "play",
            "--env",
            "crane",
            "--policy",
            policy,
            "--seed",
            "7",
            "--episodes",
            "2",
            "--set",
            "env.max_steps=40",
            "--trace",
            trace.to_str().unwrap(),
            "--critic",
            model.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let t = std::fs::read_to_string(&trace).unwrap();
        let lines: Vec<String> = t.lines().map(String::from).collect();
        assert!(lines[0].ends_with(",events,value"), "{}", lines[0]);
        let values: Vec<f64> = lines[1..]
            .iter()
            .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
            .collect();
        assert!(values.iter().all(|v| v.is_finite()));
        values
    };
    let scripted = traced("scripted", "scripted.csv");
    let zero = traced("zero", "zero.csv");
    assert_eq!(zero.len(), 41, "the start and 40 steps, each with a value");
    assert_eq!(scripted[0], zero[0], "one state, one value");
    assert!(
        zero.iter().all(|&v| v == zero[0]),
        "a crane at rest: one state"
    );
    assert_ne!(
        scripted[0],
        scripted[scripted.len() - 1],
        "the states change, so do the values"
    );

    let trace = dir.join("refused.csv");
    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"junk").unwrap();
    let o = crane_rl(&[
        "play",
        "--env",
        "crane",
        "--critic",
        model.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "--critic needs --trace");
    let o = crane_rl(&[
        "play",
        "--env",
        "lunar",
        "--trace",
        trace.to_str().unwrap(),
        "--critic",
        model.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--critic"), "{}", stderr(&o));
    let o = crane_rl(&[
        "play",
        "--env",
        "crane",
        "--trace",
        trace.to_str().unwrap(),
        "--critic",
        junk.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(!trace.exists(), "nothing written on a refusal");
}

#[test]
fn a_trained_policys_deterministic_action_can_be_chosen_and_bad_kinds_are_refused() {
    let dir = tmp("play-kind");
    let run = common::train_tiny_crane("configs/crane-kumaraswamy.toml", &dir.join("run"));
    let model = run.join("model.safetensors");
    let play = |kind: &str| {
        let trace = dir.join(format!("{kind}.csv"));
        let o = crane_rl(&[
            "play",
            "--policy",
            model.to_str().unwrap(),
            "--episodes",
            "1",
            "--set",
            "env.max_steps=30",
            "--deterministic",
            kind,
            "--trace",
            trace.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{kind}: {}", stderr(&o));
        std::fs::read_to_string(trace).unwrap()
    };
    // The Kumaraswamy's mean, mode and median are three different actions.
    let (mean, mode, median) = (play("mean"), play("mode"), play("median"));
    assert!(mean != mode && mode != median && mean != median);
    for (args, want) in [
        (
            vec![
                "play",
                "--policy",
                model.to_str().unwrap(),
                "--deterministic",
                "modal",
            ],
            "one of mean, mode, median",
        ),
        (
            vec!["play", "--env", "crane", "--deterministic", "mode"],
            "give a trained model",
        ),
    ] {
        let o = crane_rl(&args);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(want), "{}", stderr(&o));
        assert_eq!(stderr(&o).trim_end().lines().count(), 1);
    }
}
