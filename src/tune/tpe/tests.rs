//! TPE against random search on synthetic objectives with known minima, 10 seeds × 100 trials
//! (the protocol tuner.md reports Optuna 5.0's figures for).

use super::*;
use crate::tune::space::{Distribution, Param};

type Objective = fn(&[f64]) -> f64;

fn float(key: &str, low: f64, high: f64, log: bool) -> Param {
    Param {
        key: key.into(),
        dist: Distribution::Float {
            low,
            high,
            log,
            step: None,
        },
    }
}

fn sampler(multivariate: bool) -> TpeSampler {
    TpeSampler {
        direction: Direction::Minimize,
        n_startup_trials: 10,
        n_ei_candidates: 24,
        multivariate,
        constant_liar: true,
        prior_weight: 1.0,
    }
}

/// The best value of one study of `n` trials.
fn best_of(space: &[Param], f: Objective, tpe: Option<&TpeSampler>, seed: u64, n: usize) -> f64 {
    let mut rng = Rng::seed_from(seed);
    let mut hist: Vec<Observation> = Vec::new();
    let mut best = f64::INFINITY;
    for i in 0..n {
        let x = match tpe {
            Some(s) => s.sample(space, &hist, &mut rng),
            None => crate::tune::random::sample(space, &mut rng),
        };
        let v = f(&x);
        best = best.min(v);
        hist.push(Observation {
            number: i as u64,
            state: Seen::Complete,
            value: v,
            last_intermediate: None,
            params: x.into_iter().map(Some).collect(),
        });
    }
    best
}

/// Median simple regret over seeds 0..10.
fn median_regret(space: &[Param], f: Objective, f_min: f64, tpe: Option<&TpeSampler>) -> f64 {
    let mut r: Vec<f64> = (0..10)
        .map(|s| best_of(space, f, tpe, 1000 + s, 100) - f_min)
        .collect();
    r.sort_by(f64::total_cmp);
    0.5 * (r[4] + r[5])
}

fn branin(x: &[f64]) -> f64 {
    use std::f64::consts::PI;
    let (b, c, t) = (5.1 / (4.0 * PI * PI), 5.0 / PI, 1.0 / (8.0 * PI));
    (x[1] - b * x[0] * x[0] + c * x[0] - 6.0).powi(2) + 10.0 * (1.0 - t) * x[0].cos() + 10.0
}

fn hartmann6(x: &[f64]) -> f64 {
    const ALPHA: [f64; 4] = [1.0, 1.2, 3.0, 3.2];
    const A: [[f64; 6]; 4] = [
        [10.0, 3.0, 17.0, 3.5, 1.7, 8.0],
        [0.05, 10.0, 17.0, 0.1, 8.0, 14.0],
        [3.0, 3.5, 1.7, 10.0, 17.0, 8.0],
        [17.0, 8.0, 0.05, 10.0, 0.1, 14.0],
    ];
    const P: [[f64; 6]; 4] = [
        [1312.0, 1696.0, 5569.0, 124.0, 8283.0, 5886.0],
        [2329.0, 4135.0, 8307.0, 3736.0, 1004.0, 9991.0],
        [2348.0, 1451.0, 3522.0, 2883.0, 3047.0, 6650.0],
        [4047.0, 8828.0, 8732.0, 5743.0, 1091.0, 381.0],
    ];
    -(0..4)
        .map(|i| {
            let s: f64 = (0..6)
                .map(|j| A[i][j] * (x[j] - 1e-4 * P[i][j]).powi(2))
                .sum();
            ALPHA[i] * (-s).exp()
        })
        .sum::<f64>()
}

/// Squared distance in decades to (1e-4, 1e-3, 1e-2, 1e-1), on [1e-5, 1]^4.
fn log_sphere(x: &[f64]) -> f64 {
    x.iter()
        .enumerate()
        .map(|(i, v)| (v.log10() + 4.0 - i as f64).powi(2))
        .sum()
}

/// A PPO-like space: two log-scale rates, three linear coefficients, a stepped int and two
/// categoricals (batch size, architecture), each with a known best value.
fn mixed_space() -> Vec<Param> {
    vec![
        float("lr", 1e-5, 1e-1, true),
        float("ent", 1e-8, 1e-1, true),
        float("gamma", 0.9, 0.9999, false),
        float("lambda", 0.8, 1.0, false),
        float("vf", 0.1, 1.0, false),
        Param {
            key: "epochs".into(),
            dist: Distribution::Int {
                low: 1,
                high: 20,
                log: false,
                step: 1,
            },
        },
        Param {
            key: "batch".into(),
            dist: Distribution::Categorical {
                choices: [32, 64, 128, 256, 512].map(toml::Value::from).to_vec(),
            },
        },
        Param {
            key: "arch".into(),
            dist: Distribution::Categorical {
                choices: ["small", "medium", "large"].map(toml::Value::from).to_vec(),
            },
        },
    ]
}

fn mixed(x: &[f64]) -> f64 {
    const BATCH: [f64; 5] = [1.0, 0.4, 0.0, 0.3, 0.9];
    const ARCH: [f64; 3] = [0.7, 0.0, 0.4];
    (x[0].log10() + 3.5).powi(2)
        + 0.1 * (x[1].log10() + 5.0).powi(2)
        + (100.0 * (x[2] - 0.99)).powi(2)
        + (10.0 * (x[3] - 0.95)).powi(2)
        + (2.0 * (x[4] - 0.5)).powi(2)
        + ((x[5] - 10.0) / 5.0).powi(2)
        + BATCH[x[6] as usize]
        + ARCH[x[7] as usize]
}

fn compare(name: &str, space: &[Param], f: Objective, f_min: f64, ratio: f64) -> (f64, f64) {
    let t = median_regret(space, f, f_min, Some(&sampler(true)));
    let r = median_regret(space, f, f_min, None);
    eprintln!("{name}: median simple regret TPE {t:.4}, random {r:.4}");
    assert!(t < ratio * r, "{name}: TPE {t} vs random {r}");
    (t, r)
}

#[test]
fn tpe_beats_random_on_branin() {
    let space = [
        float("x1", -5.0, 10.0, false),
        float("x2", 0.0, 15.0, false),
    ];
    compare("branin", &space, branin, 0.397_887_357_729_738_2, 0.5);
}

#[test]
fn tpe_beats_random_on_hartmann6() {
    let space: Vec<Param> = (0..6)
        .map(|i| float(&format!("x{i}"), 0.0, 1.0, false))
        .collect();
    compare(
        "hartmann6",
        &space,
        hartmann6,
        -3.322_368_011_415_51,
        1.0 / 3.0,
    );
}

#[test]
fn tpe_beats_random_on_log_sphere_and_needs_the_log_scale() {
    let log: Vec<Param> = (0..4)
        .map(|i| float(&format!("x{i}"), 1e-5, 1.0, true))
        .collect();
    let (t, _) = compare("log-sphere", &log, log_sphere, 0.0, 0.2);
    let lin: Vec<Param> = (0..4)
        .map(|i| float(&format!("x{i}"), 1e-5, 1.0, false))
        .collect();
    let l = median_regret(&lin, log_sphere, 0.0, Some(&sampler(true)));
    eprintln!("log-sphere declared linear: median simple regret TPE {l:.4}");
    assert!(l > 5.0 * t, "linear {l} vs log {t}");
}

#[test]
fn tpe_beats_random_on_a_mixed_space() {
    compare("mixed-8d", &mixed_space(), mixed, 0.0, 0.5);
}

#[test]
fn univariate_tpe_also_beats_random() {
    let space = [
        float("x1", -5.0, 10.0, false),
        float("x2", 0.0, 15.0, false),
    ];
    let t = median_regret(
        &space,
        branin,
        0.397_887_357_729_738_2,
        Some(&sampler(false)),
    );
    let r = median_regret(&space, branin, 0.397_887_357_729_738_2, None);
    eprintln!("branin univariate: TPE {t:.4}, random {r:.4}");
    assert!(t < 0.5 * r);
}

#[test]
fn split_follows_optuna() {
    // 20 finished trials -> γ = 2. Complete values 5, 1, 3 (minimise): the good group is the
    // trials valued 1 and 3. Pruned trials only fill the good group when γ exceeds the
    // complete ones; running trials always go to the bad group.
    let s = sampler(true);
    let mk = |n: u64, state: Seen, v: f64, last: Option<(u64, f64)>| Observation {
        number: n,
        state,
        value: v,
        last_intermediate: last,
        params: vec![Some(0.0)],
    };
    let obs = [
        mk(0, Seen::Complete, 5.0, None),
        mk(1, Seen::Complete, 1.0, None),
        mk(2, Seen::Pruned, f64::NAN, Some((3, 0.0))),
        mk(3, Seen::Complete, 3.0, None),
        mk(4, Seen::Running, f64::NAN, None),
    ];
    let refs: Vec<&Observation> = obs.iter().collect();
    let (b, a) = s.split(&refs, 2);
    assert_eq!(b.iter().map(|o| o.number).collect::<Vec<_>>(), [1, 3]);
    assert_eq!(a.iter().map(|o| o.number).collect::<Vec<_>>(), [0, 2, 4]);
    // γ = 4 > 3 complete: the pruned trial that went furthest joins.
    let obs2 = [
        mk(0, Seen::Complete, 5.0, None),
        mk(1, Seen::Pruned, f64::NAN, Some((1, -9.0))),
        mk(2, Seen::Pruned, f64::NAN, Some((3, 7.0))),
        mk(3, Seen::Complete, 3.0, None),
    ];
    let refs: Vec<&Observation> = obs2.iter().collect();
    let (b, _) = s.split(&refs, 3);
    assert_eq!(b.iter().map(|o| o.number).collect::<Vec<_>>(), [0, 2, 3]);
    assert_eq!((gamma(1), gamma(10), gamma(11), gamma(300)), (1, 1, 2, 25));
}
