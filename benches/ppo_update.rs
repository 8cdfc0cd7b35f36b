//! Where a PPO minibatch step spends its time: forward, backward, optimiser.
//! Run: `cargo bench --bench ppo_update`.

use std::time::Duration;

use candle_core::{DType, Device, Tensor, Var};
use crane_rl::nn::network::{Activation, ActorCritic, LogStd, NetSpec};
use crane_rl::policy::{by_name, ActionDistribution};
use crane_rl::ppo::Adam;
use crane_rl::rng::Rng;
use criterion::{criterion_group, criterion_main, Criterion};

fn bench(c: &mut Criterion) {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let mut g = c.benchmark_group("ppo_minibatch64_lunar_64x64");
    g.sample_size(30)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    let spec = NetSpec {
        obs_dim: 8,
        act_dim: 2,
        actor_hidden: vec![64, 64],
        critic_hidden: vec![64, 64],
        activation: Activation::Tanh,
        log_std: Some((LogStd::StateIndependent, 0.0)),
    };
    let mut rng = Rng::seed_from(0);
    let net = ActorCritic::new(spec, &mut rng).unwrap();
    let dist = by_name("gaussian").unwrap();
    let b = 64;
    let obs: Vec<f32> = (0..b * 8).map(|_| rng.normal() as f32).collect();
    let x = Tensor::from_vec(obs, (b, 8), &Device::Cpu).unwrap();
    let lat: Vec<f64> = (0..b * 2).map(|_| rng.normal()).collect();
    let latent = Tensor::from_vec(lat, (b, 2), &Device::Cpu).unwrap();
    let loss = |net: &ActorCritic, dist: &dyn ActionDistribution| {
        let h = net.actor(&x).unwrap();
        let (lp, en) = dist
            .log_prob_and_entropy(
                &h.p0.to_dtype(DType::F64).unwrap(),
                &h.p1.to_dtype(DType::F64).unwrap(),
                &latent,
            )
            .unwrap();
        let v = net
            .value(&x)
            .unwrap()
            .sqr()
            .unwrap()
            .mean_all()
            .unwrap()
            .to_dtype(DType::F64)
            .unwrap();
        ((lp.exp().unwrap().mean_all().unwrap() + en.mean_all().unwrap()).unwrap() + v).unwrap()
    };
    g.bench_function("actor", |bch| bch.iter(|| net.actor(&x).unwrap()));
    g.bench_function("critic", |bch| bch.iter(|| net.value(&x).unwrap()));
    let h = net.actor(&x).unwrap();
    let (p0, p1) = (
        h.p0.to_dtype(DType::F64).unwrap(),
        h.p1.to_dtype(DType::F64).unwrap(),
    );
    g.bench_function("dist_fused", |bch| {
        bch.iter(|| dist.log_prob_and_entropy(&p0, &p1, &latent).unwrap())
    });
    g.bench_function("forward", |bch| bch.iter(|| loss(&net, dist.as_ref())));
    // Back-propagation and the gradients in host vectors, as the learner takes them (the
    // dense layers leave theirs in sinks, the rest come from candle's store).
    g.bench_function("forward_backward", |bch| {
        bch.iter(|| net.params.gradients(&loss(&net, dist.as_ref())).unwrap())
    });
    let vars: Vec<&Var> = net.params.vars.iter().map(|(_, v)| v).collect();
    let sizes: Vec<usize> = vars.iter().map(|v| v.elem_count()).collect();
    let mut adam = Adam::new(&sizes);
    let grads: Vec<Vec<f32>> = sizes.iter().map(|&n| vec![1e-3; n]).collect();
    let lrs = vec![1e-4; vars.len()];
    g.bench_function("adam_step", |bch| {
        bch.iter(|| adam.step(&vars, &grads, &lrs, 1.0).unwrap())
    });
    g.finish();
}

fn ops(c: &mut Criterion) {
    let mut g = c.benchmark_group("ops");
    g.sample_size(30)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    let dev = Device::Cpu;
    let a = Tensor::ones((64, 64), DType::F32, &dev).unwrap();
    let w = Tensor::ones((64, 64), DType::F32, &dev).unwrap();
    let b = Tensor::ones(64, DType::F32, &dev).unwrap();
    g.bench_function("matmul_64x64x64", |x| x.iter(|| a.matmul(&w).unwrap()));
    let x8 = Tensor::ones((64, 8), DType::F32, &dev).unwrap();
    let w8 = Tensor::ones((8, 64), DType::F32, &dev).unwrap();
    let w2 = Tensor::ones((64, 2), DType::F32, &dev).unwrap();
    let wv = Var::ones((64, 64), DType::F32, &dev).unwrap();
    g.bench_function("matmul_64x8x64", |x| x.iter(|| x8.matmul(&w8).unwrap()));
    g.bench_function("matmul_64x64x2", |x| x.iter(|| a.matmul(&w2).unwrap()));
    g.bench_function("small_matmul_64x64x64", |x| {
        x.iter(|| crane_rl::nn::matmul::matmul(&a, &w).unwrap())
    });
    g.bench_function("small_matmul_64x8x64", |x| {
        x.iter(|| crane_rl::nn::matmul::matmul(&x8, &w8).unwrap())
    });
    g.bench_function("matmul_var", |x| {
        x.iter(|| a.matmul(wv.as_tensor()).unwrap())
    });
    g.bench_function("broadcast_add", |x| x.iter(|| a.broadcast_add(&b).unwrap()));
    g.bench_function("fast_tanh", |x| {
        x.iter(|| crane_rl::nn::ops::tanh(&a).unwrap())
    });
    g.bench_function("to_f64", |x| x.iter(|| a.to_dtype(DType::F64).unwrap()));
    g.bench_function("add", |x| x.iter(|| (&a + &w).unwrap()));
    g.finish();
}

criterion_group!(benches, ops, bench);
criterion_main!(benches);
