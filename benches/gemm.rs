//! The dense layers' products against one core's peak.
//! Run: `cargo bench --bench gemm` (on an idle machine; one thread).
//!
//! The peak is computed, not assumed: vector width (16 f32 lanes with AVX-512, 8 with AVX2) ×
//! 2 flops per fused multiply-add × the measured rate of independent vector FMAs (FMA units ×
//! the clock the core really runs them at). The nominal clock (`cpu MHz` of /proc/cpuinfo) is
//! printed beside it: FMAs per nominal cycle above 2 mean the core runs faster than nominal.
//! Then, at the shapes the shipped configs use, each path of `crane_rl::nn::gemm`, the `gemm`
//! crate (what candle's matmul calls) and `matrixmultiply`; one dense layer's forward and
//! backward as `nn::stack` runs each layer in training (packing, bias, tanh, db and the
//! recycled buffers included); and each shipped config's actor and critic at its minibatch
//! size as the learner runs them, through candle's graph and backward pass.

use std::hint::black_box;
use std::time::{Duration, Instant};

use candle_core::{Device, Tensor};
use crane_rl::nn::dense::{self, Act};
use crane_rl::nn::gemm::{gemm_on, Isa, View};
use crane_rl::nn::network::{ActorCritic, LogStd};
use crane_rl::rng::Rng;

/// Seconds per call: the fastest of 15 samples of about 30 ms each. This machine's cores are
/// shared, so a sample is only ever slowed by others; the fastest is the least disturbed (the
/// median moved by a third between two runs a minute apart).
fn time(mut f: impl FnMut()) -> f64 {
    let t0 = Instant::now();
    let mut calls = 0u64;
    while t0.elapsed() < Duration::from_millis(30) {
        f();
        calls += 1;
    }
    let per_sample = calls.max(1);
    let samples: Vec<f64> = (0..15)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..per_sample {
                f();
            }
            t.elapsed().as_secs_f64() / per_sample as f64
        })
        .collect();
    samples.into_iter().fold(f64::INFINITY, f64::min)
}

fn clock_ghz() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("cpu MHz"))?;
    let mhz: f64 = line.split(':').nth(1)?.trim().parse().ok()?;
    Some(mhz / 1000.0)
}

/// Vector FMAs per second when nothing waits on anything: independent accumulators, enough to
/// cover two FMA units' 4-cycle latency (8) twice, few enough to stay in registers (16 zmm of
/// 32, 12 ymm of 16; 24 zmm spilled ten accumulators to the stack and measured 1–2 G/s).
///
/// Every accumulator reaches the result, and each starts from its own value hidden from the
/// compiler. Until 2026-12-18 the AVX2 probe stored its twelve accumulators one over the other
/// and kept only the last: LLVM dropped the other eleven chains, and the probe read 12 FMAs per
/// FMA latency, 2.4 times an AMD EPYC's real rate (the AVX-512 probe reduced all sixteen and
/// was right).
#[cfg(target_arch = "x86_64")]
fn fma_per_s(isa: Isa) -> f64 {
    use std::arch::x86_64::*;
    const ITERS: usize = 2_000_000;
    let starts: [f32; 16] = black_box(std::array::from_fn(|i| 1.0 + i as f32 / 64.0));
    #[target_feature(enable = "avx512f")]
    unsafe fn zmm(n: usize, starts: &[f32; 16]) -> f32 {
        let mut acc: [__m512; 16] = std::array::from_fn(|i| _mm512_set1_ps(starts[i]));
        let (x, y) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
        for _ in 0..n {
            for a in acc.iter_mut() {
                *a = _mm512_fmadd_ps(*a, x, y);
            }
        }
        acc.iter().map(|&a| _mm512_reduce_add_ps(a)).sum()
    }
    #[target_feature(enable = "avx2,fma")]
    unsafe fn ymm(n: usize, starts: &[f32; 16]) -> f32 {
        let mut acc: [__m256; 12] = std::array::from_fn(|i| _mm256_set1_ps(starts[i]));
        let (x, y) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
        for _ in 0..n {
            for a in acc.iter_mut() {
                *a = _mm256_fmadd_ps(*a, x, y);
            }
        }
        let (mut out, mut sum) = ([0f32; 8], 0.0);
        for a in acc {
            _mm256_storeu_ps(out.as_mut_ptr(), a);
            sum += out.iter().sum::<f32>();
        }
        sum
    }
    type Probe = fn(usize, &[f32; 16]) -> f32;
    let (per_iter, run): (f64, Probe) = match isa {
        // SAFETY: only called for paths `Isa::available` lists.
        Isa::Avx512 => (16.0, |n, s| unsafe { zmm(n, s) }),
        Isa::Avx2Fma => (12.0, |n, s| unsafe { ymm(n, s) }),
        Isa::Portable => return 0.0,
    };
    let s = time(|| {
        black_box(run(black_box(ITERS / 20), &starts));
    });
    per_iter * (ITERS / 20) as f64 / s
}

#[cfg(not(target_arch = "x86_64"))]
fn fma_per_s(_: Isa) -> f64 {
    0.0
}

fn random(len: usize, rng: &mut Rng) -> Vec<f32> {
    (0..len).map(|_| rng.normal() as f32).collect()
}

/// `(batch, in, out)` of the shipped configs' layers (crane: 16 inputs; LunarLander: 8), and
/// two heads: crane-kumaraswamy's actor (8 outputs, two per action) and a critic's value.
const SHAPES: [(usize, usize, usize); 11] = [
    (64, 8, 64),
    (64, 64, 64),
    (256, 16, 128),
    (256, 128, 128),
    (256, 16, 256),
    (256, 256, 256),
    (256, 256, 512),
    (256, 512, 512),
    (16, 256, 256),
    (64, 256, 8),
    (64, 128, 1),
];

fn main() {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let ghz = clock_ghz().unwrap_or(f64::NAN);
    let best = Isa::detected();
    println!(
        "clock {ghz:.3} GHz (/proc/cpuinfo), detected path {}",
        best.name()
    );
    let mut peak = f64::NAN;
    for isa in Isa::available() {
        if isa == Isa::Portable {
            continue;
        }
        let per_s = fma_per_s(isa);
        // The measured throughput is the peak used below: the nominal clock of /proc/cpuinfo
        // is not the clock the core runs vector code at (turbo, AVX-512 licences), so
        // "units × nominal clock" is printed beside it as a cross-check only.
        let p = isa.lanes() as f64 * 2.0 * per_s / 1e9;
        println!(
            "{}: {:.2} G vector FMA/s measured = {:.2} per nominal cycle; peak {} lanes x 2 x {:.2} G/s = {p:.1} GFLOP/s",
            isa.name(),
            per_s / 1e9,
            per_s / (ghz * 1e9),
            isa.lanes(),
            per_s / 1e9
        );
        if isa == best {
            peak = p;
        }
    }
    let mut rng = Rng::seed_from(1);
    println!("\nproduct C[m,n] = A[m,k]·B[k,n], GFLOP/s (fraction of the {peak:.1} GFLOP/s peak)");
    println!(
        "| m×k×n | ours ({}) | ours, each path | gemm crate | matrixmultiply |",
        best.name()
    );
    println!("|---|---|---|---|---|");
    for (m, k, n) in SHAPES {
        let (a, b) = (random(m * k, &mut rng), random(k * n, &mut rng));
        let mut c = vec![0f32; m * n];
        let flops = 2.0 * (m * k * n) as f64;
        let gf = |s: f64| flops / s / 1e9;
        let paths: Vec<String> = Isa::available()
            .into_iter()
            .map(|isa| {
                let s = time(|| gemm_on(isa, View::rows(&a, m, k), View::rows(&b, k, n), &mut c));
                format!("{} {:.1}", isa.name(), gf(s))
            })
            .collect();
        let ours = gf(time(|| {
            gemm_on(best, View::rows(&a, m, k), View::rows(&b, k, n), &mut c)
        }));
        let crate_gemm = gf(time(|| unsafe {
            // SAFETY: row-major buffers of the sizes given.
            gemm::gemm(
                m,
                n,
                k,
                c.as_mut_ptr(),
                1,
                n as isize,
                false,
                a.as_ptr(),
                1,
                k as isize,
                b.as_ptr(),
                1,
                n as isize,
                0.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            )
        }));
        let mm = gf(time(|| unsafe {
            // SAFETY: as above.
            matrixmultiply::sgemm(
                m,
                k,
                n,
                1.0,
                a.as_ptr(),
                k as isize,
                1,
                b.as_ptr(),
                n as isize,
                1,
                0.0,
                c.as_mut_ptr(),
                n as isize,
                1,
            )
        }));
        println!(
            "| {m}×{k}×{n} | {ours:.1} ({:.0}%) | {} | {crate_gemm:.1} | {mm:.1} |",
            100.0 * ours / peak,
            paths.join(", ")
        );
    }
    layers(&SHAPES, peak, &mut rng);
    networks(peak, &mut rng);
}

/// One dense layer as `nn::stack` runs it inside training: the forward pass, then the backward
/// pass (dW and db, and dx except for a first layer), the activations' buffers recycled as the
/// stack recycles them. A shape with at most 16 inputs is a first layer (no dx: the
/// observations are not tracked) and one with at most 8 outputs a head (affine); the rest are
/// tanh layers. Flops: 2·m·k·n per product. (The stack's +0 pass over a handed-on dx, one
/// vector-wide pass, is left out.)
fn layers(shapes: &[(usize, usize, usize)], peak: f64, rng: &mut Rng) {
    println!("\none dense layer as nn::stack runs it, GFLOP/s (fraction of peak)");
    println!("| batch×in×out | layer | forward | forward + backward |");
    println!("|---|---|---|---|");
    for &(m, k, n) in shapes {
        let (first, head) = (k <= 16, n <= 8);
        let act = if head { Act::Identity } else { Act::Tanh };
        let (x, w, b) = (random(m * k, rng), random(k * n, rng), random(n, rng));
        let g = random(m * n, rng);
        let (xv, wv) = (View::rows(&x, m, k), View::rows(&w, k, n));
        let (mut dz, mut dw) = (vec![0f32; m * n], vec![0f32; k * n]);
        let fwd = time(|| dense::give_back(black_box(dense::forward(xv, wv, &b, act))));
        let both = time(|| {
            let y = dense::forward(xv, wv, &b, act);
            dz.copy_from_slice(&g);
            let (dx, db) = dense::backward(xv, wv, &y, act, &mut dz, !first, &mut dw);
            dense::give_back(y);
            dx.into_iter().for_each(dense::give_back);
            black_box(db);
        });
        let flops = 2.0 * (m * k * n) as f64;
        let products = if first { 2.0 } else { 3.0 };
        let pct = |gf: f64| 100.0 * gf / peak;
        let (f, fb) = (flops / fwd / 1e9, products * flops / both / 1e9);
        let what = match (first, head) {
            (true, true) => "first, affine, no dx",
            (true, false) => "first, tanh, no dx",
            (false, true) => "head, affine",
            (false, false) => "tanh",
        };
        println!(
            "| {m}×{k}×{n} | {what} | {f:.1} ({:.0}%) | {fb:.1} ({:.0}%) |",
            pct(f),
            pct(fb)
        );
    }
}

/// Each shipped config's actor and critic at its minibatch size, forward and backward as the
/// learner runs them: one `nn::stack` op per network, candle's backward pass from a scalar,
/// the weights' gradients taken from their sinks and handed back. Flops count the products
/// only (the first layer has no dx), so everything else (tanh, candle's graph and backward
/// pass, the narrow heads' poor use of the vector width) shows as a lower rate.
fn networks(peak: f64, rng: &mut Rng) {
    println!("\nthe shipped configs' networks, forward + backward as training runs them (candle graph included), GFLOP/s (fraction of peak)");
    println!("| config | batch | actor | critic | both (one loss) |");
    println!("|---|---|---|---|---|");
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut files: Vec<_> = ["", "bench"]
        .iter()
        .filter_map(|sub| std::fs::read_dir(dir.join(sub)).ok())
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    for path in files {
        let cfg = match crane_rl::config::load(&path, &[]) {
            Ok(cfg) => cfg,
            Err(e) => {
                eprintln!("skipped {}: {e}", path.display());
                continue;
            }
        };
        let spec = crane_rl::run::network_of(&cfg).expect("the config's environment");
        let m = cfg.ppo.batch_size;
        let net = ActorCritic::new(spec.clone(), rng).unwrap();
        let obs = random(m * spec.obs_dim, rng);
        let x = Tensor::from_vec(obs, (m, spec.obs_dim), &Device::Cpu).unwrap();
        let step = |loss: Tensor| {
            let g = net.params.gradients(&loss).unwrap();
            net.params.recycle(g);
        };
        let actor_loss = || {
            let h = net.actor(&x).unwrap();
            (h.p0.sum_all().unwrap() + h.p1.sum_all().unwrap()).unwrap()
        };
        let critic_loss = || net.value(&x).unwrap().sum_all().unwrap();
        // Alone, each also fills zeros for the other network's gradients (1–3% here); the
        // learner's one loss over both does not, and neither does the "both" column.
        let actor = time(|| step(actor_loss()));
        let critic = time(|| step(critic_loss()));
        let both = time(|| step((actor_loss() + critic_loss()).unwrap()));
        // Two heads unless ln σ is a state-independent parameter.
        let heads = match spec.log_std {
            Some((LogStd::StateIndependent, _)) => 1,
            _ => 2,
        } * spec.act_dim;
        let fa = flops(spec.obs_dim, &spec.actor_hidden, heads, m);
        let fc = flops(spec.obs_dim, &spec.critic_hidden, 1, m);
        let gf = |f: f64, s: f64| f / s / 1e9;
        let cell = |g: f64| format!("{g:.1} ({:.0}%)", 100.0 * g / peak);
        println!(
            "| {} | {m} | {} {} | {} {} | {} |",
            path.strip_prefix(&dir).unwrap_or(&path).display(),
            fmt_widths(spec.obs_dim, &spec.actor_hidden, heads),
            cell(gf(fa, actor)),
            fmt_widths(spec.obs_dim, &spec.critic_hidden, 1),
            cell(gf(fc, critic)),
            cell(gf(fa + fc, both)),
        );
    }
}

/// The products' flops of one forward and backward pass of an MLP `inputs → hidden → out`
/// over `m` rows: forward and dW for every layer, dx for all but the first.
fn flops(inputs: usize, hidden: &[usize], out: usize, m: usize) -> f64 {
    let widths: Vec<usize> = std::iter::once(inputs)
        .chain(hidden.iter().copied())
        .chain([out])
        .collect();
    widths
        .windows(2)
        .enumerate()
        .map(|(i, w)| (if i == 0 { 2.0 } else { 3.0 }) * 2.0 * (m * w[0] * w[1]) as f64)
        .sum()
}

fn fmt_widths(inputs: usize, hidden: &[usize], out: usize) -> String {
    let mut w = vec![inputs.to_string()];
    w.extend(hidden.iter().map(usize::to_string));
    w.push(out.to_string());
    w.join("-")
}
