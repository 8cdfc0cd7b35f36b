//! A whole MLP as one candle op: a trunk of dense layers, then one or more heads on the
//! trunk's output, their outputs side by side.
//!
//! Why: with each layer its own op, candle's backward pass gives every activation between
//! layers a zeroed buffer and adds the incoming gradient into it, and each layer copies that
//! gradient out again: 8 to 10% of a crane-kumaraswamy run in `zeros_like`, `add`, the
//! gradient store and the allocator. Here the activations stay in the op and the backward
//! pass runs layer after layer on its own buffers. Each layer does exactly what
//! [`super::dense`] does, and the gradients between layers are summed as candle sums them
//! (from +0, so a −0 arrives as +0), so the results are the same to the bit.

use std::sync::{Arc, Mutex, PoisonError};

use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Storage, Tensor, Var};

use super::dense::{self, f32s, host, Act, Sinks};
use super::gemm::{gemm, View};
use super::wide::wide;

/// One dense layer of a [`stack`]: `act(x·W + b)`, its gradients left in `sinks`.
#[derive(Clone)]
pub struct Layer {
    pub w: Var,
    pub b: Var,
    pub act: Act,
    pub sinks: Sinks,
}

/// `x` through `trunk`, then through each of `heads`, the heads' outputs side by side:
/// `[batch, Σ head widths]`. Heads are affine (`Act::Identity`; others are refused). The
/// weights' gradients arrive in the layers' sinks; `anchor` is any variable that is not a
/// parameter (candle follows an op backwards only when one of its inputs is a variable, and the
/// observations are not).
pub fn stack(
    x: &Tensor,
    anchor: &Var,
    trunk: &Arc<[Layer]>,
    heads: &Arc<[Layer]>,
) -> Result<Tensor> {
    if let Some(head) = heads.iter().find(|h| h.act != Act::Identity) {
        return Err(candle_core::Error::Msg(format!(
            "stack: a head with activation {:?} (heads are affine)",
            head.act
        )));
    }
    x.apply_op2(
        anchor.as_tensor(),
        Stack {
            trunk: trunk.clone(),
            heads: heads.clone(),
            outputs: Mutex::default(),
        },
    )
}

/// A zero-sized variable to pass as a [`stack`]'s anchor.
pub fn anchor() -> Result<Var> {
    Var::zeros(0, candle_core::DType::F32, &candle_core::Device::Cpu)
}

struct Stack {
    trunk: Arc<[Layer]>,
    heads: Arc<[Layer]>,
    /// The trunk layers' outputs, kept by the forward pass for the backward pass.
    outputs: Mutex<Vec<Vec<f32>>>,
}

/// The trunk's activations, no longer needed once the graph that holds the op is dropped,
/// become buffers for the next products.
impl Drop for Stack {
    fn drop(&mut self) {
        let outputs = self
            .outputs
            .get_mut()
            .unwrap_or_else(PoisonError::into_inner);
        outputs.drain(..).for_each(dense::give_back);
    }
}

/// A contiguous f32 tensor's values (a bias), borrowed.
fn contiguous<'a>(s: &'a Storage, l: &Layout) -> Result<&'a [f32]> {
    match s {
        Storage::Cpu(c) => dense::contiguous::<f32>(c, l, "stack"),
        _ => Err(candle_core::Error::RequiresContiguous { op: "stack" }),
    }
}

impl Layer {
    /// Outputs per row.
    fn width(&self) -> usize {
        self.w.dim(1).unwrap_or(0)
    }

    /// [`dense::forward`] on this layer's parameters, for row-major or strided x.
    fn forward(&self, x: View) -> Result<Vec<f32>> {
        let (ws, wl) = self.w.storage_and_layout();
        let (bs, bl) = self.b.storage_and_layout();
        let w = host(&ws, wl)?;
        let bias = contiguous(&bs, bl)?;
        if w.rows != x.cols || bias.len() != w.cols {
            return Err(candle_core::Error::Msg(format!(
                "stack: a layer of {} × {} (bias {}) after {} inputs",
                w.rows,
                w.cols,
                bias.len(),
                x.cols
            )));
        }
        Ok(dense::forward(x, w, bias, self.act))
    }

    /// [`dense::backward`] from `dz`, the gradient at this layer's output `y`, its input `x`:
    /// leaves dW and db in the sinks and returns dx, as candle would hand it on (summed into
    /// +0, which turns a −0 into +0), when `want_dx`.
    fn backward(
        &self,
        x: View,
        y: &[f32],
        mut dz: Vec<f32>,
        want_dx: bool,
    ) -> Result<Option<Vec<f32>>> {
        let (ws, wl) = self.w.storage_and_layout();
        let w = host(&ws, wl)?;
        let (sw, sb) = &self.sinks;
        let mut dw = sw.buffer(x.cols * w.cols);
        let (mut dx, db) = dense::backward(x, w, y, self.act, &mut dz, want_dx, &mut dw);
        dense::give_back(dz);
        if let Some(dx) = dx.as_mut() {
            as_candle_hands_on(dx);
        }
        sw.deposit(dw);
        sb.deposit(db);
        Ok(dx)
    }
}

/// A gradient as candle hands it to the op below: summed into +0, which turns a −0 into +0
/// (at the widest vector width; the same bits on every path).
fn as_candle_hands_on(dx: &mut [f32]) {
    wide(
        #[inline(always)]
        || dx.iter_mut().for_each(|v| *v += 0.0),
    )
}

impl Stack {
    fn widths(&self) -> Vec<usize> {
        self.heads.iter().map(Layer::width).collect()
    }

    /// The heads' weights side by side (`[k, Σ widths]`, row-major) and their biases, checked
    /// against `k` inputs.
    fn joined_heads(&self, k: usize) -> Result<(Vec<f32>, Vec<f32>)> {
        let total: usize = self.widths().iter().sum();
        let (mut w, mut b) = (dense::overwritable(k * total), Vec::with_capacity(total));
        let mut at = 0;
        for head in self.heads.iter() {
            let (ws, wl) = head.w.storage_and_layout();
            let (bs, bl) = head.b.storage_and_layout();
            let hw = host(&ws, wl)?;
            let hb = contiguous(&bs, bl)?;
            if hw.rows != k || hb.len() != hw.cols {
                return Err(candle_core::Error::Msg(format!(
                    "stack: a head of {} × {} (bias {}) after {k} inputs",
                    hw.rows,
                    hw.cols,
                    hb.len()
                )));
            }
            for i in 0..k {
                for j in 0..hw.cols {
                    w[i * total + at + j] = hw.data[i * hw.rs + j * hw.cs];
                }
            }
            b.extend_from_slice(hb);
            at += hw.cols;
        }
        Ok((w, b))
    }

    /// The backward pass of two or more heads from `g`, the gradient at their joined output,
    /// on the trunk's output `h`: dW and db of all heads in one product over `g` (each element
    /// the same chain as its own head's), then dx = Σ dz·Wᵀ head by head, as
    /// [`Layer::backward`] forms and candle sums them, when `want_dh`.
    fn heads_backward(&self, h: View, g: &[f32], want_dh: bool) -> Result<Option<Vec<f32>>> {
        let (m, k) = (h.rows, h.cols);
        let widths = self.widths();
        let total: usize = widths.iter().sum();
        let mut dw = dense::overwritable(k * total);
        gemm(h.t(), View::rows(g, m, total), &mut dw);
        let db = dense::column_sums(g, total);
        let mut dh: Option<Vec<f32>> = None;
        let mut at = 0;
        for (head, &n) in self.heads.iter().zip(&widths) {
            let (sw, sb) = &head.sinks;
            let mut hw = sw.buffer(k * n);
            for (i, row) in hw.chunks_exact_mut(n).enumerate() {
                row.copy_from_slice(&dw[i * total + at..][..n]);
            }
            sw.deposit(hw);
            sb.deposit(db[at..at + n].to_vec());
            if want_dh {
                let dz: Vec<f32> = g
                    .chunks(total)
                    .flat_map(|r| r[at..][..n].iter().copied())
                    .collect();
                let (ws, wl) = head.w.storage_and_layout();
                let mut dx = dense::input_gradient(&dz, host(&ws, wl)?, m);
                as_candle_hands_on(&mut dx);
                match dh.as_mut() {
                    Some(sum) => {
                        sum.iter_mut().zip(&dx).for_each(|(s, d)| *s += d);
                        dense::give_back(dx);
                    }
                    None => dh = Some(dx),
                }
            }
            at += n;
        }
        dense::give_back(dw);
        Ok(dh)
    }

    /// What trunk layer `i` reads, from the trunk's `outputs` of `m` rows: `None` for the first,
    /// which reads the op's input.
    fn trunk_output<'a>(&self, outputs: &'a [Vec<f32>], i: usize, m: usize) -> Option<View<'a>> {
        let h = outputs.get(i.checked_sub(1)?)?;
        Some(View::rows(h, m, self.trunk[i - 1].width()))
    }
}

impl CustomOp2 for Stack {
    fn name(&self) -> &'static str {
        "stack"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        _: &CpuStorage,
        _: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = f32s(s1, l1)?;
        let m = x.rows;
        let mut outputs: Vec<Vec<f32>> = Vec::with_capacity(self.trunk.len());
        for (i, layer) in self.trunk.iter().enumerate() {
            let input = self.trunk_output(&outputs, i, m).unwrap_or(x);
            outputs.push(layer.forward(input)?);
        }
        let h = self
            .trunk_output(&outputs, self.trunk.len(), m)
            .unwrap_or(x);
        let total: usize = self.widths().iter().sum();
        let out = match &self.heads[..] {
            [head] => head.forward(h)?,
            _ => {
                // One product with the heads' weights side by side: each output is the same
                // chain of multiply-adds as its own head's, and its columns are already the
                // heads' outputs side by side.
                let (w, b) = self.joined_heads(h.cols)?;
                let out = dense::forward(h, View::rows(&w, h.cols, total), &b, Act::Identity);
                dense::give_back(w);
                out
            }
        };
        let mut kept = self.outputs.lock().unwrap_or_else(PoisonError::into_inner);
        std::mem::replace(&mut *kept, outputs)
            .into_iter()
            .for_each(dense::give_back);
        Ok((CpuStorage::F32(out), Shape::from((m, total))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        _: &Tensor,
        _: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        // Held, not taken: a graph may be walked backwards more than once.
        let outputs = self.outputs.lock().unwrap_or_else(PoisonError::into_inner);
        let mut g = grad.flatten_all()?.to_vec1::<f32>()?;
        let (xs, xl) = x.storage_and_layout();
        let xv = host(&xs, xl)?;
        let m = xv.rows;
        let want_x = x.track_op();
        // The heads, on the trunk's output.
        let h = self
            .trunk_output(&outputs, self.trunk.len(), m)
            .unwrap_or(xv);
        let want_dh = want_x || !outputs.is_empty();
        let mut dh = if self.heads.len() == 1 {
            self.heads[0].backward(h, &[], std::mem::take(&mut g), want_dh)?
        } else {
            self.heads_backward(h, &g, want_dh)?
        };
        dense::give_back(g);
        // The trunk, last layer first.
        for (i, layer) in self.trunk.iter().enumerate().rev() {
            let Some(g) = dh.take() else { break };
            let input = self.trunk_output(&outputs, i, m).unwrap_or(xv);
            dh = layer.backward(input, &outputs[i], g, i > 0 || want_x)?;
        }
        let dx = match (want_x, dh) {
            (true, Some(dx)) => Some(Tensor::from_vec(dx, x.shape(), x.device())?),
            _ => None,
        };
        Ok((dx, None))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::dense::{dense_into, GradSink};
    use crate::rng::Rng;
    use candle_core::Device;

    fn layer(inp: usize, out: usize, act: Act, rng: &mut Rng) -> Layer {
        let mut t = |n: usize, shape: &[usize]| {
            let v: Vec<f32> = (0..n).map(|_| rng.normal() as f32).collect();
            Var::from_tensor(&Tensor::from_vec(v, shape, &Device::Cpu).unwrap()).unwrap()
        };
        Layer {
            w: t(inp * out, &[inp, out]),
            b: t(out, &[out]),
            act,
            sinks: (Arc::new(GradSink::default()), Arc::new(GradSink::default())),
        }
    }

    fn taken(layers: &[&Layer]) -> Vec<Vec<u32>> {
        let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect();
        let mut out = Vec::new();
        for l in layers {
            out.push(bits(l.sinks.0.take().unwrap()));
            out.push(bits(l.sinks.1.take().unwrap()));
        }
        out
    }

    /// A head that is not affine is refused (the backward pass takes heads as affine).
    #[test]
    fn a_head_with_an_activation_is_refused() {
        let mut rng = Rng::seed_from(12);
        let trunk: Arc<[Layer]> = vec![layer(3, 4, Act::Tanh, &mut rng)].into();
        let heads: Arc<[Layer]> = vec![layer(4, 2, Act::Tanh, &mut rng)].into();
        let x = Tensor::zeros((2, 3), candle_core::DType::F32, &Device::Cpu).unwrap();
        let err = stack(&x, &anchor().unwrap(), &trunk, &heads).unwrap_err();
        assert!(err.to_string().contains("heads are affine"), "{err}");
    }

    /// The stack against the same layers as separate dense ops, outputs and every gradient
    /// bit for bit: two heads or one, tanh and ReLU, no trunk, a tracked input, ragged sizes,
    /// and a loss whose gradient has exact zeros of both signs.
    #[test]
    fn a_stack_is_its_layers_to_the_bit() {
        let mut rng = Rng::seed_from(11);
        let anchor = anchor().unwrap();
        for (trunk_sizes, heads, act, track, m) in [
            (vec![7, 33], 2, Act::Tanh, false, 13),
            (vec![16], 1, Act::Relu, false, 13),
            (vec![], 2, Act::Tanh, false, 13),
            (vec![9, 5], 1, Act::Tanh, true, 13),
            (vec![9, 5], 2, Act::Tanh, false, 1),
        ] {
            let (inp, out) = (6, 3);
            let mut d = inp;
            let trunk: Arc<[Layer]> = trunk_sizes
                .iter()
                .map(|&h| {
                    let l = layer(d, h, act, &mut rng);
                    d = h;
                    l
                })
                .collect();
            let heads: Arc<[Layer]> = (0..heads)
                .map(|_| layer(d, out, Act::Identity, &mut rng))
                .collect();
            let xv: Vec<f32> = (0..m * inp).map(|_| rng.normal() as f32).collect();
            let x0 = Tensor::from_vec(xv, (m, inp), &Device::Cpu).unwrap();
            let xvar = Var::from_tensor(&x0).unwrap();
            let x = if track { xvar.as_tensor().clone() } else { x0 };
            // A loss with some exactly-zero gradients: relu of half the outputs.
            let loss = |y: &Tensor| {
                let wt: Vec<f32> = (0..y.elem_count()).map(|i| (i % 5) as f32 - 2.0).collect();
                let wt = Tensor::from_vec(wt, y.shape(), &Device::Cpu).unwrap();
                ((y * wt).unwrap().relu().unwrap().sum_all().unwrap()
                    + y.sqr().unwrap().sum_all().unwrap())
                .unwrap()
            };
            let ours = stack(&x, &anchor, &trunk, &heads).unwrap();
            let g_ours = loss(&ours).backward().unwrap();
            let all: Vec<&Layer> = trunk.iter().chain(heads.iter()).collect();
            let got = taken(&all);

            let mut h = x.clone();
            for l in trunk.iter() {
                h = dense_into(&h, l.w.as_tensor(), l.b.as_tensor(), l.act, &l.sinks).unwrap();
            }
            let outs: Vec<Tensor> = heads
                .iter()
                .map(|l| dense_into(&h, l.w.as_tensor(), l.b.as_tensor(), l.act, &l.sinks).unwrap())
                .collect();
            let theirs = Tensor::cat(&outs, 1).unwrap();
            let g_theirs = loss(&theirs).backward().unwrap();
            let bits = |t: &Tensor| -> Vec<u32> {
                t.flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
                    .into_iter()
                    .map(f32::to_bits)
                    .collect()
            };
            assert_eq!(bits(&ours), bits(&theirs), "{trunk_sizes:?}");
            assert_eq!(got, taken(&all), "{trunk_sizes:?}");
            if track {
                let dx = |g: &candle_core::backprop::GradStore| bits(g.get(&x).unwrap());
                assert_eq!(dx(&g_ours), dx(&g_theirs));
            }
        }
    }
}
