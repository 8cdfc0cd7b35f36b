//! Element-wise loops compiled for the widest vector registers the processor has.
//!
//! The binary targets baseline x86-64 (SSE2), so a loop the compiler vectorises runs 4 f32
//! lanes wide. [`wide`] runs a closure inside a function compiled for AVX-512 or AVX2 (the
//! closure is inlined there), so the same loop runs 16 or 8 lanes wide. Rust never contracts a
//! multiply and an add into a fused multiply-add, so every element gets exactly the operations
//! it gets on the portable path, and the results are the same bits (tested below).
//!
//! Measured on a crane-kumaraswamy run (perf, 98,304 steps): the dense layers' bias and tanh
//! loop took 6% of the run and Adam's update 9%, both at SSE width.

use super::gemm::Isa;

/// Runs `f` compiled for the detected [`Isa`].
pub fn wide<R>(f: impl FnOnce() -> R) -> R {
    wide_on(Isa::detected(), f)
}

/// Runs `f` compiled for `isa` (the portable path if this processor lacks it).
pub fn wide_on<R>(isa: Isa, f: impl FnOnce() -> R) -> R {
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the processor has AVX-512F (checked just before).
        Isa::Avx512 if isa.supported() => unsafe { x86::avx512(f) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the processor has AVX2 and FMA (checked just before).
        Isa::Avx2Fma if isa.supported() => unsafe { x86::avx2(f) },
        _ => f(),
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512<R>(f: impl FnOnce() -> R) -> R {
        f()
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
        f()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::ops::scalar::fast_tanh_f32;
    use crate::rng::Rng;

    /// The loops the training path runs through `wide` (tanh, a division and a square root, f64
    /// Welford) give the same bits on every path this processor has.
    #[test]
    fn every_path_gives_the_portable_bits() {
        let mut rng = Rng::seed_from(7);
        let x: Vec<f32> = (0..1003)
            .map(|_| rng.uniform_range(-9.0, 9.0) as f32)
            .collect();
        let run = |isa: Isa| {
            // Inlined as the training path's closures are, so each path really compiles it.
            wide_on(
                isa,
                #[inline(always)]
                || {
                    let t: Vec<f32> = x.iter().map(|&v| fast_tanh_f32(v)).collect();
                    let d: Vec<f32> = x
                        .iter()
                        .zip(&t)
                        .map(|(&a, &b)| 0.3 * a / ((b * b).sqrt() * 1.7 + 1e-5))
                        .collect();
                    let w: Vec<f64> = x.iter().map(|&a| (a as f64 - 0.25) / 3.0).collect();
                    (t, d, w)
                },
            )
        };
        let portable = run(Isa::Portable);
        for isa in Isa::available() {
            let got = run(isa);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&got.0), bits(&portable.0), "{isa:?} tanh");
            assert_eq!(bits(&got.1), bits(&portable.1), "{isa:?} div/sqrt");
            let bits64 = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits64(&got.2), bits64(&portable.2), "{isa:?} f64");
        }
    }
}
