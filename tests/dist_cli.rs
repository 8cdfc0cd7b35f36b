//! `crane-rl dist` as a user runs it.
// The reference values are the spec's, digit for digit.
#![allow(clippy::excessive_precision)]

use std::process::Command;

fn dist(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_crane-rl"))
        .arg("dist")
        .args(args)
        .output()
        .expect("run crane-rl");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn value(csv: &str, quantity: &str, action: &str) -> f64 {
    csv.lines()
        .find_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0] == quantity && f[1] == action).then(|| f[2].parse::<f64>().unwrap())
        })
        .unwrap_or_else(|| panic!("no row {quantity},{action} in\n{csv}"))
}

#[test]
fn kumaraswamy_csv_matches_the_spec_values() {
    let (code, out, err) = dist(&[
        "--family",
        "kumaraswamy",
        "--alpha",
        "2",
        "--beta",
        "5",
        "--at",
        "-0.4,0,0.9",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.starts_with("quantity,action,value\n"));
    // act = -0.4 is x = 0.3: ln f(x) - ln 2, with the spec's ln f(0.3) = 0.72136957078314438.
    let lp = value(&out, "log_prob", "-0.4");
    assert!((lp - (0.721_369_570_783_144_38 - std::f64::consts::LN_2)).abs() < 1e-12);
    // Action-space entropy is the spec's x-space -0.36091842632737902 plus ln 2.
    let h = value(&out, "entropy", "");
    assert!((h - (-0.360_918_426_327_379_02 + std::f64::consts::LN_2)).abs() < 1e-12);
    let mode = value(&out, "mode", "");
    assert!((mode - (2.0 * (1.0f64 / 9.0).sqrt() - 1.0)).abs() < 1e-12);
    assert_eq!(out.lines().count(), 7);
}

#[test]
fn gaussian_and_beta_and_json() {
    let (code, out, _) = dist(&[
        "--family", "gaussian", "--mu", "0", "--sigma", "1", "--at", "0.5",
    ]);
    assert_eq!(code, 0);
    // ln π(tanh 0.5) = -0.80370951928811769 (spec): act = tanh(0.5).
    let (code, out2, _) = dist(&[
        "--family",
        "gaussian",
        "--mu",
        "0",
        "--sigma",
        "1",
        "--at",
        &0.5f64.tanh().to_string(),
    ]);
    assert_eq!(code, 0);
    let lp: f64 = out2
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(2)
        .unwrap()
        .parse()
        .unwrap();
    assert!((lp - -0.803_709_519_288_117_69).abs() < 1e-9, "{lp}");
    assert!(value(&out, "mean", "").abs() < 1e-12);
    let (code, out, _) = dist(&[
        "--family", "beta", "--alpha", "2", "--beta", "5", "--at", "-1,-0.4", "--format", "json",
    ]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(
        v["log_prob"][0]["log_prob"], "-inf",
        "density 0 at -1 for α > 1: ln is -inf"
    );
    let lp = v["log_prob"][1]["log_prob"].as_f64().unwrap();
    assert!((lp - (0.770_524_801_581_289_87 - std::f64::consts::LN_2)).abs() < 1e-12);
    assert!((v["mean"].as_f64().unwrap() - (2.0 * 2.0 / 7.0 - 1.0)).abs() < 1e-12);
}

#[test]
fn bad_arguments_get_one_line_and_exit_2() {
    let cases: &[(&[&str], &str)] = &[
        (
            &["--family", "kumaraswamy", "--alpha", "0.5", "--beta", "5"],
            "--alpha 0.5 is below 1",
        ),
        (
            &["--family", "kumaraswamy", "--alpha", "2", "--beta", "1e15"],
            "--beta 1000000000000000 is above 1e6",
        ),
        (
            &["--family", "beta", "--alpha", "1e308", "--beta", "2"],
            "is above 1e6",
        ),
        (
            &[
                "--family", "beta", "--alpha", "2", "--beta", "5", "--at", "1.5",
            ],
            "outside [-1, 1]",
        ),
        (&["--family", "weibull"], "unknown family `weibull`"),
        (
            &["--family", "gaussian", "--mu", "0", "--sigma", "-1"],
            "--sigma -1 must be positive",
        ),
        (
            &["--family", "gaussian", "--mu", "0", "--sigma", "1e-10"],
            "--sigma 0.0000000001 is outside [e^-20, e^20]: the policies clamp ln σ to [-20, 20]",
        ),
        (
            &[
                "--family", "gaussian", "--alpha", "2", "--mu", "0", "--sigma", "1",
            ],
            "--alpha does not apply",
        ),
        (
            &["--family", "kumaraswamy", "--alpha", "nan", "--beta", "2"],
            "not a finite number",
        ),
        (
            &["--family", "beta", "--alpha", "x", "--beta", "2"],
            "invalid value 'x'",
        ),
    ];
    for (args, needle) in cases {
        let (code, out, err) = dist(args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(out.is_empty());
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// Near ±1 `dist` keeps its digits: the squashed N(0, 1) at ±0.999999 is its own mirror (it was
/// 1.2e-11 off with `f64::atanh`), and the Kumaraswamy(2, 5) at 0.999999 matches a 50-digit
/// reference (Python mpmath 1.4.1, mp.dps = 50, x = (1 + mpf(0.999999))/2:
/// ln 2 + ln 5 + ln x + 4 ln(1 - x²) - ln 2), which `((1 + a)/2).ln()` missed by 4.4e-10.
#[test]
fn log_probs_near_the_ends_keep_their_digits() {
    let (code, out, err) = dist(&[
        "--family",
        "gaussian",
        "--mu",
        "0",
        "--sigma",
        "1",
        "--at",
        "-0.999999,0.999999",
    ]);
    assert_eq!(code, 0, "{err}");
    let (lo, hi) = (
        value(&out, "log_prob", "-0.999999"),
        value(&out, "log_prob", "0.999999"),
    );
    assert!((lo - hi).abs() <= 1e-15 * hi.abs(), "{lo} vs {hi}");
    let (code, out, err) = dist(&[
        "--family",
        "kumaraswamy",
        "--alpha",
        "2",
        "--beta",
        "5",
        "--at",
        "0.999999",
    ]);
    assert_eq!(code, 0, "{err}");
    let lp = value(&out, "log_prob", "0.999999");
    let want = -53.652_605_819_308_223_427;
    assert!((lp - want).abs() <= 2e-15 * want.abs(), "{lp} vs {want}");
}

/// JSON tells −∞ from NaN: Kumaraswamy(2, 5) has density 0 at -1 ("-inf"), the uniform
/// Kumaraswamy(1, 1) has no mode ("nan") and a finite density at -1; neither is null.
#[test]
fn json_tells_minus_infinity_from_nan() {
    let json = |alpha: &str, beta: &str| {
        let (code, out, err) = dist(&[
            "--family",
            "kumaraswamy",
            "--alpha",
            alpha,
            "--beta",
            beta,
            "--at",
            "-1,1",
            "--format",
            "json",
        ]);
        assert_eq!(code, 0, "{err}");
        serde_json::from_str::<serde_json::Value>(&out).unwrap()
    };
    let v = json("2", "5");
    assert_eq!(v["log_prob"][0]["log_prob"], "-inf");
    assert_eq!(v["log_prob"][1]["log_prob"], "-inf");
    assert!(v["mode"].is_number());
    let v = json("1", "1");
    assert_eq!(v["mode"], "nan");
    let ln_half = -std::f64::consts::LN_2;
    assert!((v["log_prob"][0]["log_prob"].as_f64().unwrap() - ln_half).abs() < 1e-15);
    assert!((v["log_prob"][1]["log_prob"].as_f64().unwrap() - ln_half).abs() < 1e-15);
}
