//! Cost of one rendered frame: drawing the scene (paths and glyph outlines), painting it
//! with tiny-skia, and a whole GIF per frame (painting, palette mapping, LZW), for a crane
//! episode of the scripted controller and a LunarLander episode of the heuristic.

use crane_rl::env::crane::{Crane, CraneConfig, Scripted};
use crane_rl::env::lunar::{heuristic, LunarConfig, LunarLander};
use crane_rl::env::{Env, ResetOptions};
use crane_rl::render::crane::CraneRecording;
use crane_rl::render::lunar::LunarRecording;
use crane_rl::render::{rasterise, render_episode, Format, Recording};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn crane_episode() -> CraneRecording {
    let cfg = CraneConfig::default();
    let mut env = Crane::new(cfg.clone()).unwrap();
    let mut ctl = Scripted::new(&cfg);
    let mut obs = env.reset(Some(2), &ResetOptions::default()).unwrap();
    let mut rec = CraneRecording::new(&env);
    loop {
        let s = env.step(&ctl.act(&obs)).unwrap();
        rec.record(&env, s.reward, &s.info.events);
        if s.done() {
            return rec;
        }
        obs = s.obs;
    }
}

fn lunar_episode() -> LunarRecording {
    let mut env = LunarLander::new(LunarConfig::default()).unwrap();
    let mut obs = env.reset(Some(2), &ResetOptions::default()).unwrap();
    let mut rec = LunarRecording::new(&env, &obs).unwrap();
    loop {
        let a = heuristic(&obs);
        let s = env.step(&a).unwrap();
        rec.record(&env, a, &s);
        if s.done() {
            return rec;
        }
        obs = s.obs;
    }
}

fn frames(c: &mut Criterion) {
    let crane = crane_episode();
    let lunar = lunar_episode();
    let mid = crane.frames.len() / 2;
    let mut g = c.benchmark_group("render");
    g.sample_size(20);
    g.throughput(Throughput::Elements(1));
    g.bench_function("crane_scene", |b| b.iter(|| crane.scene(mid)));
    let scene = crane.scene(mid);
    g.bench_function("crane_paint", |b| b.iter(|| rasterise(&scene).unwrap()));
    let lunar_scene = lunar.scenes(&[lunar.frames.len() / 2]).remove(0);
    g.bench_function("lunar_paint", |b| {
        b.iter(|| rasterise(&lunar_scene).unwrap())
    });
    // Whole GIFs, reported per frame.
    let every = 10;
    let n_crane = crane.frames.len().div_ceil(every) as u64;
    let n_lunar = lunar.frames.len().div_ceil(every) as u64;
    let (crane, lunar) = (Recording::Crane(crane), Recording::Lunar(lunar));
    g.throughput(Throughput::Elements(n_crane));
    g.bench_function("crane_gif_per_frame", |b| {
        b.iter(|| render_episode(&crane, Format::Gif, every).unwrap())
    });
    g.throughput(Throughput::Elements(n_lunar));
    g.bench_function("lunar_gif_per_frame", |b| {
        b.iter(|| render_episode(&lunar, Format::Gif, every).unwrap())
    });
    g.finish();
}

criterion_group!(benches, frames);
criterion_main!(benches);
