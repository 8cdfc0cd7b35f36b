//! Adam (Kingma & Ba) with `torch.optim.Adam`'s bias correction and eps placement (the rounding
//! order differs from torch's in the last bits), with its state exposed so a
//! checkpoint can save and restore it (candle-nn's AdamW can do neither, and defaults to weight
//! decay 0.01). No weight decay.

use crate::nn::wide::wide;
use std::sync::{Mutex, PoisonError};

use candle_core::{CpuStorage, InplaceOp1, Layout, Result, Var};

#[derive(Clone, Debug, PartialEq)]
pub struct Adam {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Steps taken so far.
    pub t: u64,
    /// First and second moments, one flat vector per parameter.
    pub m: Vec<Vec<f32>>,
    pub v: Vec<Vec<f32>>,
}

impl Adam {
    /// State for parameters of the given element counts; eps 1e-5 as in CleanRL and SB3's PPO.
    pub fn new(sizes: &[usize]) -> Self {
        Adam {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
            t: 0,
            m: sizes.iter().map(|&n| vec![0.0; n]).collect(),
            v: sizes.iter().map(|&n| vec![0.0; n]).collect(),
        }
    }

    /// One step: parameter k moves by its gradient `grads[k]`, scaled by `scale` (the gradient
    /// clipping's factor, 1 when none), at learning rate `lrs[k]`. Each parameter is updated in
    /// place, in one pass that also applies the scale (a separate clipping pass, a new buffer
    /// and `Var::set`'s copy were 4% of a crane-kumaraswamy run).
    pub fn step(
        &mut self,
        vars: &[&Var],
        grads: &[Vec<f32>],
        lrs: &[f64],
        scale: f32,
    ) -> Result<()> {
        self.t += 1;
        let t = self.t as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2_sqrt = (1.0 - self.beta2.powi(t)).sqrt();
        // As torch: the (1 - β) factors are formed in f64, then rounded once.
        let (b1, b2) = (self.beta1 as f32, self.beta2 as f32);
        let (c1, c2) = ((1.0 - self.beta1) as f32, (1.0 - self.beta2) as f32);
        for (k, var) in vars.iter().enumerate() {
            let n = var.elem_count();
            if [self.m[k].len(), self.v[k].len(), grads[k].len()] != [n; 3] {
                return Err(candle_core::Error::Msg(format!(
                    "adam: parameter {k} has {n} values, its moments {} and {}, its gradient {}",
                    self.m[k].len(),
                    self.v[k].len(),
                    grads[k].len()
                )));
            }
            let op = AdamOp {
                state: Mutex::new((&mut self.m[k], &mut self.v[k])),
                g: &grads[k],
                scale,
                betas: (b1, b2),
                one_minus_betas: (c1, c2),
                step_size: (lrs[k] / bc1) as f32,
                inv_bc2: (1.0 / bc2_sqrt) as f32,
                eps: self.eps as f32,
            };
            var.as_tensor().inplace_op1(&op)?;
        }
        Ok(())
    }
}

/// One parameter's Adam step, applied to the parameter's own storage.
struct AdamOp<'a> {
    /// The first and second moments (a lock because candle hands the op over by `&`).
    state: Mutex<(&'a mut Vec<f32>, &'a mut Vec<f32>)>,
    g: &'a [f32],
    scale: f32,
    betas: (f32, f32),
    one_minus_betas: (f32, f32),
    step_size: f32,
    inv_bc2: f32,
    eps: f32,
}

impl InplaceOp1 for AdamOp<'_> {
    fn name(&self) -> &'static str {
        "adam"
    }

    fn cpu_fwd(&self, storage: &mut CpuStorage, layout: &Layout) -> Result<()> {
        let w = match (storage, layout.contiguous_offsets()) {
            (CpuStorage::F32(v), Some((start, end))) if end - start == self.g.len() => {
                &mut v[start..end]
            }
            _ => {
                return Err(candle_core::Error::Msg(
                    "adam: a parameter is not a contiguous f32 tensor of its gradient's size"
                        .into(),
                ))
            }
        };
        let mut state = self.state.lock().unwrap_or_else(PoisonError::into_inner);
        let (m, v) = &mut *state;
        let (b1, b2) = self.betas;
        let (c1, c2) = self.one_minus_betas;
        let (scale, step_size, inv_bc2, eps) = (self.scale, self.step_size, self.inv_bc2, self.eps);
        // Zipped slices, not indices: without bounds checks the loop vectorises, as wide as
        // the processor allows (the same operations per element, so the same bits; it was
        // 9% of a crane-kumaraswamy run). A plain loop, so that it is inlined there.
        let moments = m.iter_mut().zip(v.iter_mut());
        wide(
            #[inline(always)]
            || {
                for ((w, (m, v)), &g) in w.iter_mut().zip(moments).zip(self.g) {
                    // torch's clip_grad_norm_ scales the gradient first; × 1 changes nothing.
                    let g = g * scale;
                    *m = b1 * *m + c1 * g;
                    *v = b2 * *v + c2 * g * g;
                    let denom = v.sqrt() * inv_bc2 + eps;
                    *w -= step_size * *m / denom;
                }
            },
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// On f(w) = w² from w = 1 at lr 0.1: the first step moves by lr·g/(|g| + eps) exactly
    /// (bias correction cancels), and 50 steps follow Kingma & Ba's Algorithm 1 written in its
    /// own form (bias-corrected m̂ and v̂), computed in f64.
    #[test]
    fn matches_algorithm_1_on_a_quadratic() {
        let w = Var::new(&[1.0f32], &Device::Cpu).unwrap();
        let mut adam = Adam::new(&[1]);
        let (lr, eps) = (0.1f64, 1e-5f64);
        let (mut rw, mut m, mut v) = (1.0f64, 0.0f64, 0.0f64);
        for t in 1..=50 {
            let x = w.to_vec1::<f32>().unwrap()[0];
            adam.step(&[&w], &[vec![2.0 * x]], &[lr], 1.0).unwrap();
            let g = 2.0 * rw;
            m = 0.9 * m + 0.1 * g;
            v = 0.999 * v + 0.001 * g * g;
            let m_hat = m / (1.0 - 0.9f64.powi(t));
            let v_hat = v / (1.0 - 0.999f64.powi(t));
            rw -= lr * m_hat / (v_hat.sqrt() + eps);
            let got = w.to_vec1::<f32>().unwrap()[0] as f64;
            if t == 1 {
                assert!(
                    (got - (1.0 - 0.1 * 2.0 / (2.0 + 1e-5))).abs() < 1e-7,
                    "{got}"
                );
            }
            assert!((got - rw).abs() < 1e-5, "step {t}: {got} vs {rw}");
        }
        assert_eq!(adam.t, 50);
    }

    /// The scale is the clipping's: a step with it is the step on the scaled gradient, bit for
    /// bit, on every parameter (here wider than a vector, with a ragged end).
    #[test]
    fn scale_is_applied_as_clipping_would() {
        let dev = Device::Cpu;
        let init: Vec<f32> = (0..37).map(|i| (i as f32 * 0.37).sin()).collect();
        let grads: Vec<Vec<f32>> = (0..3)
            .map(|t| (0..37).map(|i| ((i + t) as f32 * 1.3).cos()).collect())
            .collect();
        let (a, b) = (
            Var::new(init.as_slice(), &dev).unwrap(),
            Var::new(init.as_slice(), &dev).unwrap(),
        );
        let (mut adam_a, mut adam_b) = (Adam::new(&[37]), Adam::new(&[37]));
        for g in &grads {
            let scaled: Vec<f32> = g.iter().map(|x| x * 0.3).collect();
            adam_a
                .step(&[&a], std::slice::from_ref(g), &[1e-2], 0.3)
                .unwrap();
            adam_b.step(&[&b], &[scaled], &[1e-2], 1.0).unwrap();
        }
        let bits = |v: &Var| -> Vec<u32> {
            v.to_vec1::<f32>()
                .unwrap()
                .iter()
                .map(|x| x.to_bits())
                .collect()
        };
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(adam_a, adam_b);
        assert_ne!(a.to_vec1::<f32>().unwrap(), init);
    }
}
