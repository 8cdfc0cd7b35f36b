//! `crane-rl play --env lunar` end to end.

mod common;

use std::process::Command;

fn play(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_crane-rl"))
        .args(["play", "--env", "lunar"])
        .args(args)
        .output()
        .expect("run crane-rl");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn lunar_play_heuristic_csv_has_one_row_per_seed() {
    let (code, out, _) = play(&[
        "--policy",
        "heuristic",
        "--episodes",
        "5",
        "--seed",
        "10",
        "--format",
        "csv",
    ]);
    assert_eq!(code, 0);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], "seed,return,length,outcome");
    assert_eq!(lines.len(), 6);
    for (k, l) in lines[1..].iter().enumerate() {
        let cells: Vec<&str> = l.split(',').collect();
        assert_eq!(cells[0], (10 + k).to_string());
        assert!(cells[1].parse::<f64>().unwrap() > 200.0, "{l}");
        assert_eq!(cells[3], "landed");
    }
}

#[test]
fn lunar_play_table_has_a_summary() {
    let (code, out, _) = play(&["--policy", "random", "--episodes", "3"]);
    assert_eq!(code, 0);
    assert_eq!(out.lines().count(), 5, "{out}");
    assert!(
        out.lines().last().unwrap().starts_with("episodes 3  mean "),
        "{out}"
    );
}

#[test]
fn lunar_play_refuses_bad_input_with_exit_2() {
    let (code, _, err) = play(&["--policy", "pilot"]);
    assert_eq!(code, 2);
    assert!(err.contains("unknown lunar policy `pilot`"), "{err}");
    let (code, _, err) = play(&["--goal", "1,2,3"]);
    assert_eq!(code, 2);
    assert!(err.contains("--goal"), "{err}");
    let dir = common::tmp("lunar-actions");
    for (text, needle) in [
        (
            "0.1,0.2\n0.3\n",
            "row 2: expected 2 values (main, lateral), got 1",
        ),
        ("0.1,abc\n", "row 1, column 2: `abc` is not a number"),
        ("0.1,NaN\n", "row 1, column 2: NaN is not a finite number"),
        (
            "0.1,0.2\n1.5,0\n",
            "row 2, column 1: 1.5 is outside [-1, 1]",
        ),
    ] {
        let f = dir.join("a.csv");
        std::fs::write(&f, text).unwrap();
        let (code, _, err) = play(&["--actions", f.to_str().unwrap()]);
        assert_eq!(code, 2, "{text}");
        assert!(err.contains(needle), "{err}");
    }
    let f = dir.join("ok.csv");
    std::fs::write(&f, "main,lateral\n0,0\n0,0\n").unwrap();
    let (code, out, _) = play(&[
        "--actions",
        f.to_str().unwrap(),
        "--episodes",
        "1",
        "--format",
        "csv",
    ]);
    assert_eq!(code, 0);
    assert!(
        out.lines().nth(1).unwrap().ends_with(",2,truncated"),
        "{out}"
    );
}
