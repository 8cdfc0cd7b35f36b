//! Steps per second of the lunar lander: one env, and a VecEnv of 16 inline and threaded.
//! Random actions, automatic reset, as in a PPO rollout.

use crane_rl::env::lunar::{LunarConfig, LunarLander};
use crane_rl::env::{Env, ResetOptions, VecEnv};
use crane_rl::rng::Rng;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn one_env(c: &mut Criterion) {
    let mut env = LunarLander::new(LunarConfig::default()).unwrap();
    let mut rng = Rng::seed_from(0);
    env.reset(Some(0), &ResetOptions::default()).unwrap();
    let mut g = c.benchmark_group("lunar");
    g.throughput(Throughput::Elements(1));
    g.bench_function("one_env_step", |b| {
        b.iter(|| {
            let a = [
                rng.uniform_range(-1.0, 1.0) as f32,
                rng.uniform_range(-1.0, 1.0) as f32,
            ];
            let s = env.step(&a).unwrap();
            if s.done() {
                env.reset(None, &ResetOptions::default()).unwrap();
            }
        })
    });
    for threads in [1, 2] {
        let envs: Vec<Box<dyn Env>> = (0..16)
            .map(|_| Box::new(LunarLander::new(LunarConfig::default()).unwrap()) as Box<dyn Env>)
            .collect();
        let mut v = VecEnv::new(envs, 0, threads).unwrap();
        let mut obs = vec![0.0; 16 * 8];
        v.reset(&mut obs).unwrap();
        let (mut r, mut te, mut tr) = (vec![0.0; 16], vec![false; 16], vec![false; 16]);
        let mut ends = Vec::new();
        let mut actions = vec![0.0f32; 32];
        g.throughput(Throughput::Elements(16));
        g.bench_function(format!("vec16_threads{threads}"), |b| {
            b.iter(|| {
                for a in actions.iter_mut() {
                    *a = rng.uniform_range(-1.0, 1.0) as f32;
                }
                ends.clear();
                v.step(&actions, &mut obs, &mut r, &mut te, &mut tr, &mut ends)
                    .unwrap();
            })
        });
    }
    g.finish();
}

criterion_group!(benches, one_env);
criterion_main!(benches);
