//! `C = A·B` in f32 for the policy networks' shapes (64 to 512 wide, 1 to 256 rows), with the
//! instruction set chosen at run time.
//!
//! Why our own: candle's CPU matmul goes through the `gemm` crate, whose per-call set-up cost
//! dominates PPO's minibatches of 64 rows, and `matrixmultiply` has no AVX-512 kernel; `cargo
//! bench --bench gemm` measures all of them at the configs' shapes, with the core's peak.
//!
//! The product is packed the usual way (A in panels of `MR` rows, B in tiles of `NR` columns,
//! zero-padded at ragged edges) so the inner loop is always a full `MR × NR` register tile:
//!
//! | path | tile | registers | when |
//! |---|---|---|---|
//! | [`Isa::Avx512`] | 8 × 32 | 16 zmm accumulators | AVX-512F |
//! | [`Isa::Avx2Fma`] | 6 × 16 | 12 ymm accumulators | AVX2 and FMA |
//! | [`Isa::Portable`] | 4 × 16 | what the compiler makes of it | anything else |
//!
//! Both fused paths compute every element of C as the same chain of fused multiply-adds over k
//! in order (`c = fma(a[i,0], b[0,j], 0)`, then `fma(a[i,1], b[1,j], c)`, …), so their results
//! are bit for bit the same; the portable path rounds each product separately and agrees with
//! them to float tolerance.

use std::sync::OnceLock;

/// A row-major or strided matrix: element `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl<'a> View<'a> {
    /// A row-major `[rows, cols]` matrix.
    pub fn rows(data: &'a [f32], rows: usize, cols: usize) -> Self {
        View {
            data,
            rows,
            cols,
            rs: cols,
            cs: 1,
        }
    }

    /// The transpose of a row-major `[cols, rows]` matrix, read in place.
    pub fn transposed(data: &'a [f32], rows: usize, cols: usize) -> Self {
        View {
            data,
            rows,
            cols,
            rs: 1,
            cs: rows,
        }
    }

    /// The transpose, read in place.
    pub fn t(self) -> Self {
        View {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..self
        }
    }

    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f32 {
        self.data[i * self.rs + j * self.cs]
    }
}

/// The instruction sets the product has a path for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Avx512,
    Avx2Fma,
    Portable,
}

impl Isa {
    /// The best path this processor runs, detected once.
    pub fn detected() -> Isa {
        static ISA: OnceLock<Isa> = OnceLock::new();
        *ISA.get_or_init(|| Isa::available().into_iter().next().unwrap_or(Isa::Portable))
    }

    /// Every path this processor can run, fastest first (always ends with `Portable`).
    pub fn available() -> Vec<Isa> {
        [Isa::Avx512, Isa::Avx2Fma, Isa::Portable]
            .into_iter()
            .filter(|isa| isa.supported())
            .collect()
    }

    /// Whether this processor runs the path: the one place the CPU's features are asked
    /// (the fused distribution kernels' paths ask here too).
    pub fn supported(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => std::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma => {
                std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx512 | Isa::Avx2Fma => false,
            Isa::Portable => true,
        }
    }

    /// f32 lanes per vector register.
    pub fn lanes(self) -> usize {
        match self {
            Isa::Avx512 => 16,
            Isa::Avx2Fma => 8,
            Isa::Portable => 4,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2Fma => "avx2+fma",
            Isa::Portable => "portable",
        }
    }
}

/// `C = A·B` on the detected path; `c` is row-major `[a.rows, b.cols]` and is overwritten.
pub fn gemm(a: View, b: View, c: &mut [f32]) {
    gemm_on(Isa::detected(), a, b, c)
}

/// `C = A·B` on a chosen path. Panics if the shapes disagree or the path is not available
/// (both are programming errors: callers check shapes, and `Isa::available` lists the paths).
pub fn gemm_on(isa: Isa, a: View, b: View, c: &mut [f32]) {
    assert_eq!(a.cols, b.rows, "gemm: inner dimensions differ");
    assert_eq!(c.len(), a.rows * b.cols, "gemm: output size");
    if a.rows == 0 || b.cols == 0 {
        return;
    }
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            assert!(isa.supported(), "no AVX-512 here");
            // SAFETY: the processor has AVX-512F, checked just above.
            unsafe { x86::gemm_avx512(a, b, c) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            assert!(isa.supported(), "no AVX2 and FMA here");
            // SAFETY: the processor has AVX2 and FMA, checked just above.
            unsafe { x86::gemm_avx2(a, b, c) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Isa::Avx512 | Isa::Avx2Fma => panic!("{} is an x86-64 path", isa.name()),
        Isa::Portable => drive::<4, 16>(a, b, c, portable_tile::<4, 16>),
    }
}

/// The packed operands and the loop over tiles, shared by every path. `tile(k, ap, b, ldb,
/// out)` computes one `MR × NR` block from an A panel (`k × MR`, k-major) and B's `k × NR` block
/// (row `kk` at `b[kk * ldb..][..NR]`). B is read in place when its rows are contiguous and the
/// tile is whole (packing B would cost as much as the product when A has few rows, as in a
/// rollout's forward pass); otherwise the tile is packed, zero-padded to `NR` columns.
#[inline(always)]
fn drive<const MR: usize, const NR: usize>(
    a: View,
    b: View,
    c: &mut [f32],
    mut tile: impl FnMut(usize, &[f32], &[f32], usize, &mut [[f32; NR]; MR]),
) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let tiles = n.div_ceil(NR);
    let direct = |t: usize| b.cs == 1 && (t + 1) * NR <= n;
    // Only tiles that are not read in place are packed (at most the ragged last one when B's
    // rows are contiguous): no buffer is zeroed for the others.
    let mut bp = if (0..tiles).all(direct) {
        Vec::new()
    } else {
        vec![0f32; tiles * k * NR]
    };
    for t in (0..tiles).filter(|&t| !direct(t)) {
        let (j0, cols) = (t * NR, NR.min(n - t * NR));
        for kk in 0..k {
            let dst = &mut bp[(t * k + kk) * NR..][..cols];
            for (j, d) in dst.iter_mut().enumerate() {
                *d = b.at(kk, j0 + j);
            }
        }
    }
    let mut ap = vec![0f32; k * MR];
    let mut out = [[0f32; NR]; MR];
    for i0 in (0..m).step_by(MR) {
        let rows = MR.min(m - i0);
        for kk in 0..k {
            for r in 0..MR {
                ap[kk * MR + r] = if r < rows { a.at(i0 + r, kk) } else { 0.0 };
            }
        }
        for t in 0..tiles {
            let (j0, cols) = (t * NR, NR.min(n - t * NR));
            if k == 0 {
                out = [[0f32; NR]; MR];
            } else if direct(t) {
                let len = (k - 1) * b.rs + NR;
                tile(k, &ap, &b.data[j0..][..len], b.rs, &mut out);
            } else {
                tile(k, &ap, &bp[t * k * NR..][..k * NR], NR, &mut out);
            }
            for (r, row) in out.iter().enumerate().take(rows) {
                c[(i0 + r) * n + j0..][..cols].copy_from_slice(&row[..cols]);
            }
        }
    }
}

/// The tile as plain multiplies and adds, which the compiler vectorises for the baseline ISA.
#[inline(always)]
fn portable_tile<const MR: usize, const NR: usize>(
    k: usize,
    ap: &[f32],
    b: &[f32],
    ldb: usize,
    out: &mut [[f32; NR]; MR],
) {
    let mut acc = [[0f32; NR]; MR];
    for (kk, a) in ap[..k * MR].chunks_exact(MR).enumerate() {
        let bt = &b[kk * ldb..][..NR];
        for (row, &av) in acc.iter_mut().zip(a) {
            for (x, &y) in row.iter_mut().zip(bt) {
                *x += av * y;
            }
        }
    }
    *out = acc;
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{drive, View};
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn gemm_avx512(a: View, b: View, c: &mut [f32]) {
        drive::<8, 32>(a, b, c, |k, ap, b, ldb, out| {
            assert!(k > 0 && ap.len() >= k * 8 && b.len() >= (k - 1) * ldb + 32);
            // SAFETY: AVX-512F is enabled for this function; every load reads inside `ap`
            // (k·8 floats) and `b` (k rows of 32 at stride ldb), checked above, and every
            // store writes `out`.
            unsafe { tile_avx512(k, ap.as_ptr(), b.as_ptr(), ldb, out) }
        })
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemm_avx2(a: View, b: View, c: &mut [f32]) {
        drive::<6, 16>(a, b, c, |k, ap, b, ldb, out| {
            assert!(k > 0 && ap.len() >= k * 6 && b.len() >= (k - 1) * ldb + 16);
            // SAFETY: as above, with AVX2 and FMA, panels of 6 and tiles of 16.
            unsafe { tile_avx2(k, ap.as_ptr(), b.as_ptr(), ldb, out) }
        })
    }

    /// 8 rows × 32 columns: two zmm accumulators per row, one broadcast of A per row and k.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn tile_avx512(
        k: usize,
        ap: *const f32,
        bp: *const f32,
        ldb: usize,
        out: &mut [[f32; 32]; 8],
    ) {
        let mut acc = [[_mm512_setzero_ps(); 2]; 8];
        for kk in 0..k {
            let b0 = _mm512_loadu_ps(bp.add(kk * ldb));
            let b1 = _mm512_loadu_ps(bp.add(kk * ldb + 16));
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*ap.add(kk * 8 + r));
                row[0] = _mm512_fmadd_ps(av, b0, row[0]);
                row[1] = _mm512_fmadd_ps(av, b1, row[1]);
            }
        }
        for (row, o) in acc.iter().zip(out.iter_mut()) {
            _mm512_storeu_ps(o.as_mut_ptr(), row[0]);
            _mm512_storeu_ps(o.as_mut_ptr().add(16), row[1]);
        }
    }

    /// 6 rows × 16 columns: two ymm accumulators per row.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn tile_avx2(
        k: usize,
        ap: *const f32,
        bp: *const f32,
        ldb: usize,
        out: &mut [[f32; 16]; 6],
    ) {
        let mut acc = [[_mm256_setzero_ps(); 2]; 6];
        for kk in 0..k {
            let b0 = _mm256_loadu_ps(bp.add(kk * ldb));
            let b1 = _mm256_loadu_ps(bp.add(kk * ldb + 8));
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm256_set1_ps(*ap.add(kk * 6 + r));
                row[0] = _mm256_fmadd_ps(av, b0, row[0]);
                row[1] = _mm256_fmadd_ps(av, b1, row[1]);
            }
        }
        for (row, o) in acc.iter().zip(out.iter_mut()) {
            _mm256_storeu_ps(o.as_mut_ptr(), row[0]);
            _mm256_storeu_ps(o.as_mut_ptr().add(8), row[1]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random(len: usize, rng: &mut Rng) -> Vec<f32> {
        (0..len).map(|_| rng.normal() as f32).collect()
    }

    /// The product in f64, the reference every path is held to.
    fn reference(a: View, b: View) -> Vec<f64> {
        let mut c = vec![0f64; a.rows * b.cols];
        for i in 0..a.rows {
            for j in 0..b.cols {
                c[i * b.cols + j] = (0..a.cols)
                    .map(|kk| a.at(i, kk) as f64 * b.at(kk, j) as f64)
                    .sum();
            }
        }
        c
    }

    /// Every available path against the f64 product, on tile-aligned and ragged shapes, with
    /// either operand read transposed; the two fused paths bit for bit equal.
    #[test]
    fn every_path_agrees_with_the_f64_product() {
        let mut rng = Rng::seed_from(3);
        let paths = Isa::available();
        eprintln!("paths here: {paths:?}");
        for (m, k, n) in [
            (1, 1, 1),
            (64, 8, 64),
            (7, 13, 33),
            (9, 17, 31),
            (16, 64, 2),
            (256, 256, 256),
            (64, 512, 1),
            (13, 0, 5),
        ] {
            let (av, bv) = (random(m * k, &mut rng), random(k * n, &mut rng));
            for (ta, tb) in [(false, false), (true, false), (false, true)] {
                let a = if ta {
                    View::transposed(&av, m, k)
                } else {
                    View::rows(&av, m, k)
                };
                let b = if tb {
                    View::transposed(&bv, k, n)
                } else {
                    View::rows(&bv, k, n)
                };
                let want = reference(a, b);
                let mut fused: Option<Vec<f32>> = None;
                for &isa in &paths {
                    let mut c = vec![f32::NAN; m * n];
                    gemm_on(isa, a, b, &mut c);
                    let scale = (k as f64).sqrt().max(1.0);
                    for (x, y) in c.iter().zip(&want) {
                        assert!(
                            (*x as f64 - y).abs() < 1e-5 * scale * (1.0 + y.abs()),
                            "{} {m}x{k}x{n} ({ta},{tb}): {x} vs {y}",
                            isa.name()
                        );
                    }
                    if isa != Isa::Portable {
                        match &fused {
                            Some(f) => assert_eq!(f, &c, "fused paths differ at {m}x{k}x{n}"),
                            None => fused = Some(c),
                        }
                    }
                }
            }
        }
    }
}
