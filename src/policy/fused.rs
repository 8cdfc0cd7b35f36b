//! Fused log-prob + entropy kernels: one pass over the elements computes both values, and the
//! backward pass applies their closed-form partial derivatives with respect to the raw heads.
//!
//! The families' tensor formulas (`log_prob`, `entropy`) compose a dozen to twenty candle ops
//! each, and every op walks the whole batch and allocates; PPO evaluates log-prob and entropy
//! together on every minibatch, so a family's [`ActionDistribution::log_prob_and_entropy`] may
//! run a [`Kernel`] instead. A family's kernel lives in the family's own file
//! (`KumaraswamyKernel` in `kumaraswamy.rs`); this file holds only the op that runs any kernel.
//! A family without one keeps the trait's default, its composed formulas, which stay the
//! readable reference the kernels are tested against.
//!
//! A kernel may also give a branch-free `lane` version of its `eval`; the batch loops here then
//! run it compiled for the widest SIMD the CPU has ([`Path`]), and redo with `eval` the
//! elements its `lane_ok` does not cover.
//!
//! [`ActionDistribution::log_prob_and_entropy`]: super::ActionDistribution::log_prob_and_entropy

use std::cell::Cell;
use std::sync::Mutex;

use crate::nn::dense::contiguous;
use crate::nn::gemm::Isa;
use crate::nn::wide::wide_on;
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor, D};

/// Log-prob and entropy of one element, with their partials with respect to the two raw heads.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Elem {
    pub log_prob: f64,
    pub entropy: f64,
    pub d_log_prob: [f64; 2],
    pub d_entropy: [f64; 2],
}

/// A family's per-element math in closed form.
pub trait Kernel: Copy + Send + Sync + 'static {
    const NAME: &'static str;
    fn eval(p0: f64, p1: f64, latent: f64) -> Elem;

    /// Whether [`Kernel::lane`] is a branch-free version of `eval` for the batch loops to
    /// vectorise (see [`Path`]); without one they call `eval` element by element.
    const VECTORISED: bool = false;

    /// `eval` without calls or data-dependent branches, so that a loop over it compiles to SIMD
    /// code; it must agree with `eval` (to a few ulp) wherever [`Kernel::lane_ok`] holds.
    #[inline(always)]
    fn lane(p0: f64, p1: f64, latent: f64) -> Elem {
        Self::eval(p0, p1, latent)
    }

    /// The inputs [`Kernel::lane`] covers; the batch loops redo the others with `eval`, so that
    /// special values (non-finite heads, latents at the ends) behave exactly as there.
    #[inline(always)]
    fn lane_ok(_p0: f64, _p1: f64, _latent: f64) -> bool {
        true
    }
}

/// How the batch loops run a kernel: `eval` element by element, or a vectorised kernel's
/// `lane` in a loop compiled for the baseline target (SSE2 on x86-64, 2 lanes), for AVX2 with
/// FMA (4 lanes) or for AVX-512 (8 lanes). [`Path::best`] picks the widest the CPU has, once
/// per call (the feature test is a cached load).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Path {
    Scalar,
    Portable,
    Avx2Fma,
    Avx512,
}

impl Path {
    /// Every path, narrowest first.
    pub const ALL: [Path; 4] = [Path::Scalar, Path::Portable, Path::Avx2Fma, Path::Avx512];

    /// Whether this CPU can run the path.
    pub fn available(self) -> bool {
        match self {
            Path::Scalar | Path::Portable => true,
            Path::Avx2Fma => Isa::Avx2Fma.supported(),
            Path::Avx512 => Isa::Avx512.supported(),
        }
    }

    /// The instruction set a vectorised path's loop is compiled for ([`wide_on`]); none for
    /// the scalar path.
    fn isa(self) -> Option<Isa> {
        match self {
            Path::Scalar => None,
            Path::Portable => Some(Isa::Portable),
            Path::Avx2Fma => Some(Isa::Avx2Fma),
            Path::Avx512 => Some(Isa::Avx512),
        }
    }

    /// The path the fused op takes for kernel K.
    pub fn best<K: Kernel>() -> Path {
        if !K::VECTORISED {
            return Path::Scalar;
        }
        [Path::Avx512, Path::Avx2Fma]
            .into_iter()
            .find(|p| p.available())
            .unwrap_or(Path::Portable)
    }
}

thread_local! {
    static FORCED: Cell<Option<Path>> = const { Cell::new(None) };
}

/// Runs `f` with the fused ops on this thread taking `path` instead of [`Path::best`]: for
/// benchmarks and tests that compare the paths through the whole op, backward included.
///
/// # Panics
/// If the path is not [`Path::available`] on this CPU.
pub fn with_path<R>(path: Path, f: impl FnOnce() -> R) -> R {
    assert!(path.available(), "{path:?} is not available on this CPU");
    let before = FORCED.replace(Some(path));
    let out = f();
    FORCED.set(before);
    out
}

/// The path the fused op takes for K on this thread.
fn chosen<K: Kernel>() -> Path {
    FORCED.get().unwrap_or_else(Path::best::<K>)
}

/// One element by `lane` or by `eval`: a direct call, which inlines where a function passed as
/// a value did not (its `Fn::call` shim stayed a call in the AVX loops).
#[inline(always)]
fn elem<K: Kernel, const LANE: bool>(p0: f64, p1: f64, latent: f64) -> Elem {
    if LANE {
        K::lane(p0, p1, latent)
    } else {
        K::eval(p0, p1, latent)
    }
}

/// The loop bodies, by `lane` or by `eval`; inlined into each compiled path ([`wide_on`]).
#[inline(always)]
fn values_loop<K: Kernel, const LANE: bool>(
    p0: &[f64],
    p1: &[f64],
    lat: &[f64],
    lp: &mut [f64],
    en: &mut [f64],
) {
    let n = p0.len();
    let (p1, lat, lp, en) = (&p1[..n], &lat[..n], &mut lp[..n], &mut en[..n]);
    for i in 0..n {
        let e = elem::<K, LANE>(p0[i], p1[i], lat[i]);
        lp[i] = e.log_prob;
        en[i] = e.entropy;
    }
}

/// Values and their partials: `d` is [∂lp/∂p0, ∂lp/∂p1, ∂H/∂p0, ∂H/∂p1], a column each.
#[inline(always)]
fn all_loop<K: Kernel, const LANE: bool>(
    p0: &[f64],
    p1: &[f64],
    lat: &[f64],
    lp: &mut [f64],
    en: &mut [f64],
    d: [&mut [f64]; 4],
) {
    let n = p0.len();
    let (p1, lat, lp, en) = (&p1[..n], &lat[..n], &mut lp[..n], &mut en[..n]);
    let [d0, d1, d2, d3] = d;
    let (d0, d1, d2, d3) = (&mut d0[..n], &mut d1[..n], &mut d2[..n], &mut d3[..n]);
    for i in 0..n {
        let e = elem::<K, LANE>(p0[i], p1[i], lat[i]);
        lp[i] = e.log_prob;
        en[i] = e.entropy;
        d0[i] = e.d_log_prob[0];
        d1[i] = e.d_log_prob[1];
        d2[i] = e.d_entropy[0];
        d3[i] = e.d_entropy[1];
    }
}

/// Log-probs and entropies of n elements (all slices of length n) on the given path.
///
/// # Panics
/// If the path is not [`Path::available`] on this CPU, or a slice is shorter than `p0`.
pub fn values_on<K: Kernel>(
    path: Path,
    p0: &[f64],
    p1: &[f64],
    lat: &[f64],
    lp: &mut [f64],
    en: &mut [f64],
) {
    assert!(path.available(), "{path:?} is not available on this CPU");
    let Some(isa) = path.isa() else {
        return values_loop::<K, false>(p0, p1, lat, lp, en);
    };
    wide_on(
        isa,
        #[inline(always)]
        || values_loop::<K, true>(p0, p1, lat, lp, en),
    );
    for i in 0..p0.len() {
        if !K::lane_ok(p0[i], p1[i], lat[i]) {
            let e = K::eval(p0[i], p1[i], lat[i]);
            lp[i] = e.log_prob;
            en[i] = e.entropy;
        }
    }
}

/// Log-probs, entropies and their partials with respect to the heads, of n elements on the
/// given path; `d` is [∂lp/∂p0, ∂lp/∂p1, ∂H/∂p0, ∂H/∂p1], a slice of length n each.
///
/// # Panics
/// As [`values_on`].
pub fn all_on<K: Kernel>(
    path: Path,
    p0: &[f64],
    p1: &[f64],
    lat: &[f64],
    lp: &mut [f64],
    en: &mut [f64],
    d: [&mut [f64]; 4],
) {
    assert!(path.available(), "{path:?} is not available on this CPU");
    let [d0, d1, d2, d3] = d;
    let Some(isa) = path.isa() else {
        return all_loop::<K, false>(p0, p1, lat, lp, en, [d0, d1, d2, d3]);
    };
    wide_on(
        isa,
        #[inline(always)]
        || {
            all_loop::<K, true>(
                p0,
                p1,
                lat,
                lp,
                en,
                [&mut *d0, &mut *d1, &mut *d2, &mut *d3],
            )
        },
    );
    for i in 0..p0.len() {
        if !K::lane_ok(p0[i], p1[i], lat[i]) {
            let e = K::eval(p0[i], p1[i], lat[i]);
            lp[i] = e.log_prob;
            en[i] = e.entropy;
            d0[i] = e.d_log_prob[0];
            d1[i] = e.d_log_prob[1];
            d2[i] = e.d_entropy[0];
            d3[i] = e.d_entropy[1];
        }
    }
}

/// The fused op: inputs (p0, p1, latent) of one shape, output `[2, ...shape]` holding the
/// log-probs then the entropies.
///
/// When the graph tracks gradients, the forward pass computes the partials with the values
/// (one pass over the elements, where the kernel shares most of the work between them) and
/// keeps them for the backward pass, which is then a multiply-add per element; `partials`
/// holds them as four columns of n, [∂lp/∂p0, ∂lp/∂p1, ∂H/∂p0, ∂H/∂p1].
struct Fused<K> {
    _kernel: K,
    partials: Option<Mutex<Vec<f64>>>,
}

/// The four partial columns of `d` (length 4n) as slices.
fn columns(d: &mut [f64]) -> [&mut [f64]; 4] {
    let n = d.len() / 4;
    let (a, rest) = d.split_at_mut(n);
    let (b, rest) = rest.split_at_mut(n);
    let (c, e) = rest.split_at_mut(n);
    [a, b, c, e]
}

impl<K: Kernel> CustomOp3 for Fused<K> {
    fn name(&self) -> &'static str {
        K::NAME
    }

    fn cpu_fwd(
        &self,
        s0: &CpuStorage,
        l0: &Layout,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (p0, p1, lat) = (
            contiguous::<f64>(s0, l0, K::NAME)?,
            contiguous::<f64>(s1, l1, K::NAME)?,
            contiguous::<f64>(s2, l2, K::NAME)?,
        );
        if p0.len() != p1.len() || p0.len() != lat.len() {
            return Err(candle_core::Error::ShapeMismatchBinaryOp {
                lhs: l0.shape().clone(),
                rhs: l2.shape().clone(),
                op: K::NAME,
            });
        }
        let n = p0.len();
        let mut out = vec![0.0; 2 * n];
        let (lp, en) = out.split_at_mut(n);
        match &self.partials {
            None => values_on::<K>(chosen::<K>(), p0, p1, lat, lp, en),
            Some(cache) => {
                let mut d = vec![0.0; 4 * n];
                all_on::<K>(chosen::<K>(), p0, p1, lat, lp, en, columns(&mut d));
                *cache.lock().unwrap_or_else(|e| e.into_inner()) = d;
            }
        }
        let mut dims = vec![2];
        dims.extend_from_slice(l0.shape().dims());
        Ok((CpuStorage::F64(out), Shape::from(dims)))
    }

    fn bwd(
        &self,
        p0: &Tensor,
        p1: &Tensor,
        lat: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = grad.flatten_all()?.to_vec1::<f64>()?;
        let n = g.len() / 2;
        let (g_lp, g_en) = g.split_at(n);
        let mut kept = self
            .partials
            .as_ref()
            .map(|m| std::mem::take(&mut *m.lock().unwrap_or_else(|e| e.into_inner())))
            .unwrap_or_default();
        if kept.len() != 4 * n {
            // Not kept by the forward pass: compute them again.
            let v0 = p0.flatten_all()?.to_vec1::<f64>()?;
            let v1 = p1.flatten_all()?.to_vec1::<f64>()?;
            let vl = lat.flatten_all()?.to_vec1::<f64>()?;
            let (mut lp, mut en) = (vec![0.0; n], vec![0.0; n]);
            kept = vec![0.0; 4 * n];
            all_on::<K>(
                chosen::<K>(),
                &v0,
                &v1,
                &vl,
                &mut lp,
                &mut en,
                columns(&mut kept),
            );
        }
        let [a, b, c, e] = columns(&mut kept);
        let (d0, d1): (Vec<f64>, Vec<f64>) = (
            (0..n).map(|i| g_lp[i] * a[i] + g_en[i] * c[i]).collect(),
            (0..n).map(|i| g_lp[i] * b[i] + g_en[i] * e[i]).collect(),
        );
        if let Some(m) = &self.partials {
            // Kept again for another backward pass through the same graph.
            *m.lock().unwrap_or_else(|e| e.into_inner()) = kept;
        }
        let dev = p0.device();
        Ok((
            Some(Tensor::from_vec(d0, p0.shape(), dev)?),
            Some(Tensor::from_vec(d1, p1.shape(), dev)?),
            None,
        ))
    }
}

/// Log-prob and entropy summed over the action dimensions (`[batch]` each), fused.
pub fn log_prob_and_entropy<K: Kernel>(
    kernel: K,
    p0: &Tensor,
    p1: &Tensor,
    latent: &Tensor,
) -> Result<(Tensor, Tensor)> {
    let tracked = p0.track_op() || p1.track_op() || latent.track_op();
    let op = Fused {
        _kernel: kernel,
        partials: tracked.then(|| Mutex::new(Vec::new())),
    };
    let both = p0
        .contiguous()?
        .apply_op3(&p1.contiguous()?, &latent.contiguous()?, op)?;
    // [2, batch, d] → sum over d → [2, batch]
    let summed = both.sum(D::Minus1)?;
    Ok((summed.get(0)?, summed.get(1)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::REGISTRY;
    use crate::rng::Rng;
    use candle_core::{Device, Var};

    /// The fused kernels give the composed formulas' values and gradients, on every path.
    #[test]
    fn fused_matches_composed_values_and_gradients() {
        for path in Path::ALL.into_iter().filter(|p| p.available()) {
            with_path(path, fused_matches_composed);
        }
    }

    fn fused_matches_composed() {
        let dev = Device::Cpu;
        let mut rng = Rng::seed_from(4);
        for family in REGISTRY {
            let (name, d) = (family.name, (family.make)());
            let (b, k) = (37, 3);
            let n = b * k;
            let p0: Vec<f64> = (0..n).map(|_| rng.uniform_range(-6.0, 6.0)).collect();
            let p1: Vec<f64> = (0..n).map(|_| rng.uniform_range(-4.0, 3.0)).collect();
            let (mut act, mut lat) = (vec![0.0; n], vec![0.0; n]);
            d.sample(&p0, &p1, &mut rng, &mut act, &mut lat);
            let v0 = Var::from_tensor(&Tensor::from_slice(&p0, (b, k), &dev).unwrap()).unwrap();
            let v1 = Var::from_tensor(&Tensor::from_slice(&p1, (b, k), &dev).unwrap()).unwrap();
            let latent = Tensor::from_slice(&lat, (b, k), &dev).unwrap();
            let w = Tensor::from_slice(
                &(0..b).map(|i| 0.3 + i as f64 * 0.1).collect::<Vec<_>>(),
                b,
                &dev,
            )
            .unwrap();
            let (x0, x1) = (v0.as_tensor(), v1.as_tensor());
            let composed = (
                d.log_prob(x0, x1, &latent).unwrap(),
                d.entropy(x0, x1).unwrap(),
            );
            let fused = d.log_prob_and_entropy(x0, x1, &latent).unwrap();
            let mut grads = Vec::new();
            for (lp, en) in [composed, fused] {
                let loss = ((&lp * &w).unwrap().sum_all().unwrap()
                    + (&en * 0.7).unwrap().sum_all().unwrap())
                .unwrap();
                let g = loss.backward().unwrap();
                let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f64>().unwrap();
                grads.push((
                    lp.to_vec1::<f64>().unwrap(),
                    en.to_vec1::<f64>().unwrap(),
                    flat(g.get(x0).unwrap()),
                    flat(g.get(x1).unwrap()),
                ));
            }
            let (c, f) = (&grads[0], &grads[1]);
            let close = |x: &[f64], y: &[f64], what: &str| {
                for (i, (a, b)) in x.iter().zip(y).enumerate() {
                    assert!(
                        (a - b).abs() <= 1e-10 * b.abs().max(1.0),
                        "{name} {what}[{i}]: {a} vs {b}"
                    );
                }
            };
            close(&f.0, &c.0, "log_prob");
            close(&f.1, &c.1, "entropy");
            close(&f.2, &c.2, "d/dp0");
            close(&f.3, &c.3, "d/dp1");
        }
    }
}
