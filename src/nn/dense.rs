//! A dense layer `act(x·W + b)` as one op, with its backward pass written out.
//!
//! Composed from candle ops, a layer is a matmul, a broadcast add and an activation, and its
//! backward pass another half-dozen ops, each walking the batch and allocating; in PPO's
//! minibatches of 64 rows that per-op cost, not arithmetic, is most of the update. As one op the
//! forward pass is one tiled product plus a pass over the output, and the backward pass
//! `dz = g ⊙ act'(y)`, `dx = dz·Wᵀ`, `dW = xᵀ·dz`, `db = Σ dz` is three products.

use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use candle_core::{CpuStorage, CustomOp3, DType, Layout, Result, Shape, Storage, Tensor};

use super::gemm::{gemm, View};
use super::matmul::view;
use super::ops::scalar::fast_tanh_f32;
use super::wide::wide;

/// What follows the affine map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    Identity,
    Tanh,
    Relu,
}

/// `act(x·W + b)` for x `[batch, in]`, W `[in, out]`, b `[out]` (f32).
pub fn dense(x: &Tensor, w: &Tensor, b: &Tensor, act: Act) -> Result<Tensor> {
    x.apply_op3(w, b, Dense { act, sinks: None })
}

/// [`dense`] whose backward pass leaves dW and db in `sinks` instead of candle's gradient
/// store; dx still flows through candle to the layers below.
///
/// Why: candle adds every gradient it receives to a zeroed tensor of the parameter's size,
/// a fresh buffer, a memset and an add pass per parameter per minibatch (6 to 8% of a
/// crane-kumaraswamy run); a sink keeps the buffer the backward pass wrote.
pub fn dense_into(x: &Tensor, w: &Tensor, b: &Tensor, act: Act, sinks: &Sinks) -> Result<Tensor> {
    x.apply_op3(
        w,
        b,
        Dense {
            act,
            sinks: Some(sinks.clone()),
        },
    )
}

/// A parameter's gradient left by the backward passes since it was last taken (summed when a
/// layer is used more than once in one graph), and a spare buffer for the next one.
#[derive(Debug, Default)]
pub struct GradSink(Mutex<Option<Vec<f32>>>, Mutex<Option<Vec<f32>>>);

/// A lock whose holder panicked still holds a whole buffer or none.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl GradSink {
    fn slot(&self) -> MutexGuard<'_, Option<Vec<f32>>> {
        lock(&self.0)
    }

    /// A buffer of `len` floats for a product to overwrite: the spare one when it fits (no
    /// allocation or memset; dW's zeroed buffers were 1.5% of a crane-kumaraswamy run).
    pub(super) fn buffer(&self, len: usize) -> Vec<f32> {
        match lock(&self.1).take() {
            Some(v) if v.len() == len => v,
            _ => vec![0.0; len],
        }
    }

    /// Keeps a taken gradient's buffer for the next backward pass to write into.
    pub fn give_spare(&self, buffer: Vec<f32>) {
        *lock(&self.1) = Some(buffer);
    }

    pub(super) fn deposit(&self, g: Vec<f32>) {
        let mut slot = self.slot();
        match slot.as_mut() {
            Some(sum) => sum.iter_mut().zip(&g).for_each(|(s, x)| *s += x),
            None => *slot = Some(g),
        }
    }

    /// The gradient left here, if any, leaving the sink empty.
    pub fn take(&self) -> Option<Vec<f32>> {
        self.slot().take()
    }
}

thread_local! {
    /// Buffers of finished activations and gradients, kept by this thread for the next
    /// products to overwrite: a fresh zeroed buffer per layer output and per dx was 3 to 4% of
    /// a crane-kumaraswamy run in memset and the allocator's zeroing.
    static SPARE: std::cell::RefCell<Vec<Vec<f32>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// At most this many spare buffers are kept (a network's activations and gradients of one
/// minibatch are about a dozen).
const SPARES: usize = 24;

/// A buffer of `len` floats for a product to overwrite whole: a spare one of that length, its
/// old values still in it, or zeros.
pub(super) fn overwritable(len: usize) -> Vec<f32> {
    SPARE
        .with_borrow_mut(|spare| {
            let at = spare.iter().rposition(|v| v.len() == len)?;
            Some(spare.remove(at))
        })
        .unwrap_or_else(|| vec![0.0; len])
}

/// Keeps a buffer nobody reads any more for `overwritable` (the next products), in place of
/// the longest-kept one when the list is full (so lengths nobody asks for again do not crowd
/// out the rest).
pub fn give_back(v: Vec<f32>) {
    if v.is_empty() {
        return;
    }
    SPARE.with_borrow_mut(|spare| {
        if spare.len() == SPARES {
            spare.remove(0);
        }
        spare.push(v);
    });
}

/// The sinks of a layer's weight and bias.
pub type Sinks = (Arc<GradSink>, Arc<GradSink>);

struct Dense {
    act: Act,
    sinks: Option<Sinks>,
}

pub(super) fn f32s<'a>(s: &'a CpuStorage, l: &Layout) -> Result<View<'a>> {
    match s {
        CpuStorage::F32(v) => view(v, l),
        _ => Err(candle_core::Error::UnsupportedDTypeForOp(
            DType::F64,
            "dense",
        )),
    }
}

/// A contiguous tensor's values of type `T`, borrowed, for op `op`'s error message.
pub(crate) fn contiguous<'a, T: candle_core::WithDType>(
    s: &'a CpuStorage,
    l: &Layout,
    op: &'static str,
) -> Result<&'a [T]> {
    let (start, end) = l
        .contiguous_offsets()
        .ok_or(candle_core::Error::RequiresContiguous { op })?;
    Ok(&s.as_slice::<T>()?[start..end])
}

/// A tensor's f32 values as a strided view, borrowed.
pub(super) fn host<'a>(s: &'a Storage, l: &Layout) -> Result<View<'a>> {
    match s {
        Storage::Cpu(c) => f32s(c, l),
        _ => Err(candle_core::Error::Msg("dense runs on the CPU".into())),
    }
}

impl CustomOp3 for Dense {
    fn name(&self) -> &'static str {
        "dense"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, w) = (f32s(s1, l1)?, f32s(s2, l2)?);
        let b = contiguous::<f32>(s3, l3, "dense")?;
        let (m, k, n) = (x.rows, x.cols, w.cols);
        if w.rows != k || b.len() != n {
            return Err(candle_core::Error::Msg(format!(
                "dense: x {:?}, W {:?}, b {:?} do not fit",
                l1.dims(),
                l2.dims(),
                l3.dims()
            )));
        }
        Ok((
            CpuStorage::F32(forward(x, w, b, self.act)),
            Shape::from((m, n)),
        ))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        y: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (m, k) = x.dims2()?;
        let n = w.dim(1)?;
        // The inputs are read in place (copying W and x each minibatch cost as much as a
        // product at 64 rows); only dz, which is written, is a new buffer.
        let mut dz = g.flatten_all()?.to_vec1::<f32>()?;
        let (ys, yl) = y.storage_and_layout();
        if !yl.is_contiguous() {
            // y is this op's own output, made contiguous in cpu_fwd.
            return Err(candle_core::Error::RequiresContiguous { op: "dense" });
        }
        let yv = &host(&ys, yl)?.data[..m * n];
        let (xs, xl) = x.storage_and_layout();
        let (ws, wl) = w.storage_and_layout();
        let (xv, wv) = (host(&xs, xl)?, host(&ws, wl)?);
        let mut dw = match &self.sinks {
            Some((sw, _)) => sw.buffer(k * n),
            None => vec![0f32; k * n],
        };
        // dx is skipped when x is not tracked (the observations).
        let (dx, db) = backward(xv, wv, yv, self.act, &mut dz, x.track_op(), &mut dw);
        let dx = dx
            .map(|dx| Tensor::from_vec(dx, (m, k), x.device()))
            .transpose()?;
        if let Some((sw, sb)) = &self.sinks {
            sw.deposit(dw);
            sb.deposit(db);
            return Ok((dx, None, None));
        }
        let dev = x.device();
        Ok((
            dx,
            Some(Tensor::from_vec(dw, (k, n), dev)?),
            Some(Tensor::from_vec(db, b.shape(), dev)?),
        ))
    }
}

/// One layer's forward pass, `act(x·W + b)` into a new `[x.rows, W.cols]` buffer, as
/// [`super::stack`] runs each layer (public for `benches/gemm.rs`). Panics if the shapes
/// disagree (callers check them first).
pub fn forward(x: View, w: View, b: &[f32], act: Act) -> Vec<f32> {
    assert_eq!(b.len(), w.cols, "dense: bias length");
    // The product writes every element (zeros when x has no columns).
    let mut y = overwritable(x.rows * w.cols);
    gemm(x, w, &mut y);
    wide(
        #[inline(always)]
        || add_bias_and_activate(&mut y, b, act),
    );
    y
}

/// One layer's backward pass from `dz`, the gradient at its output `y` (turned into the
/// gradient before the activation in place), its input `x` and weights `w`: writes dW = xᵀ·dz
/// into `dw` (overwritten) and returns dx = dz·Wᵀ when `want_dx`, and db = Σ dz. Panics if
/// the shapes disagree.
pub fn backward(
    x: View,
    w: View,
    y: &[f32],
    act: Act,
    dz: &mut [f32],
    want_dx: bool,
    dw: &mut [f32],
) -> (Option<Vec<f32>>, Vec<f32>) {
    let (m, n) = (x.rows, w.cols);
    assert_eq!(dz.len(), m * n, "dense: dz is [x.rows, W.cols]");
    // An affine layer's backward pass does not read y (the heads pass none).
    assert!(
        act == Act::Identity || y.len() == m * n,
        "dense: y is [x.rows, W.cols]"
    );
    wide(
        #[inline(always)]
        || through_activation(dz, y, act),
    );
    let dx = want_dx.then(|| input_gradient(dz, w, m));
    // dW = xᵀ · dz   [k, m]·[m, n]
    gemm(x.t(), View::rows(dz, m, n), dw);
    (dx, column_sums(dz, n))
}

/// dx = dz·Wᵀ for `m` rows of dz (`[m, n]·[n, k]`), into a buffer the product overwrites.
pub(super) fn input_gradient(dz: &[f32], w: View, m: usize) -> Vec<f32> {
    let mut dx = overwritable(m * w.rows);
    gemm(View::rows(dz, m, w.cols), w.t(), &mut dx);
    dx
}

/// The sums of `n`-wide rows' columns, row after row (a layer's db = Σ dz), at the widest
/// vector width: each sum adds the same values in the same order on every path (at SSE width
/// it was 2% of a `--big` run).
pub(super) fn column_sums(rows: &[f32], n: usize) -> Vec<f32> {
    wide(
        #[inline(always)]
        || {
            let mut sums = vec![0f32; n];
            for row in rows.chunks(n) {
                sums.iter_mut().zip(row).for_each(|(s, d)| *s += d);
            }
            sums
        },
    )
}

/// dz ← dz ⊙ act'(y), from the activation's output `y`. Always inlined, as below.
#[inline(always)]
fn through_activation(dz: &mut [f32], y: &[f32], act: Act) {
    match act {
        Act::Identity => {}
        Act::Tanh => dz.iter_mut().zip(y).for_each(|(d, y)| *d *= 1.0 - y * y),
        Act::Relu => dz.iter_mut().zip(y).for_each(|(d, y)| {
            if *y <= 0.0 {
                *d = 0.0
            }
        }),
    }
}

/// y ← act(y + b) row by row (`b` has one entry per column). Always inlined, so that it is
/// compiled for the vector width of the [`wide`] caller.
#[inline(always)]
fn add_bias_and_activate(y: &mut [f32], b: &[f32], act: Act) {
    for row in y.chunks_mut(b.len()) {
        for (v, bias) in row.iter_mut().zip(b) {
            *v += bias;
        }
    }
    match act {
        Act::Identity => {}
        Act::Tanh => y.iter_mut().for_each(|v| *v = fast_tanh_f32(*v)),
        Act::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use candle_core::{Device, Var};

    fn random(shape: (usize, usize), rng: &mut Rng) -> Tensor {
        let v: Vec<f32> = (0..shape.0 * shape.1)
            .map(|_| rng.normal() as f32)
            .collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    }

    /// Spare buffers full of NaN, of exactly the lengths the layer's output and dx take, change
    /// nothing: the products overwrite every element.
    #[test]
    fn spare_buffers_leave_no_trace() {
        let mut rng = Rng::seed_from(8);
        for (m, k, n) in [(64, 16, 256), (13, 9, 5), (3, 40, 8), (5, 7, 1)] {
            let x = Var::from_tensor(&random((m, k), &mut rng)).unwrap();
            let w = Var::from_tensor(&random((k, n), &mut rng)).unwrap();
            let b = Var::from_tensor(&random((1, n), &mut rng).squeeze(0).unwrap()).unwrap();
            let run = || {
                let y = dense(x.as_tensor(), w.as_tensor(), b.as_tensor(), Act::Tanh).unwrap();
                let g = y.sqr().unwrap().sum_all().unwrap().backward().unwrap();
                let bits = |t: &Tensor| -> Vec<u32> {
                    let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                    v.into_iter().map(f32::to_bits).collect()
                };
                let dx = bits(g.get(x.as_tensor()).unwrap());
                (bits(&y), dx, bits(g.get(w.as_tensor()).unwrap()))
            };
            let fresh = run();
            SPARE.with_borrow_mut(Vec::clear);
            for _ in 0..SPARES / 2 {
                give_back(vec![f32::NAN; m * n]);
                give_back(vec![f32::NAN; m * k]);
            }
            assert_eq!(run(), fresh, "{m}x{k}x{n}");
        }
    }

    /// The op against the same layer composed of candle's own ops, values and all gradients.
    #[test]
    fn agrees_with_candle_composition() {
        let mut rng = Rng::seed_from(5);
        for act in [Act::Identity, Act::Tanh, Act::Relu] {
            for (m, k, n) in [(64, 8, 64), (16, 64, 2), (1, 7, 3), (37, 130, 17)] {
                let x = Var::from_tensor(&random((m, k), &mut rng)).unwrap();
                let w = Var::from_tensor(&random((k, n), &mut rng)).unwrap();
                let b = Var::from_tensor(&random((1, n), &mut rng).squeeze(0).unwrap()).unwrap();
                let wt = random((m, n), &mut rng);
                let ours = dense(x.as_tensor(), w.as_tensor(), b.as_tensor(), act).unwrap();
                let z = x
                    .as_tensor()
                    .matmul(w.as_tensor())
                    .unwrap()
                    .broadcast_add(b.as_tensor())
                    .unwrap();
                let theirs = match act {
                    Act::Identity => z,
                    Act::Tanh => z.tanh().unwrap(),
                    Act::Relu => z.relu().unwrap(),
                };
                assert!(max_diff(&ours, &theirs) < 1e-4, "{act:?} {m}x{k}x{n}");
                let go = (&ours * &wt)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .backward()
                    .unwrap();
                let gt = (&theirs * &wt)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .backward()
                    .unwrap();
                for (name, v) in [("x", &x), ("W", &w), ("b", &b)] {
                    let d = max_diff(
                        go.get(v.as_tensor()).unwrap(),
                        gt.get(v.as_tensor()).unwrap(),
                    );
                    assert!(d < 1e-3, "{act:?} {m}x{k}x{n}: d{name} off by {d}");
                }
                // Observations are not tracked: no dx, the same dW.
                let obs = x.as_tensor().detach();
                let gd = (dense(&obs, w.as_tensor(), b.as_tensor(), act).unwrap() * &wt)
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .backward()
                    .unwrap();
                assert!(gd.get(&obs).is_none());
                let dw = max_diff(
                    gd.get(w.as_tensor()).unwrap(),
                    go.get(w.as_tensor()).unwrap(),
                );
                assert_eq!(dw, 0.0, "{act:?} {m}x{k}x{n}");
            }
        }
    }
}
