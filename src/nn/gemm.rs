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
//! | [`Isa::Avx512`] | 8 × 32 | 16 zmm accumulators | AVX-512F, B more than 16 wide |
//! | [`Isa::Avx2Fma`] | 6 × 16 | 12 ymm accumulators | AVX2 and FMA, B more than 8 wide; AVX-512 up to 16 |
//! | narrow | 8 × 8 | 8 ymm accumulators | both fused paths, B at most 8 wide (the heads) |
//! | [`Isa::Portable`] | 4 × 16 | what the compiler makes of it | anything else |
//!
//! The narrower tiles serve the policy and value heads (4 to 8 columns, and 1): padded to 32
//! columns they did 4 to 32 times the work.
//!
//! Both fused paths compute every element of C as the same chain of fused multiply-adds over k
//! in order (`c = fma(a[i,0], b[0,j], 0)`, then `fma(a[i,1], b[1,j], c)`, …), so their results
//! are bit for bit the same; the portable path rounds each product separately and agrees with
//! them to float tolerance.

use std::cell::RefCell;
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

    #[cfg(test)]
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
            Isa::Avx512 => {
                // Every AVX-512F processor has AVX2 and FMA; the path uses them too.
                std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx2")
                    && std::is_x86_feature_detected!("fma")
            }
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
            // SAFETY: the processor has AVX-512F, AVX2 and FMA, checked just above.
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
        Isa::Portable => drive::<4, 16>(
            a,
            b,
            c,
            portable_tile::<4, 16>,
            transpose_scalar::<4>,
            transpose_scalar::<16>,
        ),
    }
}

/// Rows of B in one packed block: a `KC × NR` block (16 KiB at `NR = 32`) stays in L1 while
/// every A panel streams past it.
const KC: usize = 128;

/// The packed operands and the loops over blocks, shared by every path, in the usual order of
/// a blocked product: for each tile of `NR` columns of B and each block of `KC` of its rows,
/// that block is packed once (contiguous, zero-padded at a ragged edge) and every `MR`-row
/// panel of A (packed once for the whole call) is multiplied with it while it sits in L1.
/// Packing matters at the configs' widths: B's rows read in place lie 1 or 2 KiB apart, so the
/// rows of one tile fall into a few of L1's sets and evict each other.
///
/// `tile(kc, ap, b, ldb, carry, out, ldo)` computes one `MR × NR` block over `kc` steps of k
/// from an A panel (`kc × MR`, k-major) and B's `kc × NR` block (row `kk` at
/// `b[kk * ldb..][..NR]`) into `out` (row r at `out[r * ldo..][..NR]`: C itself, or a scratch
/// block at C's ragged edges), starting from what `out` holds when `carry` (the block before
/// left it there) or from zero otherwise. Continuing the chain through `out` keeps every
/// element of C the one chain of multiply-adds over k in order, whatever `KC` is.
///
/// A whole tile of row-major B is read in place when packing does not pay: with one or two
/// panels (a rollout's forward pass) each element of B is used once or twice, and rows of at
/// most 64 floats (256 bytes apart) spread over enough of L1's sets not to evict each other.
#[inline(always)]
fn drive<const MR: usize, const NR: usize>(
    a: View,
    b: View,
    c: &mut [f32],
    mut tile: impl FnMut(usize, &[f32], &[f32], usize, bool, &mut [f32], usize),
    transpose_a: impl Fn(&[f32], usize, usize, &mut [f32]),
    transpose_b: impl Fn(&[f32], usize, usize, &mut [f32]),
) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if k == 0 {
        c.fill(0.0);
        return;
    }
    let panels = m.div_ceil(MR);
    // The packed operands live in this thread's scratch, reused from call to call (a fresh
    // zeroed buffer per product was 2% of a crane-kumaraswamy run in memset and malloc).
    let mut scratch = Scratch::take();
    let (ap, bp) = (&mut scratch.a, &mut scratch.b);
    pack_a::<MR>(a, transpose_a, ap);
    let mut edge = [[0f32; NR]; MR];
    let edge = edge.as_flattened_mut();
    for j0 in (0..n).step_by(NR) {
        let cols = NR.min(n - j0);
        for k0 in (0..k).step_by(KC) {
            let kc = KC.min(k - k0);
            let in_place = b.cs == 1 && cols == NR && (panels <= 2 || b.rs <= 64);
            let (bb, ldb) = if in_place {
                (&b.data[k0 * b.rs + j0..][..(kc - 1) * b.rs + NR], b.rs)
            } else {
                if bp.len() < KC.min(k) * NR {
                    bp.resize(KC.min(k) * NR, 0.0);
                }
                pack_b::<NR>(b, k0, kc, j0, cols, bp, &transpose_b);
                (&bp[..kc * NR], NR)
            };
            for p in 0..panels {
                let (i0, rows) = (p * MR, MR.min(m - p * MR));
                let panel = &ap[(p * k + k0) * MR..][..kc * MR];
                if rows == MR && cols == NR {
                    let out = &mut c[i0 * n + j0..][..(MR - 1) * n + NR];
                    tile(kc, panel, bb, ldb, k0 > 0, out, n);
                    continue;
                }
                let block = &mut c[i0 * n + j0..];
                if k0 > 0 {
                    for (r, o) in edge.chunks_exact_mut(NR).enumerate().take(rows) {
                        copy_short(&mut o[..cols], &block[r * n..][..cols]);
                    }
                }
                tile(kc, panel, bb, ldb, k0 > 0, edge, NR);
                for (r, o) in edge.chunks_exact(NR).enumerate().take(rows) {
                    copy_short(&mut block[r * n..][..cols], &o[..cols]);
                }
            }
        }
    }
    scratch.give_back();
}

/// The packing buffers of one thread's products, kept between calls.
#[derive(Default)]
struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::default();
}

impl Scratch {
    /// This thread's buffers, left empty in their place until given back (a product never
    /// runs inside another, but if one did it would just allocate its own).
    fn take() -> Scratch {
        SCRATCH.with(|s| std::mem::take(&mut *s.borrow_mut()))
    }

    fn give_back(self) {
        SCRATCH.with(|s| *s.borrow_mut() = self);
    }
}

/// A copy of a few floats (a ragged edge): a plain loop, cheaper than a call to memcpy there.
#[inline(always)]
fn copy_short(dst: &mut [f32], src: &[f32]) {
    for (d, &s) in dst.iter_mut().zip(src) {
        *d = s;
    }
}

/// A as `⌈m / MR⌉` panels, each `k × MR` k-major (`ap[(p·k + kk)·MR + r]` is A's element
/// `(p·MR + r, kk)`), the rows past m zero. `transpose(src, stride, k, panel)` packs a whole panel
/// of row-major A, as [`transpose_scalar`] does. Inlined, like the rest of the product, so that
/// it is compiled for the path's instruction set.
#[inline(always)]
fn pack_a<const MR: usize>(
    a: View,
    transpose: impl Fn(&[f32], usize, usize, &mut [f32]),
    ap: &mut Vec<f32>,
) {
    let (m, k) = (a.rows, a.cols);
    let len = m.div_ceil(MR) * k * MR;
    if ap.len() < len {
        ap.resize(len, 0.0);
    }
    for (p, panel) in ap[..len].chunks_exact_mut(k * MR).enumerate() {
        let (i0, rows) = (p * MR, MR.min(m - p * MR));
        if rows < MR {
            // The rows past m are zero (the buffer holds an earlier call's values).
            panel.fill(0.0);
        }
        if a.rs == 1 && rows == MR {
            // A read transposed (xᵀ in dW = xᵀ·dz): a panel's rows are contiguous at each kk
            // (a copy of a known length, a vector move rather than a call to memcpy).
            for (kk, dst) in panel.chunks_exact_mut(MR).enumerate() {
                dst.copy_from_slice(&a.data[kk * a.cs + i0..][..MR]);
            }
        } else if a.rs == 1 {
            for (kk, dst) in panel.chunks_exact_mut(MR).enumerate() {
                copy_short(&mut dst[..rows], &a.data[kk * a.cs + i0..][..rows]);
            }
        } else if a.cs == 1 && rows == MR {
            transpose(&a.data[i0 * a.rs..], a.rs, k, panel);
        } else {
            for r in 0..rows {
                let base = (i0 + r) * a.rs;
                for (kk, dst) in panel.chunks_exact_mut(MR).enumerate() {
                    dst[r] = a.data[base + kk * a.cs];
                }
            }
        }
    }
}

/// B's rows `k0..k0 + kc`, columns `j0..j0 + cols` into `bp` as `kc × NR`, zero-padded.
/// `transpose(src, stride, kc, bp)` packs a whole tile of B read transposed, as [`transpose_scalar`].
#[inline(always)]
fn pack_b<const NR: usize>(
    b: View,
    k0: usize,
    kc: usize,
    j0: usize,
    cols: usize,
    bp: &mut [f32],
    transpose: impl Fn(&[f32], usize, usize, &mut [f32]),
) {
    let bp = &mut bp[..kc * NR];
    if cols < NR {
        bp.fill(0.0);
    }
    if b.cs == 1 && cols == NR {
        // A copy of a known length is a few vector moves, not a call to memcpy.
        for (i, dst) in bp.chunks_exact_mut(NR).enumerate() {
            dst.copy_from_slice(&b.data[(k0 + i) * b.rs + j0..][..NR]);
        }
    } else if b.cs == 1 {
        for (i, dst) in bp.chunks_exact_mut(NR).enumerate() {
            copy_short(&mut dst[..cols], &b.data[(k0 + i) * b.rs + j0..][..cols]);
        }
    } else if b.rs == 1 && cols == NR {
        // B read transposed (Wᵀ in dx = dz·Wᵀ).
        transpose(&b.data[j0 * b.cs + k0..], b.cs, kc, bp);
    } else {
        for j in 0..cols {
            let base = (j0 + j) * b.cs + k0 * b.rs;
            for (i, dst) in bp.chunks_exact_mut(NR).enumerate() {
                dst[j] = b.data[base + i * b.rs];
            }
        }
    }
}

/// `W` strided rows of `src` (row j at `src[j * stride..][..len]`) into `dst` as `len × W`,
/// k-major: `dst[i·W + j] = src[j·stride + i]`. The packing of a whole A panel (`W = MR`) or
/// of a whole tile of B read transposed (`W = NR`); the fused paths transpose 8 × 8 blocks in
/// registers.
#[inline(always)]
fn transpose_scalar<const W: usize>(src: &[f32], stride: usize, len: usize, dst: &mut [f32]) {
    for j in 0..W {
        let row = &src[j * stride..][..len];
        for (d, &v) in dst.chunks_exact_mut(W).zip(row) {
            d[j] = v;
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
    carry: bool,
    out: &mut [f32],
    ldo: usize,
) {
    let mut acc = [[0f32; NR]; MR];
    if carry {
        for (r, row) in acc.iter_mut().enumerate() {
            row.copy_from_slice(&out[r * ldo..][..NR]);
        }
    }
    for (kk, a) in ap[..k * MR].chunks_exact(MR).enumerate() {
        let bt = &b[kk * ldb..][..NR];
        for (row, &av) in acc.iter_mut().zip(a) {
            for (x, &y) in row.iter_mut().zip(bt) {
                *x += av * y;
            }
        }
    }
    for (r, row) in acc.iter().enumerate() {
        out[r * ldo..][..NR].copy_from_slice(row);
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{drive, transpose_scalar, View};
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub(super) unsafe fn gemm_avx512(a: View, b: View, c: &mut [f32]) {
        if b.cols <= 8 && a.rs == 1 && a.cs != 1 && a.cols > 0 {
            // SAFETY: AVX-512F is enabled here.
            return unsafe { narrow_t(a, b, c) };
        }
        if b.cols <= 16 {
            // SAFETY: AVX2 and FMA are enabled here too.
            return unsafe { gemm_avx2(a, b, c) };
        }
        drive::<8, 32>(
            a,
            b,
            c,
            |k, ap, b, ldb, carry, out, ldo| {
                assert!(k > 0 && ap.len() >= k * 8 && b.len() >= (k - 1) * ldb + 32);
                assert!(ldo >= 32 && out.len() >= 7 * ldo + 32);
                // SAFETY: AVX-512F is enabled for this function; every load reads inside `ap`
                // (k·8 floats) and `b` (k rows of 32 at stride ldb), and every load and store
                // of the block inside `out` (8 rows of 32 at stride ldo), checked above.
                let o = out.as_mut_ptr();
                unsafe { tile_avx512(k, ap.as_ptr(), b.as_ptr(), ldb, carry, o, ldo) }
            },
            transpose::<8>,
            transpose::<32>,
        )
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemm_avx2(a: View, b: View, c: &mut [f32]) {
        if b.cols == 1 && a.cs == 1 && a.cols > 0 {
            // SAFETY: AVX2 and FMA are enabled here.
            return unsafe { column(a, b, c) };
        }
        if b.cols <= 8 && a.cs == 1 {
            // SAFETY: AVX2 and FMA are enabled here.
            return unsafe { narrow(a, b, c) };
        }
        if b.cols <= 8 {
            return drive::<8, 8>(
                a,
                b,
                c,
                |k, ap, b, ldb, carry, out, ldo| {
                    assert!(k > 0 && ap.len() >= k * 8 && b.len() >= (k - 1) * ldb + 8);
                    assert!(ldo >= 8 && out.len() >= 7 * ldo + 8);
                    // SAFETY: as in `gemm_avx512`, with AVX2 and FMA, panels of 8 and tiles
                    // of 8.
                    let o = out.as_mut_ptr();
                    unsafe { tile_ymm::<8, 1>(k, ap.as_ptr(), b.as_ptr(), ldb, carry, o, ldo) }
                },
                transpose::<8>,
                transpose::<8>,
            );
        }
        drive::<6, 16>(
            a,
            b,
            c,
            |k, ap, b, ldb, carry, out, ldo| {
                assert!(k > 0 && ap.len() >= k * 6 && b.len() >= (k - 1) * ldb + 16);
                assert!(ldo >= 16 && out.len() >= 5 * ldo + 16);
                // SAFETY: as in `gemm_avx512`, with AVX2 and FMA, panels of 6 and tiles of 16.
                let o = out.as_mut_ptr();
                unsafe { tile_ymm::<6, 2>(k, ap.as_ptr(), b.as_ptr(), ldb, carry, o, ldo) }
            },
            transpose_scalar::<6>,
            transpose::<16>,
        )
    }

    /// An 8 × 8 block transposed in registers (24 shuffles): row j of the result holds element
    /// j of every input row.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
        let (t0, t1) = (
            _mm256_unpacklo_ps(r[0], r[1]),
            _mm256_unpackhi_ps(r[0], r[1]),
        );
        let (t2, t3) = (
            _mm256_unpacklo_ps(r[2], r[3]),
            _mm256_unpackhi_ps(r[2], r[3]),
        );
        let (t4, t5) = (
            _mm256_unpacklo_ps(r[4], r[5]),
            _mm256_unpackhi_ps(r[4], r[5]),
        );
        let (t6, t7) = (
            _mm256_unpacklo_ps(r[6], r[7]),
            _mm256_unpackhi_ps(r[6], r[7]),
        );
        let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
        let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
        [
            _mm256_permute2f128_ps::<0x20>(u0, u4),
            _mm256_permute2f128_ps::<0x20>(u1, u5),
            _mm256_permute2f128_ps::<0x20>(u2, u6),
            _mm256_permute2f128_ps::<0x20>(u3, u7),
            _mm256_permute2f128_ps::<0x31>(u0, u4),
            _mm256_permute2f128_ps::<0x31>(u1, u5),
            _mm256_permute2f128_ps::<0x31>(u2, u6),
            _mm256_permute2f128_ps::<0x31>(u3, u7),
        ]
    }

    /// What the transposes below read and write lies inside `src` and `dst`.
    #[inline(always)]
    fn check_transpose<const W: usize>(src: &[f32], stride: usize, len: usize, dst: &[f32]) {
        assert!(len > 0 && src.len() >= (W - 1) * stride + len && dst.len() >= len * W);
    }

    /// [`super::transpose_scalar`] for `W` a multiple of 8, in 8 × 8 blocks transposed in
    /// registers (eight row loads, 24 shuffles, eight stores); the last `len % 8` steps one
    /// float at a time. Gathers (`vgatherdps`) do the same in fewer instructions, but measured
    /// several times slower on this machine's processor.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn transpose_pack<const W: usize>(
        src: *const f32,
        stride: usize,
        len: usize,
        dst: *mut f32,
    ) {
        let whole = len / 8 * 8;
        for j0 in (0..W).step_by(8) {
            for i0 in (0..whole).step_by(8) {
                let rows =
                    std::array::from_fn(|j| _mm256_loadu_ps(src.add((j0 + j) * stride + i0)));
                let cols = transpose8(rows);
                for (i, col) in cols.into_iter().enumerate() {
                    _mm256_storeu_ps(dst.add((i0 + i) * W + j0), col);
                }
            }
        }
        for i in whole..len {
            for j in 0..W {
                *dst.add(i * W + j) = *src.add(j * stride + i);
            }
        }
    }

    /// [`super::transpose_scalar`] for `W` a multiple of 8, by [`transpose_pack`].
    #[inline(always)]
    fn transpose<const W: usize>(src: &[f32], stride: usize, len: usize, dst: &mut [f32]) {
        check_transpose::<W>(src, stride, len, dst);
        // SAFETY: only called from the fused paths, which have AVX2; the reads and writes are
        // inside the slices, checked just above.
        unsafe { transpose_pack::<W>(src.as_ptr(), stride, len, dst.as_mut_ptr()) }
    }

    /// 8 rows × 32 columns: two zmm accumulators per row, one broadcast of A per row and k;
    /// the accumulators start from `out` when `carry`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn tile_avx512(
        k: usize,
        ap: *const f32,
        bp: *const f32,
        ldb: usize,
        carry: bool,
        out: *mut f32,
        ldo: usize,
    ) {
        let mut acc = [[_mm512_setzero_ps(); 2]; 8];
        if carry {
            for (r, row) in acc.iter_mut().enumerate() {
                row[0] = _mm512_loadu_ps(out.add(r * ldo));
                row[1] = _mm512_loadu_ps(out.add(r * ldo + 16));
            }
        }
        for kk in 0..k {
            let b0 = _mm512_loadu_ps(bp.add(kk * ldb));
            let b1 = _mm512_loadu_ps(bp.add(kk * ldb + 16));
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*ap.add(kk * 8 + r));
                row[0] = _mm512_fmadd_ps(av, b0, row[0]);
                row[1] = _mm512_fmadd_ps(av, b1, row[1]);
            }
        }
        for (r, row) in acc.iter().enumerate() {
            _mm512_storeu_ps(out.add(r * ldo), row[0]);
            _mm512_storeu_ps(out.add(r * ldo + 16), row[1]);
        }
    }

    /// C = A·B for B at most 8 columns wide and A read transposed, so that each of A's columns
    /// lies contiguous (the heads' dW = hᵀ·dz): 32 rows of C at a time in zmm accumulators,
    /// one per column and 16 rows, each column of A read in place (masked past m) and each
    /// element of B broadcast; nothing is packed. The drive packed A and padded B to 8
    /// columns, and ran 256×64×8 at 24 GFLOP/s and 128×64×1 at 3. Each element of C is the
    /// same chain of multiply-adds over k as on the other paths.
    #[target_feature(enable = "avx512f")]
    unsafe fn narrow_t(a: View, b: View, c: &mut [f32]) {
        let (m, k, n) = (a.rows, a.cols, b.cols);
        assert!(a.rs == 1 && n <= 8 && k > 0 && c.len() == m * n);
        assert!(a.data.len() >= (k - 1) * a.cs + m);
        assert!(n == 0 || b.data.len() > (k - 1) * b.rs + (n - 1) * b.cs);
        // SAFETY: AVX-512F is enabled here; the reads of A and B lie inside their slices
        // (checked above) and `narrow_t_cols` writes only C's m × n elements.
        unsafe {
            match n {
                0 => {}
                1 => narrow_t_cols::<1>(a, b, c),
                2 => narrow_t_cols::<2>(a, b, c),
                3 | 4 => narrow_t_cols::<4>(a, b, c),
                _ => narrow_t_cols::<8>(a, b, c),
            }
        }
    }

    /// [`narrow_t`] with `N` accumulators per 16 rows, for B's first `n ≤ N` columns (the
    /// columns past n multiply a broadcast zero and are not stored).
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn narrow_t_cols<const N: usize>(a: View, b: View, c: &mut [f32]) {
        let (m, k, n) = (a.rows, a.cols, b.cols);
        let lanes = |rows: usize| -> __mmask16 { ((1u32 << rows.min(16)) - 1) as __mmask16 };
        let mut i0 = 0;
        while i0 < m {
            let rows = (m - i0).min(32);
            let masks = [lanes(rows), lanes(rows.saturating_sub(16))];
            let mut acc = [[_mm512_setzero_ps(); N]; 2];
            for kk in 0..k {
                // Masked lanes are not read, so the pointer may run past A's end there.
                let col = a.data.as_ptr().wrapping_add(kk * a.cs + i0);
                let av = [
                    _mm512_maskz_loadu_ps(masks[0], col),
                    _mm512_maskz_loadu_ps(masks[1], col.wrapping_add(16)),
                ];
                let bv: [__m512; N] = std::array::from_fn(|j| match j < n {
                    true => _mm512_set1_ps(*b.data.get_unchecked(kk * b.rs + j * b.cs)),
                    false => _mm512_setzero_ps(),
                });
                for (row, &x) in acc.iter_mut().zip(&av) {
                    for (s, &y) in row.iter_mut().zip(&bv) {
                        *s = _mm512_fmadd_ps(x, y, *s);
                    }
                }
            }
            let mut out = [[0f32; 16]; N];
            for (half, row) in acc.iter().enumerate() {
                for (o, v) in out.iter_mut().zip(row) {
                    _mm512_storeu_ps(o.as_mut_ptr(), *v);
                }
                for l in 0..rows.saturating_sub(16 * half).min(16) {
                    let dst = &mut c[(i0 + 16 * half + l) * n..][..n];
                    for (j, d) in dst.iter_mut().enumerate() {
                        *d = out[j][l];
                    }
                }
            }
            i0 += rows;
        }
    }

    /// C = A·B for B at most 8 columns wide and row-major A (a network's output heads, going
    /// forward): A is read in place, eight rows at a time, and B once, whole (at most k × 8,
    /// packed only when it is not already rows of 8). Packing A as [`drive`] does cost as much
    /// as the product at these widths (64×256×8 ran at 15 GFLOP/s, 64×128×1 at 2). Each element
    /// of C is the same chain of multiply-adds over k as on the other paths.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn narrow(a: View, b: View, c: &mut [f32]) {
        let (m, k, n) = (a.rows, a.cols, b.cols);
        assert!(a.cs == 1 && n <= 8 && c.len() == m * n);
        if k == 0 {
            c.fill(0.0);
            return;
        }
        assert!(a.data.len() >= (m - 1) * a.rs + k);
        let packed: Vec<f32>;
        let bb: &[f32] = if b.cs == 1 && n == 8 && b.rs == 8 {
            &b.data[..k * 8]
        } else {
            let mut p = vec![0f32; k * 8];
            for (kk, row) in p.chunks_exact_mut(8).enumerate() {
                for (j, x) in row.iter_mut().enumerate().take(n) {
                    *x = b.data[kk * b.rs + j * b.cs];
                }
            }
            packed = p;
            &packed
        };
        let mut out = [0f32; 64];
        let mut i0 = 0;
        while i0 < m {
            let rows = 8.min(m - i0);
            let at = a.data[i0 * a.rs..].as_ptr();
            // SAFETY: rows < `rows` of A start inside `a.data` and hold k floats each (checked
            // above), `bb` holds k rows of 8, `out` 8 rows of 8.
            unsafe {
                match rows {
                    8 => rows_ymm::<8>(k, at, a.rs, bb.as_ptr(), out.as_mut_ptr()),
                    _ => (0..rows).for_each(|r| {
                        rows_ymm::<1>(
                            k,
                            at.add(r * a.rs),
                            a.rs,
                            bb.as_ptr(),
                            out[r * 8..].as_mut_ptr(),
                        )
                    }),
                }
            }
            for r in 0..rows {
                let dst = &mut c[(i0 + r) * n..][..n];
                dst.copy_from_slice(&out[r * 8..][..n]);
            }
            i0 += rows;
        }
    }

    /// C = A·b for one column b and row-major A (a critic's value head, going forward): eight
    /// rows of A at a time, each 8 × 8 block of them transposed in registers so that one FMA
    /// advances eight rows by one step of k; nothing is packed. [`narrow`] padded b to 8
    /// columns, seven of them zero (64×128×1 ran at 10.7 GFLOP/s where the `gemm` crate ran
    /// 51.8). Each element of C is the same chain of multiply-adds over k as on the other paths.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn column(a: View, b: View, c: &mut [f32]) {
        let (m, k) = (a.rows, a.cols);
        assert!(a.cs == 1 && b.cols == 1 && k > 0 && c.len() == m);
        assert!(a.data.len() >= (m - 1) * a.rs + k && b.data.len() > (k - 1) * b.rs);
        let bk = |kk: usize| *b.data.get_unchecked(kk * b.rs);
        let whole = k / 8 * 8;
        let mut i0 = 0;
        while i0 + 8 <= m {
            let at = a.data[i0 * a.rs..].as_ptr();
            let mut acc = _mm256_setzero_ps();
            for k0 in (0..whole).step_by(8) {
                // SAFETY: rows i0..i0 + 8 of A hold k floats each from `at` (checked above).
                let rows = std::array::from_fn(|r| _mm256_loadu_ps(at.add(r * a.rs + k0)));
                for (j, col) in transpose8(rows).into_iter().enumerate() {
                    acc = _mm256_fmadd_ps(col, _mm256_set1_ps(bk(k0 + j)), acc);
                }
            }
            for kk in whole..k {
                let col: [f32; 8] = std::array::from_fn(|r| *at.add(r * a.rs + kk));
                acc = _mm256_fmadd_ps(_mm256_loadu_ps(col.as_ptr()), _mm256_set1_ps(bk(kk)), acc);
            }
            _mm256_storeu_ps(c[i0..i0 + 8].as_mut_ptr(), acc);
            i0 += 8;
        }
        for (i, out) in c.iter_mut().enumerate().skip(i0) {
            let row = &a.data[i * a.rs..][..k];
            // f32::mul_add is the same fused multiply-add (one rounding) as the lanes'.
            *out = row
                .iter()
                .enumerate()
                .fold(0.0, |acc, (kk, &x)| x.mul_add(bk(kk), acc));
        }
    }

    /// `R` rows of row-major A (stride `lda`) times k rows of 8 of B, into `R` rows of 8.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn rows_ymm<const R: usize>(
        k: usize,
        a: *const f32,
        lda: usize,
        b: *const f32,
        out: *mut f32,
    ) {
        let mut acc = [_mm256_setzero_ps(); R];
        for kk in 0..k {
            let bv = _mm256_loadu_ps(b.add(kk * 8));
            for (r, x) in acc.iter_mut().enumerate() {
                *x = _mm256_fmadd_ps(_mm256_set1_ps(*a.add(r * lda + kk)), bv, *x);
            }
        }
        for (r, x) in acc.iter().enumerate() {
            _mm256_storeu_ps(out.add(r * 8), *x);
        }
    }

    /// `MR` rows × `8·V` columns in ymm registers, `V` accumulators per row: 6 × 16 (`V` = 2)
    /// for the AVX2 path, 8 × 8 (`V` = 1) for B at most 8 wide.
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn tile_ymm<const MR: usize, const V: usize>(
        k: usize,
        ap: *const f32,
        bp: *const f32,
        ldb: usize,
        carry: bool,
        out: *mut f32,
        ldo: usize,
    ) {
        let mut acc = [[_mm256_setzero_ps(); V]; MR];
        if carry {
            for (r, row) in acc.iter_mut().enumerate() {
                for (v, x) in row.iter_mut().enumerate() {
                    *x = _mm256_loadu_ps(out.add(r * ldo + 8 * v));
                }
            }
        }
        for kk in 0..k {
            let b: [__m256; V] = std::array::from_fn(|v| _mm256_loadu_ps(bp.add(kk * ldb + 8 * v)));
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm256_set1_ps(*ap.add(kk * MR + r));
                for (x, &bv) in row.iter_mut().zip(&b) {
                    *x = _mm256_fmadd_ps(av, bv, *x);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            for (v, x) in row.iter().enumerate() {
                _mm256_storeu_ps(out.add(r * ldo + 8 * v), *x);
            }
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
            (9, 300, 70),
            (64, 256, 8),
            (64, 128, 1),
            (70, 200, 13),
            (17, 16, 5),
            (3, 260, 64),
            (256, 64, 8),
            (128, 64, 1),
            (45, 70, 4),
            (37, 9, 3),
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
                // Narrow B with row-major A takes its own kernel on the fused paths: the same
                // product with A stored column-major (through the blocked drive on AVX2, its
                // own kernel on AVX-512, compared with each other above) must give the same
                // bits.
                if let (Some(f), false, true) = (&fused, ta, n <= 8) {
                    let mut at = vec![0f32; m * k];
                    for i in 0..m {
                        for kk in 0..k {
                            at[kk * m + i] = av[i * k + kk];
                        }
                    }
                    let mut c = vec![f32::NAN; m * n];
                    gemm(View::transposed(&at, m, k), b, &mut c);
                    assert_eq!(f, &c, "narrow kernel differs from the drive at {m}x{k}x{n}");
                }
            }
        }
    }
}
