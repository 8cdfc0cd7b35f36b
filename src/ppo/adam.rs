//! Adam (Kingma & Ba) with `torch.optim.Adam`'s bias correction and eps placement (the rounding
//! order differs from torch's in the last bits), with its state exposed so a
//! checkpoint can save and restore it (candle-nn's AdamW can do neither, and defaults to weight
//! decay 0.01). No weight decay.

use crate::nn::wide::wide;
use candle_core::{CpuStorage, Result, Storage, Tensor, Var};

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

    /// One step: parameter k moves by its gradient `grads[k]` at learning rate `lrs[k]`.
    pub fn step(&mut self, vars: &[&Var], grads: &[Vec<f32>], lrs: &[f64]) -> Result<()> {
        self.t += 1;
        let t = self.t as i32;
        let bc1 = 1.0 - self.beta1.powi(t);
        let bc2_sqrt = (1.0 - self.beta2.powi(t)).sqrt();
        // As torch: the (1 - β) factors are formed in f64, then rounded once.
        let (b1, b2) = (self.beta1 as f32, self.beta2 as f32);
        let (c1, c2) = ((1.0 - self.beta1) as f32, (1.0 - self.beta2) as f32);
        for (k, var) in vars.iter().enumerate() {
            let step_size = (lrs[k] / bc1) as f32;
            let inv_bc2 = (1.0 / bc2_sqrt) as f32;
            let eps = self.eps as f32;
            // The parameter is read in place and the new values written once into the
            // buffer the variable takes (a copy out with `to_vec1` was 2% of a run).
            let (storage, layout) = var.storage_and_layout();
            let old = match (&*storage, layout.contiguous_offsets()) {
                (Storage::Cpu(CpuStorage::F32(v)), Some((start, end))) => &v[start..end],
                _ => {
                    return Err(candle_core::Error::Msg(
                        "adam: a parameter is not a contiguous f32 tensor on the CPU".into(),
                    ))
                }
            };
            if [self.m[k].len(), self.v[k].len(), grads[k].len()] != [old.len(); 3] {
                return Err(candle_core::Error::Msg(format!(
                    "adam: parameter {k} has {} values, its moments {} and {}, its gradient {}",
                    old.len(),
                    self.m[k].len(),
                    self.v[k].len(),
                    grads[k].len()
                )));
            }
            let mut w: Vec<f32> = Vec::with_capacity(old.len());
            // Zipped slices, not indices: without bounds checks the loop vectorises, as wide as
            // the processor allows (the same operations per element, so the same bits; it was
            // 9% of a crane-kumaraswamy run). A plain loop, so that it is inlined there.
            let moments = self.m[k].iter_mut().zip(self.v[k].iter_mut());
            let slots = w.spare_capacity_mut().iter_mut().zip(old);
            wide(
                #[inline(always)]
                || {
                    for (((slot, &w), (m, v)), &g) in slots.zip(moments).zip(&grads[k]) {
                        *m = b1 * *m + c1 * g;
                        *v = b2 * *v + c2 * g * g;
                        let denom = v.sqrt() * inv_bc2 + eps;
                        slot.write(w - step_size * *m / denom);
                    }
                },
            );
            // SAFETY: the loop above wrote all `old.len()` slots: the moments and the gradient
            // have that many values, checked before it (a shorter one would stop the zip early).
            unsafe { w.set_len(old.len()) };
            drop(storage);
            var.set(&Tensor::from_vec(w, var.shape(), var.device())?)?;
        }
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
            adam.step(&[&w], &[vec![2.0 * x]], &[lr]).unwrap();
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
}
