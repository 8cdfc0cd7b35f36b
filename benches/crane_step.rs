//! Crane steps per second: one environment, uniform random actions, resetting when an episode
//! ends (so resets are in the figure, as in training); default mode, then sway mode.

use std::hint::black_box;

use crane_rl::env::crane::{Crane, CraneConfig};
use crane_rl::env::{Env, ResetOptions};
use crane_rl::rng::Rng;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

const STEPS: u64 = 10_000;

fn crane_step(c: &mut Criterion) {
    bench_mode(c, "random_steps", CraneConfig::default());
    let sway = CraneConfig {
        sway: true,
        ..CraneConfig::default()
    };
    bench_mode(c, "sway_random_steps", sway);
}

fn bench_mode(c: &mut Criterion, name: &str, cfg: CraneConfig) {
    let mut env = Crane::new(cfg).expect("config is valid");
    let none = ResetOptions::default();
    let mut rng = Rng::seed_from(1);
    env.reset(Some(0), &none).expect("reset");
    let mut group = c.benchmark_group("crane");
    group.throughput(Throughput::Elements(STEPS));
    group.bench_function(name, |b| {
        b.iter(|| {
            for _ in 0..STEPS {
                let a: [f32; 4] = std::array::from_fn(|_| rng.uniform_range(-1.0, 1.0) as f32);
                let s = env.step(black_box(&a)).expect("step");
                if s.done() {
                    env.reset(None, &none).expect("reset");
                }
                black_box(s.reward);
            }
        })
    });
    group.finish();
}

criterion_group!(benches, crane_step);
criterion_main!(benches);
