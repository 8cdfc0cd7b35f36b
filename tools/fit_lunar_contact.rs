//! Replays Gymnasium's recorded LunarLander episodes (`tests/data/lunar_golden.json`) under
//! the port's physics or other solver settings, and compares them with Box2D's.
//!
//! ```sh
//! cargo run --release --example fit_lunar_contact               # the port's settings
//! cargo run --release --example fit_lunar_contact -- contact_hz=20 pgs=30
//! cargo run --release --example fit_lunar_contact -- trace zero 102
//! ```
//!
//! For every recorded zero and random episode it prints Box2D's return (the recorded rewards)
//! and ours, for every heuristic one the step at which each lander fell asleep, and the mean
//! |return difference| and worst |sleep step difference| on the fit half (seeds 100..=104)
//! and the test half (105..=109) separately.

use crane_rl::env::lunar::{heuristic, Draws, LunarConfig, LunarLander, LunarPhysics};
use crane_rl::env::{Env, ResetOptions};

struct Episode {
    policy: String,
    seed: u64,
    draws: Vec<f64>,
    actions: Vec<[f32; 2]>,
    obs: Vec<Vec<f64>>,
    rewards: Vec<f64>,
}

fn load() -> Vec<Episode> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/lunar_golden.json");
    let text = std::fs::read_to_string(path).expect("tests/data/lunar_golden.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    let nums = |x: &serde_json::Value| -> Vec<f64> {
        x.as_array()
            .expect("array")
            .iter()
            .map(|n| n.as_f64().expect("number"))
            .collect()
    };
    v["episodes"]
        .as_array()
        .expect("episodes")
        .iter()
        .map(|e| {
            let mut draws = nums(&e["terrain_heights"]);
            draws.extend(nums(&e["initial_force"]));
            draws.extend(nums(&e["reset_dispersion"]));
            let mut ep = Episode {
                policy: e["policy"].as_str().expect("policy").to_string(),
                seed: e["seed"].as_u64().expect("seed"),
                draws,
                actions: Vec::new(),
                obs: vec![nums(&e["reset_obs"])],
                rewards: Vec::new(),
            };
            for s in e["steps"].as_array().expect("steps") {
                ep.draws.extend(nums(&s["dispersion"]));
                let a = nums(&s["action"]);
                ep.actions.push([a[0] as f32, a[1] as f32]);
                ep.obs.push(nums(&s["obs"]));
                ep.rewards.push(s["reward"].as_f64().expect("reward"));
            }
            ep
        })
        .collect()
}

/// Steps past the recorded actions (zero actions, zero dispersion) before giving up.
const EXTRA: usize = 100;

/// Our rewards and observations replaying `e` (the recorded actions, then zero actions).
fn replay(e: &Episode, physics: &LunarPhysics, trace: bool) -> (Vec<f64>, Vec<Vec<f32>>) {
    let mut draws = e.draws.clone();
    draws.extend(std::iter::repeat_n(0.0, 2 * EXTRA));
    let mut env = LunarLander::with_physics(
        LunarConfig::default(),
        Draws::recorded(draws),
        physics.clone(),
    )
    .expect("valid config");
    let mut obs = vec![env.reset(None, &ResetOptions::default()).expect("reset")];
    let mut rewards = Vec::new();
    let past_end = vec![[0.0f32; 2]; EXTRA];
    for (k, a) in e.actions.iter().chain(&past_end).enumerate() {
        let s = env.step(a).expect("step");
        if trace {
            let p = env.probe().expect("episode");
            let g = e.obs.get(k + 1);
            let fmt = |o: &[f32]| {
                o.iter()
                    .map(|v| format!("{v:7.3}"))
                    .collect::<Vec<_>>()
                    .join("")
            };
            let box2d = g.map_or(String::new(), |g| {
                let g: Vec<f32> = g.iter().map(|&v| v as f32).collect();
                format!("{} r{:8.3}", fmt(&g), e.rewards[k])
            });
            println!(
                "{:4} ours {} r{:8.3} | box2d {box2d}",
                k + 1,
                fmt(&s.obs),
                s.reward
            );
            println!(
                "      speeds {:?} legs {:?} still {:.2} depth {:?}",
                p.speeds, p.leg_angles, p.still_s, p.depth_m
            );
        }
        rewards.push(s.reward);
        let done = s.done();
        obs.push(s.obs);
        if done {
            break;
        }
    }
    (rewards, obs)
}

/// The errors of one half: mean |return diff| over zero and random episodes, mean and worst
/// |sleep step diff| over heuristic ones.
#[derive(Default, Debug)]
struct Errors {
    return_diffs: Vec<f64>,
    sleep_diffs: Vec<i64>,
}

impl Errors {
    fn mean_return(&self) -> f64 {
        self.return_diffs.iter().sum::<f64>() / self.return_diffs.len().max(1) as f64
    }
    fn mean_sleep(&self) -> f64 {
        self.sleep_diffs.iter().map(|d| d.abs() as f64).sum::<f64>()
            / self.sleep_diffs.len().max(1) as f64
    }
    fn worst_sleep(&self) -> i64 {
        self.sleep_diffs.iter().map(|d| d.abs()).max().unwrap_or(0)
    }
}

/// Errors on (fit half, test half).
fn evaluate(episodes: &[Episode], physics: &LunarPhysics, verbose: bool) -> [Errors; 2] {
    let mut halves = [Errors::default(), Errors::default()];
    for e in episodes {
        let half = &mut halves[(e.seed >= 105) as usize];
        let (rewards, _) = replay(e, physics, false);
        let box2d: f64 = e.rewards.iter().sum();
        let ours: f64 = rewards.iter().sum();
        if e.policy == "heuristic" {
            let diff = rewards.len() as i64 - e.actions.len() as i64;
            if verbose {
                println!(
                    "{} {}: Box2D asleep at {} ({box2d:.1}), ours at {} ({ours:.1}), {diff:+}",
                    e.policy,
                    e.seed,
                    e.actions.len(),
                    rewards.len()
                );
            }
            half.sleep_diffs.push(diff);
        } else {
            let diff = (ours - box2d).abs();
            if verbose {
                println!(
                    "{} {}: Box2D {box2d:.1} in {} steps, ours {ours:.1} in {}, |diff| {diff:.1}",
                    e.policy,
                    e.seed,
                    e.actions.len(),
                    rewards.len()
                );
            }
            half.return_diffs.push(diff);
        }
    }
    halves
}

fn summary(h: &[Errors; 2]) -> String {
    let one = |e: &Errors| {
        format!(
            "return |diff| {:6.2}, sleep |diff| mean {:5.1} worst {:3}",
            e.mean_return(),
            e.mean_sleep(),
            e.worst_sleep()
        )
    };
    format!("fit: {} | test: {}", one(&h[0]), one(&h[1]))
}

fn set(p: &mut LunarPhysics, kv: &str) {
    let (k, v) = kv
        .split_once('=')
        .unwrap_or_else(|| panic!("{kv}: want key=value"));
    let f: f32 = v.parse().unwrap_or_else(|_| panic!("{kv}: not a number"));
    match k {
        "substeps" => p.solver_iterations = f as usize,
        "pgs" => p.pgs_iterations = f as usize,
        "stab" => p.stabilization_iterations = f as usize,
        "contact_hz" => p.contact_hz = f,
        "contact_ratio" => p.contact_damping_ratio = f,
        "snap" => p.snap_turn_gain = f,
        "joint_hz" => p.joint_hz = f,
        "joint_ratio" => p.joint_damping_ratio = f,
        "warmstart" => p.warmstart = f,
        "slop" => p.allowed_linear_error_m = f,
        "max_corr" => p.max_corrective_velocity_m_s = f,
        "motor_factor" => p.leg_motor_factor = f,
        "prediction" => p.prediction_m = f,
        "touch_by_impulse" => p.touch_by_impulse = f != 0.0,
        "slack" => p.leg_slack_rad = f,
        "skin" => p.skin_m = f,
        _ => panic!("unknown setting {k}"),
    }
}

/// The objective the fit minimises on the fit half: each error over its target (5 for the
/// mean |return diff|, 3 for the mean |sleep step diff|).
fn objective(h: &Errors) -> f64 {
    h.mean_return() / 5.0 + h.mean_sleep() / 3.0
}

/// The grid `fit` searches.
const SKINS_M: [f32; 5] = [0.005, 0.01, 0.015, 0.02, 0.025];
const CONTACT_HZ: [f32; 5] = [10.0, 15.0, 20.0, 30.0, 45.0];
const CONTACT_RATIO: [f32; 4] = [1.0, 2.0, 5.0, 10.0];
/// rapier's stabilisation passes per substep (Box2D runs up to 60 position iterations, and
/// stops early once every contact and joint is within its slop).
const STABILIZATION: [usize; 4] = [4, 8, 12, 16];

/// Grid search over the contact skin, softness, touching rule and stabilisation passes on the
/// fit half; prints the best five with their test-half errors.
fn fit(episodes: &[Episode]) {
    let mut rows = Vec::new();
    for touch in [false, true] {
        for &skin in &SKINS_M {
            for &hz in &CONTACT_HZ {
                for &ratio in &CONTACT_RATIO {
                    for &stab in &STABILIZATION {
                        let p = LunarPhysics {
                            skin_m: skin,
                            contact_hz: hz,
                            contact_damping_ratio: ratio,
                            touch_by_impulse: touch,
                            stabilization_iterations: stab,
                            ..LunarPhysics::default()
                        };
                        let h = evaluate(episodes, &p, false);
                        let label = format!(
                            "skin={skin} contact_hz={hz} contact_ratio={ratio} touch_by_impulse={} stab={stab}",
                            touch as u8
                        );
                        rows.push((objective(&h[0]), label, summary(&h)));
                    }
                }
            }
        }
    }
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (obj, label, summary) in rows.iter().take(5) {
        println!("{obj:.3} {label} -> {summary}");
    }
}

/// Seeds 0..100 closed-loop (the project's seeded draws, as the tests run them): the
/// heuristic's mean, std, episodes above 200 and mean length; zero and random actions'
/// outcomes and mean length.
fn closed_loop(physics: &LunarPhysics) {
    for policy in ["heuristic", "zero", "random"] {
        let mut env = LunarLander::with_physics(
            LunarConfig::default(),
            Draws::Seeded(crane_rl::rng::Rng::seed_from(0)),
            physics.clone(),
        )
        .expect("valid config");
        let mut returns = Vec::new();
        let mut steps = 0;
        let mut outcomes = std::collections::BTreeMap::new();
        for seed in 0..100 {
            let mut rng = crane_rl::rng::Rng::seed_from(seed);
            let mut obs = env
                .reset(Some(seed), &ResetOptions::default())
                .expect("reset");
            let mut ret = 0.0;
            loop {
                let a = match policy {
                    "heuristic" => heuristic(&obs),
                    "random" => [
                        rng.uniform_range(-1.0, 1.0) as f32,
                        rng.uniform_range(-1.0, 1.0) as f32,
                    ],
                    _ => [0.0, 0.0],
                };
                let s = env.step(&a).expect("step");
                ret += s.reward;
                steps += 1;
                if s.done() {
                    break;
                }
                obs = s.obs;
            }
            returns.push(ret);
            *outcomes
                .entry(env.outcome().expect("ended").name())
                .or_insert(0) += 1;
        }
        let mean = returns.iter().sum::<f64>() / 100.0;
        let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / 100.0).sqrt();
        let above = returns.iter().filter(|&&r| r > 200.0).count();
        println!(
            "{policy}: mean {mean:.1} std {std:.1}, {above} above 200, mean length {:.1}, {outcomes:?}",
            steps as f64 / 100.0
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let episodes = load();
    let mut physics = LunarPhysics::default();
    if args.first().map(String::as_str) == Some("fit") {
        fit(&episodes);
        return;
    }
    if args.first().map(String::as_str) == Some("closed") {
        for kv in &args[1..] {
            set(&mut physics, kv);
        }
        closed_loop(&physics);
        return;
    }
    if args.first().map(String::as_str) == Some("trace") {
        let policy = &args[1];
        let seed: u64 = args[2].parse().expect("seed");
        for kv in &args[3..] {
            set(&mut physics, kv);
        }
        let e = episodes
            .iter()
            .find(|e| &e.policy == policy && e.seed == seed)
            .expect("no such episode");
        replay(e, &physics, true);
        return;
    }
    if args.first().map(String::as_str) == Some("grid") {
        // grid key=v1,v2,... key=...: every combination, one line each.
        let axes: Vec<(String, Vec<String>)> = args[1..]
            .iter()
            .map(|a| {
                let (k, vs) = a.split_once('=').expect("key=v1,v2");
                (k.to_string(), vs.split(',').map(str::to_string).collect())
            })
            .collect();
        let total: usize = axes.iter().map(|(_, v)| v.len()).product();
        for mut i in 0..total {
            let mut p = LunarPhysics::default();
            let mut label = Vec::new();
            for (k, vs) in &axes {
                let v = &vs[i % vs.len()];
                i /= vs.len();
                set(&mut p, &format!("{k}={v}"));
                label.push(format!("{k}={v}"));
            }
            let h = evaluate(&episodes, &p, false);
            println!("{} -> {}", label.join(" "), summary(&h));
        }
        return;
    }
    for kv in &args {
        set(&mut physics, kv);
    }
    let h = evaluate(&episodes, &physics, true);
    println!("{}", summary(&h));
}
