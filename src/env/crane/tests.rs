//! Episode-level tests of the crane environment. The collision tests pin a start and drive one
//! joint at full command; from rest that joint moves a·dt²/2, then 3·a·dt²/2, then v_max·dt per
//! step, so the step of first contact follows from the geometry by hand.

use std::f64::consts::FRAC_PI_4;

use super::*;
use crate::rng::Rng;

fn opts(start: Option<[f64; 4]>, goal: Option<[f64; 3]>) -> ResetOptions {
    let mut o = ResetOptions::default();
    if let Some(q) = start {
        o.values.insert("start".into(), q.to_vec());
    }
    if let Some(g) = goal {
        o.values.insert("goal".into(), g.to_vec());
    }
    o
}

const GOAL: [f64; 3] = [0.0, 3.0, 0.5];

/// Runs `action` until the episode ends or `max` steps; returns every step.
fn drive(env: &mut Crane, action: [f32; 4], max: usize) -> Vec<Step> {
    let mut steps = Vec::new();
    for _ in 0..max {
        let s = env.step(&action).unwrap();
        let done = s.done();
        steps.push(s);
        if done {
            break;
        }
    }
    steps
}

fn collision_at(cfg: CraneConfig, start: [f64; 4], action: [f32; 4]) -> (usize, Vec<String>) {
    let mut env = Crane::new(cfg).unwrap();
    // A goal away from every start used here, so no episode ends in success instead.
    env.reset(Some(0), &opts(Some(start), Some([-0.4, 2.6, 0.3])))
        .unwrap();
    let steps = drive(&mut env, action, 500);
    let last = steps.last().unwrap();
    assert!(last.terminated, "no collision in {} steps", steps.len());
    assert_eq!(last.info.metric("collision"), Some(1.0));
    assert!(
        last.reward <= -100.0 + 1.0,
        "collision penalty missing: {}",
        last.reward
    );
    (steps.len(), last.info.events.clone())
}

#[test]
fn crane_boom_hits_divider_at_low_luff() {
    // Boom at luff 0.1, L = 3: below the divider top (1.5 m) where it crosses the divider's
    // inner end (r = 1.8). Contact when 1.8 tan(π/4 - q0) ≤ 0.05 + 0.08, i.e.
    // q0 ≥ 0.7133; slew reaches 0.025·(n - 1) after step n: step 30 (0.725), not 29 (0.700).
    let (n, events) = collision_at(
        CraneConfig::default(),
        [0.0, 0.1, 1.0, 0.5],
        [1.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(n, 30);
    assert_eq!(events, ["collision:boom-divider"]);
}

#[test]
fn crane_clear_path_past_divider_at_high_luff() {
    let mut env = Crane::new(CraneConfig::default()).unwrap();
    env.reset(Some(0), &opts(Some([0.0, 0.7, 1.0, 0.5]), Some(GOAL)))
        .unwrap();
    let steps = drive(&mut env, [1.0, 0.0, 0.0, 0.0], 80);
    assert_eq!(steps.len(), 80);
    assert!(steps.iter().all(|s| !s.done() && s.info.events.is_empty()));
    assert!(env.joints()[0] > FRAC_PI_4 + 1.0, "slewed past the divider");
}

#[test]
fn crane_hook_hits_pen_wall() {
    // Hook at (0, 3, 0.5) inside the pen, slewing towards +x: it touches the east wall's inner
    // face (x = 0.8) when 3 cos q0 ≥ 0.7, i.e. after π/2 - q0 ≥ 0.2356: step 11 (0.25).
    let luff: f64 = 0.6;
    let start = [
        std::f64::consts::FRAC_PI_2,
        luff,
        3.0 / luff.cos() - 2.0,
        0.9 + 3.0 * luff.tan() - 0.5,
    ];
    let (n, events) = collision_at(CraneConfig::default(), start, [-1.0, 0.0, 0.0, 0.0]);
    assert_eq!(n, 11);
    assert_eq!(events, ["collision:hook-pen_wall_east"]);
}

#[test]
fn crane_hook_hits_ground() {
    // Tip at 0.9 + 3 sin 0.3; rope set so the hook is 0.70 m above touching (z = 0.1).
    // Hoist covers 0.04·(n - 1) after step n: step 19 (0.72), not 18 (0.68).
    let tip_z = 0.9 + 3.0 * 0.3f64.sin();
    let (n, events) = collision_at(
        CraneConfig::default(),
        [-0.5, 0.3, 1.0, tip_z - 0.1 - 0.70],
        [0.0, 0.0, 0.0, 1.0],
    );
    assert_eq!(n, 19);
    assert_eq!(events, ["collision:hook-ground"]);
}

#[test]
fn crane_rope_hits_turret() {
    // Luff 1.35 with the boom retracted puts the tip at radius 2 cos 1.35 = 0.438 < 0.5, over
    // the turret top (z = 0.9). A vertical rope ends at the hook centre, so with the real hook
    // the hook always touches first; with a hook smaller than the rope is thick (r 0.001) the
    // rope's end touches when the hook centre is 0.01 above the top, the hook only at 0.001.
    // From 1.225 m the hook is at 0.945 after step 8 and 0.905 after step 9: rope only.
    let tip_z = 0.9 + 2.0 * 1.35f64.sin();
    let start = [-0.5, 1.35, 0.0, tip_z - 1.225];
    let tiny_hook = CraneConfig {
        hook_radius: 0.001,
        ..CraneConfig::default()
    };
    let (n, events) = collision_at(tiny_hook, start, [0.0, 0.0, 0.0, 1.0]);
    assert_eq!(n, 9);
    assert_eq!(events, ["collision:rope-turret"]);
    // With the real hook (r 0.1) the hook touches at z = 1.0: 0.225 m, step 7 (0.24), not 6.
    let (n, events) = collision_at(CraneConfig::default(), start, [0.0, 0.0, 0.0, 1.0]);
    assert_eq!(n, 7);
    assert_eq!(events, ["collision:hook-turret"]);
}

#[test]
fn crane_no_tunnelling_through_thin_wall_at_coarse_dt() {
    // With dt = 0.5 s the hook jumps from x = 0.67 to x = 1.37 in one step, clean across the
    // east wall (x 0.8..0.9, plus the hook's 0.1): only the swept checks can see it. The hoist
    // is slowed (it does not move here) so the worst case fits the 64 checks a step may take.
    let mut cfg = CraneConfig {
        dt_s: 0.5,
        ..CraneConfig::default()
    };
    cfg.hoist.max_speed = 0.4;
    let luff: f64 = 0.6;
    let start = [
        std::f64::consts::FRAC_PI_2,
        luff,
        3.0 / luff.cos() - 2.0,
        0.9 + 3.0 * luff.tan() - 0.5,
    ];
    let (n, events) = collision_at(cfg, start, [-1.0, 0.0, 0.0, 0.0]);
    assert_eq!(n, 2);
    assert_eq!(events, ["collision:hook-pen_wall_east"]);
}

#[test]
fn crane_max_travel_per_step_is_bounded_by_the_substeps() {
    // At full speed on every joint with the boom fully out, one 0.05 s step moves the hook at
    // most 0.234 m (the bound), which takes 7 checks against the 0.036 m allowed between checks
    // (the edge-grazing bound, tighter than the 0.12 m face-crossing one).
    let mut env = Crane::new(CraneConfig::default()).unwrap();
    let cfg = env.config().clone();
    let mut rng = Rng::seed_from(5);
    let joints = cfg.joints();
    let mut worst: f64 = 0.0;
    for _ in 0..10_000 {
        let q: Joints =
            std::array::from_fn(|i| rng.uniform_range(joints[i].min + 0.1, joints[i].max - 0.1));
        let sign = |r: &mut Rng| if r.uniform() < 0.5 { -1.0 } else { 1.0 };
        let v: Joints = std::array::from_fn(|i| sign(&mut rng) * joints[i].max_speed);
        let a: Joints = std::array::from_fn(|i| v[i].signum());
        let m: [JointMotion; 4] =
            std::array::from_fn(|i| JointMotion::step(joints[i], q[i], v[i], a[i], cfg.dt_s));
        let before = forward(&cfg, &q);
        let after = forward(&cfg, &m.map(|m| m.q_new));
        let moved = kinematics::distance(&before.hook, &after.hook)
            .max(kinematics::distance(&before.tip, &after.tip));
        worst = worst.max(moved);
        let checks = env.substeps(&m);
        assert!(checks >= 2 && moved / checks as f64 <= (8.0f64 * 0.08 * 0.002).sqrt() + 1e-12);
    }
    assert!(worst < 0.234, "hook moved {worst} m in one step");
    assert!(
        worst > 0.12,
        "sampling should reach near-full speed: {worst}"
    );
    env.reset(Some(0), &ResetOptions::default()).unwrap();
}

#[test]
fn crane_limit_clamp_costs_one_per_step() {
    let mut env = Crane::new(CraneConfig::default()).unwrap();
    env.reset(Some(0), &opts(Some([-0.5, 0.5, 2.44, 1.0]), Some(GOAL)))
        .unwrap();
    // Telescope from 2.44 at full command: 2.44625, 2.465, 2.49, then 2.515 > 2.5 at step 4.
    let mut previous = env.distance();
    for step in 1..=6 {
        let a = if step <= 5 { 1.0 } else { 0.0 };
        let s = env.step(&[0.0, 0.0, a, 0.0]).unwrap();
        let progress = 10.0 * (previous - env.distance());
        previous = env.distance();
        let clamped = step == 4 || step == 5;
        let expected = progress + if clamped { -1.0 } else { 0.0 };
        assert!(
            (s.reward - expected).abs() < 1e-9,
            "step {step}: {}",
            s.reward
        );
        assert_eq!(s.info.events.contains(&"limit:q2".to_string()), clamped);
        if clamped {
            assert_eq!(env.joints()[2], 2.5);
            assert_eq!(env.joint_velocities()[2], 0.0);
        }
        assert!(!s.done());
    }
    let s = env.step(&[0.0; 4]).unwrap();
    assert_eq!(s.info.metric("limit_hits"), Some(2.0));
}

#[test]
fn crane_success_ends_episode_with_bonus() {
    let start = [-0.5, 0.5, 1.0, 1.0];
    let hook = forward(&CraneConfig::default(), &start).hook;
    let goal = [hook[0], hook[1], hook[2] - 0.25];
    let mut env = Crane::new(CraneConfig::default()).unwrap();
    env.reset(Some(0), &opts(Some(start), Some(goal))).unwrap();
    // Hoisting down closes 0.01, 0.03, 0.04, ... : d = 0.13 after step 4, 0.09 after step 5.
    let steps = drive(&mut env, [0.0, 0.0, 0.0, 1.0], 100);
    assert_eq!(steps.len(), 5);
    let last = steps.last().unwrap();
    assert!(last.terminated && !last.truncated);
    assert_eq!(last.info.metric("success"), Some(1.0));
    assert_eq!(last.info.events, ["success"]);
    assert!(
        (last.reward - (10.0 * 0.04 + 100.0)).abs() < 1e-9,
        "{}",
        last.reward
    );
    let total: f64 = steps.iter().map(|s| s.reward).sum();
    assert!((total - (10.0 * 0.16 + 100.0)).abs() < 1e-9);
    assert_eq!(env.step(&[0.0; 4]), Err(EnvError::StepAfterDone));
}

#[test]
fn crane_truncates_at_max_steps() {
    let cfg = CraneConfig {
        max_steps: 7,
        ..CraneConfig::default()
    };
    let mut env = Crane::new(cfg).unwrap();
    env.reset(Some(1), &ResetOptions::default()).unwrap();
    let steps = drive(&mut env, [0.0; 4], 100);
    assert_eq!(steps.len(), 7);
    assert!(steps[6].truncated && !steps[6].terminated);
    assert_eq!(steps[6].info.metric("time_s"), Some(7.0 * 0.05));
}

#[test]
fn crane_reset_options_are_validated() {
    let mut env = Crane::new(CraneConfig::default()).unwrap();
    assert_eq!(env.step(&[0.0; 4]), Err(EnvError::NotReset));
    let refused = |env: &mut Crane, o: ResetOptions, name: &str| match env.reset(Some(0), &o) {
        Err(EnvError::BadOption { name: n, .. }) => assert_eq!(n, name),
        other => panic!("expected BadOption({name}), got {other:?}"),
    };
    let mut unknown = ResetOptions::default();
    unknown.values.insert("goals".into(), vec![0.0; 3]);
    refused(&mut env, unknown, "goals");
    let mut short = ResetOptions::default();
    short.values.insert("start".into(), vec![0.0; 3]);
    refused(&mut env, short, "start");
    refused(
        &mut env,
        opts(Some([f64::NAN, 0.5, 1.0, 1.0]), None),
        "start",
    );
    refused(&mut env, opts(Some([0.0, 1.5, 1.0, 1.0]), None), "start");
    // Hook 1 m below the floor.
    refused(&mut env, opts(Some([0.0, 0.0, 0.0, 1.9]), None), "start");
    refused(&mut env, opts(None, Some([0.0, 6.0, 0.5])), "goal");
    refused(
        &mut env,
        opts(None, Some([0.0, f64::INFINITY, 0.5])),
        "goal",
    );
    env.reset(Some(0), &opts(Some([-0.5, 0.5, 1.0, 1.0]), Some(GOAL)))
        .unwrap();
    assert_eq!(env.joints(), [-0.5, 0.5, 1.0, 1.0]);
    assert_eq!(env.goal(), GOAL);
}

#[test]
fn crane_starts_and_goals_follow_the_spec() {
    let mut env = Crane::new(CraneConfig::default()).unwrap();
    let none = ResetOptions::default();
    for seed in 0..500 {
        env.reset(Some(seed), &none).unwrap();
        let h = env.hook();
        let (az, r) = (h[1].atan2(h[0]), h[0].hypot(h[1]));
        assert!(
            (-std::f64::consts::FRAC_PI_2 - 1e-9..=1e-9).contains(&az),
            "{az}"
        );
        assert!((2.2 - 1e-9..=4.0 + 1e-9).contains(&r), "{r}");
        assert!((0.3 - 1e-9..=2.5 + 1e-9).contains(&h[2]), "{}", h[2]);
        let g = env.goal();
        assert!(g[0].abs() <= 0.5 && (2.5..=3.5).contains(&g[1]) && (0.25..=0.7).contains(&g[2]));
        let mut contacts = Vec::new();
        env.world().contacts(&mut contacts);
        assert!(contacts.is_empty());
    }
}

fn rollout(env: &mut Crane, seed: u64, opts: &ResetOptions, n: usize) -> (Vec<Vec<f32>>, Vec<u64>) {
    let mut rng = Rng::seed_from(seed ^ 0xabc);
    let mut obs = vec![env.reset(Some(seed), opts).unwrap()];
    let mut rewards = Vec::new();
    for _ in 0..n {
        let a: Vec<f32> = (0..4)
            .map(|_| rng.uniform_range(-1.0, 1.0) as f32)
            .collect();
        let s = env.step(&a).unwrap();
        rewards.push(s.reward.to_bits());
        obs.push(s.obs.clone());
        if s.done() {
            break;
        }
    }
    (obs, rewards)
}

#[test]
fn crane_is_deterministic_and_pinning_one_keeps_the_other() {
    let none = ResetOptions::default();
    let mut a = Crane::new(CraneConfig::default()).unwrap();
    let mut b = Crane::new(CraneConfig::default()).unwrap();
    assert_eq!(
        rollout(&mut a, 11, &none, 300),
        rollout(&mut b, 11, &none, 300)
    );
    assert_ne!(
        rollout(&mut a, 11, &none, 5).0[0],
        rollout(&mut b, 12, &none, 5).0[0]
    );
    // reset(None) continues the stream: two fresh envs agree, and differ from reseeding.
    a.reset(Some(4), &none).unwrap();
    b.reset(Some(4), &none).unwrap();
    let (oa, ob) = (a.reset(None, &none).unwrap(), b.reset(None, &none).unwrap());
    assert_eq!(oa, ob);
    assert_ne!(oa, a.reset(Some(4), &none).unwrap());

    a.reset(Some(9), &none).unwrap();
    let (q, g) = (a.joints(), a.goal());
    a.reset(Some(9), &opts(Some([-0.5, 0.5, 1.0, 1.0]), None))
        .unwrap();
    assert_eq!(a.goal(), g, "pinning the start keeps the seed's goal");
    a.reset(Some(9), &opts(None, Some(GOAL))).unwrap();
    assert_eq!(a.joints(), q, "pinning the goal keeps the seed's start");
}

#[test]
fn crane_million_random_steps_stay_finite_inside_limits_and_bounds() {
    let cfg = CraneConfig {
        include_velocities: true,
        include_hook: true,
        ..CraneConfig::default()
    };
    let mut env = Crane::new(cfg).unwrap();
    assert_eq!(env.observation_space().dim(), 14);
    let mut rng = Rng::seed_from(2024);
    let joints: Vec<JointLimits> = env.config().joints().map(|j| j.clone()).to_vec();
    let none = ResetOptions::default();
    let (mut episodes, mut clamps) = (0u64, 0u64);
    env.reset(Some(0), &none).unwrap();
    let mut a = [0f32; 4];
    for i in 0..1_000_000u64 {
        // Hold each command for 20 steps, half of them bang-bang, so joints reach their limits.
        if i % 20 == 0 {
            for x in &mut a {
                let u = rng.uniform_range(-1.0, 1.0) as f32;
                *x = if rng.uniform() < 0.5 { u.signum() } else { u };
            }
        }
        let s = env.step(&a).unwrap();
        assert!(
            env.observation_space().contains(&s.obs),
            "step {i}: {:?}",
            s.obs
        );
        assert!(s.reward.is_finite());
        for (q, j) in env.joints().iter().zip(&joints) {
            assert!(q.is_finite() && *q >= j.min && *q <= j.max, "step {i}: {q}");
        }
        clamps += s
            .info
            .events
            .iter()
            .filter(|e| e.starts_with("limit:"))
            .count() as u64;
        assert_eq!(s.obs.len(), 14);
        if s.done() {
            episodes += 1;
            let obs = env.reset(None, &none).unwrap();
            assert!(env.observation_space().contains(&obs));
        }
    }
    assert!(episodes > 100, "episodes {episodes}");
    assert!(clamps > 1000, "limits exercised: {clamps}");
}

#[test]
fn crane_scripted_controller_meets_the_bar() {
    let cfg = CraneConfig::default();
    let mut env = Crane::new(cfg.clone()).unwrap();
    let mut ctl = Scripted::new(&cfg);
    let none = ResetOptions::default();
    let (mut successes, mut collisions, mut limit_hits) = (0, 0, 0.0);
    for seed in 0..100 {
        ctl.reset();
        let mut obs = env.reset(Some(seed), &none).unwrap();
        loop {
            let s = env.step(&ctl.act(&obs)).unwrap();
            if s.done() {
                successes += u32::from(s.info.metric("success") == Some(1.0));
                collisions += u32::from(s.info.metric("collision") == Some(1.0));
                limit_hits += s.info.metric("limit_hits").unwrap_or(f64::NAN);
                break;
            }
            obs = s.obs;
        }
    }
    assert!(successes >= 95, "scripted successes {successes}/100");
    assert_eq!(collisions, 0);
    assert_eq!(
        limit_hits, 0.0,
        "the controller keeps clear of the hard limits"
    );
}

fn sway_env() -> Crane {
    Crane::new(CraneConfig {
        sway: true,
        include_hook: true,
        ..CraneConfig::default()
    })
    .unwrap()
}

/// Hook offset from straight below the tip, and the tip-to-hook distance.
fn hang(env: &Crane) -> ([f64; 2], f64) {
    let (t, h) = (env.tip(), env.hook());
    ([h[0] - t[0], h[1] - t[1]], kinematics::distance(&t, &h))
}

#[test]
fn crane_sway_hook_hangs_still_at_rest_and_follows_the_hoist() {
    let mut env = sway_env();
    env.reset(Some(0), &opts(Some([-0.5, 0.6, 1.0, 1.5]), Some(GOAL)))
        .unwrap();
    for _ in 0..100 {
        assert!(!env.step(&[0.0; 4]).unwrap().done());
    }
    let (off, len) = hang(&env);
    assert!(off[0].hypot(off[1]) < 1e-3, "offset {off:?}");
    assert!((len - 1.5).abs() < 0.01, "rope {len}");
    drive(&mut env, [0.0, 0.0, 0.0, 1.0], 20);
    drive(&mut env, [0.0; 4], 20);
    let (_, len) = hang(&env);
    assert!(
        (len - env.joints()[3]).abs() < 0.01,
        "rope {len} vs q3 {}",
        env.joints()[3]
    );
}

#[test]
fn crane_sway_slewing_makes_the_hook_swing() {
    let mut env = sway_env();
    env.reset(Some(0), &opts(Some([-1.0, 0.6, 1.0, 1.5]), Some(GOAL)))
        .unwrap();
    drive(&mut env, [1.0, 0.0, 0.0, 0.0], 20);
    // Stop the slew; the load keeps swinging about the vertical under the tip.
    let mut offsets = Vec::new();
    for _ in 0..60 {
        assert!(!env.step(&[0.0; 4]).unwrap().done());
        let (off, _) = hang(&env);
        // Tangential component: along the slew direction at the tip's azimuth.
        let az = env.joints()[0];
        offsets.push(-off[0] * az.sin() + off[1] * az.cos());
    }
    let max = offsets.iter().cloned().fold(f64::MIN, f64::max);
    let min = offsets.iter().cloned().fold(f64::MAX, f64::min);
    assert!(max > 0.02 && min < -0.02, "swing {min}..{max}");
    // The observation carries the swinging hook.
    let obs = env.step(&[0.0; 4]).unwrap().obs;
    assert!((f64::from(obs[7]) * 5.0 - env.hook()[0]).abs() < 1e-5);
}

#[test]
fn crane_sway_is_deterministic_across_histories() {
    let none = ResetOptions::default();
    let (mut a, mut b) = (sway_env(), sway_env());
    rollout(&mut b, 3, &none, 200);
    assert_eq!(
        rollout(&mut a, 7, &none, 300),
        rollout(&mut b, 7, &none, 300)
    );
}

/// A config whose fastest motion needs more collision checks than one step may take is refused
/// when the environment is made, not run with the checks silently capped.
#[test]
fn a_config_needing_more_than_the_allowed_checks_is_refused() {
    // Default: 0.234 m of travel at most, 7 checks of 0.036 m.
    assert!(Crane::new(CraneConfig::default()).is_ok());
    let mut fast = CraneConfig::default();
    // Slew at 20 rad/s sweeps the ~4.6 m boom tip ~4.6 m in a step: about 130 checks.
    fast.slew.max_speed = 20.0;
    let err = Crane::new(fast).err().expect("refused").to_string();
    assert!(
        err.contains("collision checks") && err.contains("max_speed"),
        "{err}"
    );
    // Just under the limit is accepted: 64 checks of 0.036 m is 2.3 m per step.
    let mut edge = CraneConfig::default();
    edge.slew.max_speed = 9.0;
    assert!(Crane::new(edge).is_ok());
}

/// A sway-mode crane at rest at `q` whose hook hangs straight below the tip moving at
/// `velocity`, in the scene of `cfg`; the goal is out of the way.
fn swinging(cfg: CraneConfig, q: [f64; 4], velocity: Point) -> Crane {
    let mut env = Crane::new(cfg).unwrap();
    env.reset(Some(0), &opts(Some(q), Some([-0.4, 2.6, 0.3])))
        .unwrap();
    let c = env.config().clone();
    env.sway = Some(Sway::with_velocity(
        &env.tip(),
        &env.hook(),
        velocity,
        q[3],
        c.hook_radius as f32,
        sway::max_relative_speed(c.hoist.max),
    ));
    env
}

/// Where the swinging hook of [`swinging`] is at the ends of the first step's physics steps
/// (index 0: the start), with the crane at rest.
fn swing_points(cfg: &CraneConfig, q: [f64; 4], velocity: Point) -> Vec<Point> {
    let pose = forward(cfg, &q);
    let max = sway::max_relative_speed(cfg.hoist.max);
    let mut s = Sway::with_velocity(
        &pose.tip,
        &pose.hook,
        velocity,
        q[3],
        cfg.hook_radius as f32,
        max,
    );
    let h = cfg.dt_s / SWAY_SUBSTEPS as f64;
    let mut points = vec![s.hook()];
    points.extend((0..SWAY_SUBSTEPS).map(|_| s.advance(&pose.tip, q[3], h)));
    points
}

/// A swinging hook grazes the top edge of a 1 cm plate 3 mm deep, between two physics steps and
/// with the joints at rest. The checks follow the hook's own speed, so the step sees it, as the
/// default mode sees any graze deeper than 2 mm; checks only at the physics steps (all the
/// joints' speeds asked for) would not, since the hook is clear of the plate at every one.
#[test]
fn crane_sway_a_swinging_hook_grazing_an_edge_is_seen() {
    // Boom out and up, a 4 m rope: the hook hangs at z = 0.69 and swings at 6 m/s along the
    // slew direction, 0.075 m per physics step.
    let q = [-0.5, 1.0, 2.5, 4.0];
    let velocity = [6.0 * 0.5f64.sin(), 6.0 * 0.5f64.cos(), 0.0];
    let base = CraneConfig {
        sway: true,
        ..CraneConfig::default()
    };
    let p = swing_points(&base, q, velocity);
    let mid: Point = std::array::from_fn(|i| (p[1][i] + p[2][i]) / 2.0);
    let yaw = (p[2][1] - p[1][1]).atan2(p[2][0] - p[1][0]);
    let (half_t, half_w) = (0.005, 0.1);
    // A plate across the path from the ground to `top`, centred under the midpoint.
    let plate = |top: f64| ObstacleConfig {
        centre: [mid[0], mid[1], top / 2.0],
        half_extents: [half_t, half_w, top / 2.0],
        yaw,
    };
    let gap = |top: f64, x: &Point| {
        let (dx, dy) = (x[0] - mid[0], x[1] - mid[1]);
        let (along, across) = (
            dx * yaw.cos() + dy * yaw.sin(),
            -dx * yaw.sin() + dy * yaw.cos(),
        );
        let out = [
            (along.abs() - half_t).max(0.0),
            (across.abs() - half_w).max(0.0),
            (x[2] - top).max(0.0),
        ];
        (out[0] * out[0] + out[1] * out[1] + out[2] * out[2]).sqrt() - base.hook_radius
    };
    let top = mid[2] - base.hook_radius + 0.003;
    assert!((gap(top, &mid) + 0.003).abs() < 1e-9);
    for (k, x) in p.iter().enumerate() {
        assert!(
            gap(top, x) > 0.001,
            "clear at physics step {k}: {}",
            gap(top, x)
        );
    }
    let with_plate = |top: f64| CraneConfig {
        obstacles: vec![plate(top)],
        ..base.clone()
    };
    let mut env = swinging(with_plate(top), q, velocity);
    let s = env.step(&[0.0; 4]).unwrap();
    assert!(s.terminated, "the graze was missed");
    assert_eq!(s.info.events, ["collision:hook-obstacle_0"]);
    // Stopped between the two physics steps, where it first touched.
    let hook = env.hook();
    let (a, b) = (
        kinematics::distance(&p[1], &hook),
        kinematics::distance(&hook, &p[2]),
    );
    assert!(a > 0.0 && b > 0.0 && (a + b - kinematics::distance(&p[1], &p[2])).abs() < 1e-6);
    assert!(gap(top, &hook) <= 0.0 && gap(top, &hook) > -0.002);
    // The checks were sized by the swing: 6 m/s over 0.05 s in steps of at most 0.0126 m.
    assert_eq!(
        env.last_checks(),
        (6.0f64 * 0.05 / env.substep_travel).ceil() as usize
    );
    // 3 mm lower the plate is clear.
    let mut env = swinging(with_plate(top - 0.006), q, velocity);
    let s = env.step(&[0.0; 4]).unwrap();
    assert!(!s.done(), "{:?}", s.info.events);
}

/// Between two collision checks of a sway-mode step no point of the tip or the swinging hook
/// (so none of the rope between them) moves more than the check spacing, at random bang-bang
/// commands and with a hook thrown faster than its speed limit.
#[test]
fn crane_sway_checks_follow_the_hook() {
    let mut env = sway_env();
    let joints: Vec<JointLimits> = env.config().joints().map(|j| j.clone()).to_vec();
    let spacing = env.substep_travel;
    let mut rng = Rng::seed_from(8);
    env.reset(Some(3), &ResetOptions::default()).unwrap();
    let mut a = [0f32; 4];
    let (mut most, mut fastest_seen) = (0, 0.0f64);
    for i in 0..600 {
        if i % 15 == 0 {
            a = std::array::from_fn(|_| if rng.uniform() < 0.5 { -1.0 } else { 1.0 });
        }
        if i == 300 {
            // A hook thrown at 30 m/s: held to √(2 g · 5.5) = 10.4 m/s from the first physics
            // step on.
            let c = env.config().clone();
            env.sway = Some(Sway::with_velocity(
                &env.tip(),
                &env.hook(),
                [30.0, 0.0, 0.0],
                env.joints()[3],
                c.hook_radius as f32,
                sway::max_relative_speed(c.hoist.max),
            ));
        }
        let mut probe = env.clone();
        let motions: [JointMotion; 4] = std::array::from_fn(|j| {
            JointMotion::step(
                &joints[j],
                env.q[j],
                env.v[j],
                f64::from(a[j]),
                env.cfg.dt_s,
            )
        });
        let (swing, fastest) = probe.swing(&motions).unwrap();
        assert!(fastest <= 10.39 * (1.0 + 1e-6), "step {i}: {fastest} m/s");
        fastest_seen = fastest_seen.max(fastest);
        let n = probe.checks(&motions, fastest);
        most = most.max(n);
        let (mut tip, mut hook) = (probe.pose.tip, probe.pose.hook);
        for k in 1..=n {
            let q = probe.joints_at(&motions, k, n);
            let t = forward(&probe.cfg, &q).tip;
            let h = swing_hook(&swing, &t, k, n);
            let moved = kinematics::distance(&t, &tip).max(kinematics::distance(&h, &hook));
            assert!(
                moved <= spacing * (1.0 + 1e-6),
                "step {i} check {k}/{n}: {moved}"
            );
            (tip, hook) = (t, h);
        }
        if env.step(&a).unwrap().done() {
            env.reset(None, &ResetOptions::default()).unwrap();
        }
    }
    assert!(fastest_seen > 10.0, "the thrown hook: {fastest_seen} m/s");
    assert!(
        most <= MAX_SUBSTEPS && most > 40,
        "most checks in a step: {most}"
    );
}

/// The swing is the same however many collision checks a step takes: a thicker rope (coarser
/// checks, 0.0179 m apart instead of 0.0126 m) and a thinner boom leave every hook position bit
/// for bit as it was.
#[test]
fn crane_sway_the_swing_does_not_depend_on_the_checks() {
    let thin = CraneConfig {
        sway: true,
        include_hook: true,
        rope_radius: 0.02,
        boom_radius: 0.04,
        ..CraneConfig::default()
    };
    let (mut a, mut b) = (sway_env(), Crane::new(thin).unwrap());
    let start = opts(Some([-1.0, 0.6, 1.0, 1.5]), Some(GOAL));
    a.reset(Some(0), &start).unwrap();
    b.reset(Some(0), &start).unwrap();
    let mut differ = 0;
    for i in 0..80 {
        let act = if i < 20 {
            [1.0, 0.5, 0.0, -0.5]
        } else {
            [0.0; 4]
        };
        let (sa, sb) = (a.step(&act).unwrap(), b.step(&act).unwrap());
        assert!(!sa.done() && !sb.done(), "step {i}: {:?}", sa.info.events);
        assert_eq!(a.hook(), b.hook(), "step {i}");
        differ += usize::from(a.last_checks() != b.last_checks());
    }
    assert!(differ > 10, "the check counts differ in {differ} steps");
}

/// Sway mode sizes the worst case with the hook at its speed limit: a longer rope that the
/// default mode takes needs more than 64 checks a step there and is refused, naming it.
#[test]
fn crane_sway_a_config_whose_swing_needs_too_many_checks_is_refused() {
    let sway = |hoist_max: f64| {
        let mut c = CraneConfig {
            sway: true,
            ..CraneConfig::default()
        };
        c.hoist.max = hoist_max;
        c
    };
    // 5.5 m: 0.234 m for the joints + 10.39 · 0.05 for the hook over 0.0126 m: 60 checks.
    assert!(Crane::new(sway(5.5)).is_ok());
    // 7 m: 11.72 m/s, 65 checks.
    let err = Crane::new(sway(7.0)).err().expect("refused").to_string();
    assert!(
        err.contains("swinging hook") && err.contains("hoist.max") && err.contains("65"),
        "{err}"
    );
    assert!(Crane::new(CraneConfig {
        sway: false,
        ..sway(7.0)
    })
    .is_ok());
}

/// Sway mode replays under its own version, so its change leaves the default mode's
/// checkpoints resumable.
#[test]
fn crane_sway_has_its_own_replay_version() {
    let sway = CraneConfig {
        sway: true,
        ..CraneConfig::default()
    };
    assert_eq!(replay_version(&CraneConfig::default()), REPLAY_VERSION);
    assert_eq!(replay_version(&sway), SWAY_REPLAY_VERSION);
    assert_ne!(SWAY_REPLAY_VERSION, REPLAY_VERSION);
}
