//! Log-prob + entropy of each family, forward and forward+backward, at PPO batch sizes.
//! Run: `RAYON_NUM_THREADS=1 cargo bench --bench distributions`.

use std::time::Duration;

use candle_core::{Device, Tensor, Var};
use crane_rl::policy::{by_name, FAMILIES};
use crane_rl::rng::Rng;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

/// Action dimensions per sample: the crane's 4.
const DIM: usize = 4;

fn bench(c: &mut Criterion) {
    let dev = Device::Cpu;
    for &batch in &[64usize, 2048, 16384] {
        let mut group = c.benchmark_group(format!("logprob_entropy/batch{batch}"));
        group
            .sample_size(20)
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        for name in FAMILIES {
            let d = by_name(name).expect("registered family");
            let mut rng = Rng::seed_from(1);
            let n = batch * DIM;
            let p0: Vec<f64> = (0..n).map(|_| rng.uniform_range(-2.0, 2.0)).collect();
            let p1: Vec<f64> = (0..n).map(|_| rng.uniform_range(-2.0, 1.0)).collect();
            let (mut act, mut lat) = (vec![0.0; n], vec![0.0; n]);
            d.sample(&p0, &p1, &mut rng, &mut act, &mut lat);
            let v0 =
                Var::from_tensor(&Tensor::from_slice(&p0, (batch, DIM), &dev).unwrap()).unwrap();
            let v1 =
                Var::from_tensor(&Tensor::from_slice(&p1, (batch, DIM), &dev).unwrap()).unwrap();
            let latent = Tensor::from_slice(&lat, (batch, DIM), &dev).unwrap();
            let loss = || {
                let (lp, h) = d
                    .log_prob_and_entropy(v0.as_tensor(), v1.as_tensor(), &latent)
                    .unwrap();
                (lp.sum_all().unwrap() + h.sum_all().unwrap()).unwrap()
            };
            group.bench_function(BenchmarkId::new("forward", name), |b| b.iter(loss));
            group.bench_function(BenchmarkId::new("forward_backward", name), |b| {
                b.iter(|| loss().backward().unwrap())
            });
            // The squashed Gaussian's composed formulas, which training ran before its fused
            // kernel: the reference the kernel is tested against, timed beside it.
            if name == "gaussian" {
                let composed = || {
                    let (x0, x1) = (v0.as_tensor(), v1.as_tensor());
                    let lp = d.log_prob(x0, x1, &latent).unwrap();
                    let h = d.entropy(x0, x1).unwrap();
                    (lp.sum_all().unwrap() + h.sum_all().unwrap()).unwrap()
                };
                let id = "gaussian-composed";
                group.bench_function(BenchmarkId::new("forward", id), |b| b.iter(composed));
                group.bench_function(BenchmarkId::new("forward_backward", id), |b| {
                    b.iter(|| composed().backward().unwrap())
                });
            }
        }
        group.finish();
    }
}

/// The per-element kernels alone, without candle: what a fused op costs per element.
fn kernels(c: &mut Criterion) {
    use crane_rl::policy::beta::BetaKernel;
    use crane_rl::policy::fused::{all_on, values_on, Kernel, Path};
    use crane_rl::policy::gaussian::GaussianKernel;
    use crane_rl::policy::kumaraswamy::KumaraswamyKernel;
    use criterion::measurement::WallTime;
    use criterion::BenchmarkGroup;
    let n = 2048 * DIM;
    let mut rng = Rng::seed_from(2);
    let p0: Vec<f64> = (0..n).map(|_| rng.uniform_range(-2.0, 2.0)).collect();
    let p1: Vec<f64> = (0..n).map(|_| rng.uniform_range(-2.0, 1.0)).collect();
    let lat: Vec<f64> = (0..n).map(|_| -rng.uniform_open()).collect();
    let mut group = c.benchmark_group("kernel/elements8192");
    group
        .sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    fn run<K: Kernel>(p0: &[f64], p1: &[f64], lat: &[f64]) -> f64 {
        let mut acc = 0.0;
        for i in 0..p0.len() {
            let e = K::eval(p0[i], p1[i], lat[i]);
            acc += e.log_prob + e.entropy + e.d_log_prob[0] + e.d_entropy[1];
        }
        acc
    }
    group.bench_function("gaussian", |b| {
        b.iter(|| run::<GaussianKernel>(&p0, &p1, &lat))
    });
    group.bench_function("kumaraswamy", |b| {
        b.iter(|| run::<KumaraswamyKernel>(&p0, &p1, &lat))
    });
    group.bench_function("beta", |b| b.iter(|| run::<BetaKernel>(&p0, &p1, &lat)));
    // The batch loops the fused op runs, on the path it picks (the vectorised one for the
    // Kumaraswamy, eval element by element for the others): values alone (a forward pass
    // without gradients) and values with partials (one with).
    fn batch<K: Kernel>(group: &mut BenchmarkGroup<'_, WallTime>, name: &str, inputs: [&[f64]; 3]) {
        let [p0, p1, lat] = inputs;
        let n = p0.len();
        let path = Path::best::<K>();
        let (mut lp, mut en) = (vec![0.0; n], vec![0.0; n]);
        let mut d = vec![vec![0.0; n]; 4];
        group.bench_function(format!("values/{name}"), |b| {
            b.iter(|| values_on::<K>(path, p0, p1, lat, &mut lp, &mut en))
        });
        group.bench_function(format!("values_partials/{name}"), |b| {
            b.iter(|| {
                let [d0, d1, d2, d3] = &mut d[..] else {
                    unreachable!()
                };
                all_on::<K>(path, p0, p1, lat, &mut lp, &mut en, [d0, d1, d2, d3])
            })
        });
    }
    let inputs = [&p0[..], &p1[..], &lat[..]];
    batch::<GaussianKernel>(&mut group, "gaussian", inputs);
    batch::<KumaraswamyKernel>(&mut group, "kumaraswamy", inputs);
    batch::<BetaKernel>(&mut group, "beta", inputs);
    group.finish();
}

criterion_group!(benches, bench, kernels);
criterion_main!(benches);
