//! What each action distribution costs with the same network, the paper's cost claim measured
//! fairly: sampling, log-prob + entropy (forward, and forward + backward) at batch 1 (acting)
//! and 2,048 (the update), and the wall time of 1,000 acting steps (the actor's forward pass,
//! the draw and its log-prob, as a rollout acts) with and without the crane's physics step.
//! Every family gets the shipped crane-kumaraswamy actor (256-256, tanh) on the crane's
//! observation, so the columns differ by the distribution alone.
//! Run: `RAYON_NUM_THREADS=1 cargo bench --bench family_cost` (a quiet machine: nothing else
//! running). Prints one Markdown table, medians of 15 samples, and each family's ratio to the
//! squashed Gaussian.

use std::hint::black_box;
use std::time::Instant;

use candle_core::{Device, Tensor, Var};
use crane_rl::config::PpoConfig;
use crane_rl::env::crane::{Crane, CraneConfig};
use crane_rl::env::{Env, ResetOptions};
use crane_rl::nn::network::{Activation, LogStd, NetSpec};
use crane_rl::policy::{by_name, FAMILIES};
use crane_rl::ppo::Ppo;
use crane_rl::rng::Rng;

const SAMPLES: usize = 15;
const ACT_STEPS: usize = 1000;

/// Median seconds of one call of `f`, over `SAMPLES` samples of `reps` calls each.
fn median_s(reps: usize, mut f: impl FnMut()) -> f64 {
    // One sample's worth of calls first: the allocator and the caches settle.
    for _ in 0..reps {
        f();
    }
    let mut t: Vec<f64> = (0..SAMPLES)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..reps {
                f();
            }
            start.elapsed().as_secs_f64() / reps as f64
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[SAMPLES / 2]
}

/// Random natural parameters for `rows` actions of `dim` components, and sampled latents.
struct Params {
    p0: Vec<f64>,
    p1: Vec<f64>,
    rows: usize,
    dim: usize,
}

impl Params {
    fn new(rows: usize, dim: usize, rng: &mut Rng) -> Self {
        let n = rows * dim;
        Params {
            p0: (0..n).map(|_| rng.uniform_range(-2.0, 2.0)).collect(),
            p1: (0..n).map(|_| rng.uniform_range(-2.0, 1.0)).collect(),
            rows,
            dim,
        }
    }
}

/// Seconds per call: sampling, log-prob + entropy forward, and forward + backward.
fn kernel_costs(family: &str, p: &Params, reps: usize) -> [f64; 3] {
    let d = by_name(family).expect("a registered family");
    let dev = Device::Cpu;
    let n = p.rows * p.dim;
    let (mut act, mut lat) = (vec![0.0; n], vec![0.0; n]);
    let mut rng = Rng::seed_from(7);
    let sample = median_s(reps, || {
        d.sample(&p.p0, &p.p1, &mut rng, &mut act, &mut lat);
        black_box(&act);
    });
    let shape = (p.rows, p.dim);
    let v0 = Var::from_tensor(&Tensor::from_slice(&p.p0, shape, &dev).unwrap()).unwrap();
    let v1 = Var::from_tensor(&Tensor::from_slice(&p.p1, shape, &dev).unwrap()).unwrap();
    let latent = Tensor::from_slice(&lat, shape, &dev).unwrap();
    let loss = || {
        let (lp, h) = d
            .log_prob_and_entropy(v0.as_tensor(), v1.as_tensor(), &latent)
            .unwrap();
        (lp.sum_all().unwrap() + h.sum_all().unwrap()).unwrap()
    };
    let forward = median_s(reps, || {
        black_box(loss());
    });
    let backward = median_s(reps, || {
        black_box(loss().backward().unwrap());
    });
    [sample, forward, backward]
}

/// Seconds per 1,000 acting steps with the crane's actor: policy alone (the observation held
/// fixed), and policy plus the crane's step (episodes reset as they end).
fn acting_costs(family: &str) -> [f64; 2] {
    let mut env = Crane::new(CraneConfig::default()).expect("the default crane");
    let (od, ad) = (env.observation_space().dim(), env.action_space().dim());
    let spec = NetSpec {
        obs_dim: od,
        act_dim: ad,
        actor_hidden: vec![256, 256],
        critic_hidden: vec![128, 128],
        activation: Activation::Tanh,
        log_std: (family == "gaussian").then_some((LogStd::StateIndependent, 0.0)),
    };
    let mut rng = Rng::seed_from(3);
    let dist = by_name(family).expect("a registered family");
    let ppo = Ppo::new(spec, dist, PpoConfig::default(), &mut rng).expect("a network");
    let opts = ResetOptions::default();
    let obs = env.reset(Some(11), &opts).expect("a reset");
    let policy = median_s(1, || {
        for _ in 0..ACT_STEPS {
            black_box(ppo.act(&obs, 1, &mut rng).unwrap());
        }
    });
    let mut o = obs.clone();
    let mut episode = 11;
    let with_env = median_s(1, || {
        for _ in 0..ACT_STEPS {
            let a = ppo.act(&o, 1, &mut rng).unwrap();
            let s = env.step(&a.actions).unwrap();
            o = if s.terminated || s.truncated {
                episode += 1;
                env.reset(Some(episode), &opts).unwrap()
            } else {
                s.obs
            };
        }
    });
    [policy, with_env]
}

fn main() {
    // Criterion-style flags (`--bench`) are passed by cargo; nothing to parse.
    let mut rng = Rng::seed_from(1);
    let one = Params::new(1, 4, &mut rng);
    let big = Params::new(2048, 4, &mut rng);
    let mut rows = Vec::new();
    for family in FAMILIES {
        let b1 = kernel_costs(family, &one, 2000);
        let b2048 = kernel_costs(family, &big, 100);
        let acting = acting_costs(family);
        rows.push((family, b1, b2048, acting));
    }
    println!(
        "| family | sample, batch 1 | log-prob + entropy, batch 1 | sample, batch 2048 | \
         log-prob + entropy, batch 2048 | the same, with backward | 1,000 acting steps, \
         policy | 1,000 acting steps, policy + crane |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let base = rows[0];
    assert_eq!(base.0, "gaussian", "the first family is the reference");
    let cell =
        |s: f64, r: f64, unit: f64, name: &str| format!("{:.1} {name} ({:.2}×)", s * unit, s / r);
    for (family, b1, b2048, acting) in &rows {
        println!(
            "| {family} | {} | {} | {} | {} | {} | {} | {} |",
            cell(b1[0], base.1[0], 1e6, "µs"),
            cell(b1[1], base.1[1], 1e6, "µs"),
            cell(b2048[0], base.2[0], 1e6, "µs"),
            cell(b2048[1], base.2[1], 1e6, "µs"),
            cell(b2048[2], base.2[2], 1e6, "µs"),
            cell(acting[0], base.3[0], 1e3, "ms"),
            cell(acting[1], base.3[1], 1e3, "ms"),
        );
    }
}
