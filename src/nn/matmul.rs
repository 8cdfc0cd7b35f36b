//! A small-matrix f32 matmul op for the policy networks.
//!
//! candle's CPU matmul goes through the `gemm` crate, whose per-call set-up cost dominates
//! PPO's minibatches of 64 rows (`cargo bench --bench ppo_update -- ops/` measures candle's
//! `matmul_64x8x64` and `matmul_64x64x64` beside this op's `small_matmul_*`). This op computes
//! `A·B` with a register-tiled loop (4 rows × 16 columns of C kept in registers while k runs)
//! that the compiler vectorises, using AVX2 when the processor has it. Its backward pass is two more products with this op.

use candle_core::{CpuStorage, CustomOp2, DType, Layout, Result, Shape, Tensor};

const MR: usize = 4;
const NR: usize = 16;

/// `A·B` for 2-D f32 tensors `[m, k]` and `[k, n]`.
pub fn matmul(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    a.apply_op2(b, MatMul)
}

struct MatMul;

/// A row-major copy of a 2-D strided view (or the slice itself when already contiguous).
pub(crate) fn to_row_major<'a>(v: &'a [f32], l: &Layout) -> Result<std::borrow::Cow<'a, [f32]>> {
    let dims = l.dims();
    if dims.len() != 2 {
        return Err(candle_core::Error::Msg(format!(
            "matmul wants 2-D tensors, got {dims:?}"
        )));
    }
    if let Some((s, e)) = l.contiguous_offsets() {
        return Ok(std::borrow::Cow::Borrowed(&v[s..e]));
    }
    let (r, c) = (dims[0], dims[1]);
    let (rs, cs) = (l.stride()[0], l.stride()[1]);
    let o = l.start_offset();
    let mut out = Vec::with_capacity(r * c);
    for i in 0..r {
        for j in 0..c {
            out.push(v[o + i * rs + j * cs]);
        }
    }
    Ok(std::borrow::Cow::Owned(out))
}

/// C = A·B with A packed in panels of MR rows and B in tiles of NR columns (zero-padded at the
/// ragged edges), so the inner loop is always the full MR×NR register tile.
#[inline(always)]
fn kernel(m: usize, n: usize, k: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    let tiles = n.div_ceil(NR);
    let mut bp = vec![0f32; tiles * k * NR];
    for t in 0..tiles {
        let (j0, cols) = (t * NR, NR.min(n - t * NR));
        for kk in 0..k {
            bp[(t * k + kk) * NR..][..cols].copy_from_slice(&b[kk * n + j0..][..cols]);
        }
    }
    let mut ap = vec![0f32; k * MR];
    for i0 in (0..m).step_by(MR) {
        let rows = MR.min(m - i0);
        for kk in 0..k {
            for r in 0..MR {
                ap[kk * MR + r] = if r < rows { a[(i0 + r) * k + kk] } else { 0.0 };
            }
        }
        for t in 0..tiles {
            let (j0, cols) = (t * NR, NR.min(n - t * NR));
            let mut acc = [[0f32; NR]; MR];
            for (a4, bt) in ap
                .chunks_exact(MR)
                .zip(bp[t * k * NR..][..k * NR].chunks_exact(NR))
            {
                for (row, &av) in acc.iter_mut().zip(a4) {
                    for (x, &y) in row.iter_mut().zip(bt) {
                        *x += av * y;
                    }
                }
            }
            for (r, row) in acc.iter().enumerate().take(rows) {
                c[(i0 + r) * n + j0..][..cols].copy_from_slice(&row[..cols]);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn kernel_avx2(m: usize, n: usize, k: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    kernel(m, n, k, a, b, c)
}

/// `C = A·B` for row-major `A [m, k]`, `B [k, n]`, `C [m, n]`. Every path sums the products in
/// the same order without fusing, so results do not depend on the processor. (A fused
/// multiply-add variant through `f32::mul_add` ran 10× slower here: it stayed a library call.)
pub(crate) fn gemm(m: usize, n: usize, k: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the processor has AVX2, checked just above.
            unsafe { kernel_avx2(m, n, k, a, b, c) };
            return;
        }
    }
    kernel(m, n, k, a, b, c)
}

/// The transpose of a row-major `[r, c]` matrix.
pub(crate) fn transpose(v: &[f32], r: usize, c: usize) -> Vec<f32> {
    let mut t = vec![0f32; r * c];
    for i in 0..r {
        for j in 0..c {
            t[j * r + i] = v[i * c + j];
        }
    }
    t
}

impl CustomOp2 for MatMul {
    fn name(&self) -> &'static str {
        "small_matmul"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (CpuStorage::F32(va), CpuStorage::F32(vb)) = (s1, s2) else {
            return Err(candle_core::Error::UnsupportedDTypeForOp(
                DType::F64,
                "small_matmul",
            ));
        };
        let a = to_row_major(va, l1)?;
        let b = to_row_major(vb, l2)?;
        let (m, k) = (l1.dims()[0], l1.dims()[1]);
        let (k2, n) = (l2.dims()[0], l2.dims()[1]);
        if k != k2 {
            return Err(candle_core::Error::ShapeMismatchBinaryOp {
                lhs: l1.shape().clone(),
                rhs: l2.shape().clone(),
                op: "small_matmul",
            });
        }
        let mut c = vec![0f32; m * n];
        gemm(m, n, k, &a, &b, &mut c);
        Ok((CpuStorage::F32(c), Shape::from((m, n))))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        Ok((Some(matmul(g, &b.t()?)?), Some(matmul(&a.t()?, g)?)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use candle_core::{Device, Var};

    fn random(r: usize, c: usize, rng: &mut Rng) -> Tensor {
        let v: Vec<f32> = (0..r * c).map(|_| rng.normal() as f32).collect();
        Tensor::from_vec(v, (r, c), &Device::Cpu).unwrap()
    }

    fn max_diff(x: &Tensor, y: &Tensor) -> f32 {
        (x - y)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    }

    /// Against candle's own matmul, on tile-aligned and ragged shapes, and through transposes.
    #[test]
    fn agrees_with_candle_forward_and_backward() {
        let mut rng = Rng::seed_from(8);
        for (m, k, n) in [
            (64, 8, 64),
            (64, 64, 2),
            (1, 64, 64),
            (7, 13, 33),
            (64, 64, 1),
            (128, 256, 256),
        ] {
            let a = random(m, k, &mut rng);
            let b = random(k, n, &mut rng);
            let tol = 1e-5 * k as f32;
            assert!(
                max_diff(&matmul(&a, &b).unwrap(), &a.matmul(&b).unwrap()) < tol,
                "{m}x{k}x{n}"
            );
            let bt = random(n, k, &mut rng);
            let want = a.matmul(&bt.t().unwrap()).unwrap();
            assert!(max_diff(&matmul(&a, &bt.t().unwrap()).unwrap(), &want) < tol);
            let (va, vb) = (Var::from_tensor(&a).unwrap(), Var::from_tensor(&b).unwrap());
            let w = random(m, n, &mut rng);
            let ours = (matmul(va.as_tensor(), vb.as_tensor()).unwrap() * &w)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            let theirs = (va.as_tensor().matmul(vb.as_tensor()).unwrap() * &w)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for v in [&va, &vb] {
                let d = max_diff(
                    ours.get(v.as_tensor()).unwrap(),
                    theirs.get(v.as_tensor()).unwrap(),
                );
                assert!(d < 1e-5 * (m.max(n).max(k)) as f32, "grad {m}x{k}x{n}: {d}");
            }
        }
        assert!(matmul(&random(2, 3, &mut rng), &random(4, 2, &mut rng)).is_err());
    }
}
