//! A small-matrix f32 matmul op for the policy networks.
//!
//! candle's CPU matmul goes through the `gemm` crate, whose per-call set-up cost dominates
//! PPO's minibatches of 64 rows (`cargo bench --bench ppo_update -- ops/` measures candle's
//! `matmul_64x8x64` and `matmul_64x64x64` beside this op's `small_matmul_*`). This op computes
//! `A·B` with [`super::gemm`] (register-tiled, AVX-512 or AVX2 + FMA chosen at run time). Its
//! backward pass is two more products with this op.

use candle_core::{CpuStorage, CustomOp2, DType, Layout, Result, Shape, Tensor};

use super::gemm::{gemm, View};

/// `A·B` for 2-D f32 tensors `[m, k]` and `[k, n]`.
pub fn matmul(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    a.apply_op2(b, MatMul)
}

struct MatMul;

/// A 2-D f32 tensor's storage as a strided view, without copying (transposes included).
pub(crate) fn view<'a>(v: &'a [f32], l: &Layout) -> Result<View<'a>> {
    let dims = l.dims();
    if dims.len() != 2 {
        return Err(candle_core::Error::Msg(format!(
            "matmul wants 2-D tensors, got {dims:?}"
        )));
    }
    Ok(View {
        data: &v[l.start_offset()..],
        rows: dims[0],
        cols: dims[1],
        rs: l.stride()[0],
        cs: l.stride()[1],
    })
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
        let (a, b) = (view(va, l1)?, view(vb, l2)?);
        let (m, n) = (a.rows, b.cols);
        if a.cols != b.rows {
            return Err(candle_core::Error::ShapeMismatchBinaryOp {
                lhs: l1.shape().clone(),
                rhs: l2.shape().clone(),
                op: "small_matmul",
            });
        }
        let mut c = vec![0f32; m * n];
        gemm(a, b, &mut c);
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
