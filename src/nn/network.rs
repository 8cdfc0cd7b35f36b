//! The actor and critic MLPs (f32), their parameters, and orthogonal initialisation.
//!
//! The actor is a shared trunk with one linear head per distribution parameter (μ and ln σ, or
//! the raw α and β), as in the paper; for the Gaussian, ln σ can instead be one state-independent
//! parameter per action dimension (SB3's default). The critic is a separate MLP. Weights are
//! stored `[in, out]` so a layer is one `x · W + b`.
//!
//! Parameters live in one ordered [`Params`] set, addressed by names like `actor.trunk.0.weight`,
//! which is also how checkpoints store them.

use candle_core::{DType, Device, Result, Tensor, Var};
use nalgebra::DMatrix;

use std::sync::Arc;

use super::dense::{Act, GradSink};
use super::stack::{anchor, stack, Layer};
use crate::rng::Rng;

/// Hidden-layer activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    Tanh,
    Relu,
}

impl Activation {
    fn act(self) -> Act {
        match self {
            Activation::Tanh => Act::Tanh,
            Activation::Relu => Act::Relu,
        }
    }
}

/// How the Gaussian's ln σ is produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LogStd {
    /// One learned parameter per action dimension (SB3's default).
    StateIndependent,
    /// A head of the actor's trunk, like the other parameter.
    Head,
}

/// Named trainable tensors, in a fixed order.
#[derive(Default)]
pub struct Params {
    pub vars: Vec<(String, Var)>,
    /// Beside each variable, the sink its layer's backward pass leaves its gradient in (the
    /// dense layers' weights and biases), or `None` (candle's gradient store has it).
    sinks: Vec<Option<Arc<GradSink>>>,
}

impl Params {
    fn push(&mut self, name: String, t: Tensor) -> Result<Var> {
        self.push_with(name, t, None)
    }

    /// A variable whose gradient arrives in the sink returned with it.
    fn push_sunk(&mut self, name: String, t: Tensor) -> Result<(Var, Arc<GradSink>)> {
        let sink = Arc::new(GradSink::default());
        Ok((self.push_with(name, t, Some(sink.clone()))?, sink))
    }

    fn push_with(&mut self, name: String, t: Tensor, sink: Option<Arc<GradSink>>) -> Result<Var> {
        let v = Var::from_tensor(&t)?;
        self.vars.push((name, v.clone()));
        self.sinks.push(sink);
        Ok(v)
    }

    /// Back-propagates `loss` and returns every variable's gradient, flattened, in the order
    /// of `vars` (zeros for one the loss does not depend on). Whatever an earlier backward
    /// pass left in the sinks and nobody took is dropped first.
    pub fn gradients(&self, loss: &Tensor) -> Result<Vec<Vec<f32>>> {
        self.sinks.iter().flatten().for_each(|s| drop(s.take()));
        let grads = loss.backward()?;
        self.vars
            .iter()
            .zip(&self.sinks)
            .map(|((_, var), sink)| {
                let taken = match sink {
                    Some(s) => s.take(),
                    None => match grads.get(var.as_tensor()) {
                        Some(t) => Some(t.flatten_all()?.to_vec1::<f32>()?),
                        None => None,
                    },
                };
                Ok(taken.unwrap_or_else(|| vec![0.0; var.elem_count()]))
            })
            .collect()
    }

    /// Hands gradients taken with [`gradients`](Self::gradients) back, once used, as the
    /// buffers the next backward pass writes its weight gradients into.
    pub fn recycle(&self, grads: Vec<Vec<f32>>) {
        for (sink, g) in self.sinks.iter().zip(grads) {
            if let Some(s) = sink {
                s.give_spare(g);
            }
        }
    }

    pub fn get(&self, name: &str) -> Option<&Var> {
        self.vars.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }

    /// Number of scalar parameters.
    pub fn count(&self) -> usize {
        self.vars.iter().map(|(_, v)| v.elem_count()).sum()
    }
}

/// An orthogonal `[rows, cols]` matrix scaled by `gain` (Saxe et al.; what
/// `torch.nn.init.orthogonal_` does): QR of a Gaussian matrix with the signs of R's diagonal.
pub fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut Rng) -> DMatrix<f64> {
    let (r, c) = (rows.max(cols), rows.min(cols));
    let a = DMatrix::from_fn(r, c, |_, _| rng.normal());
    let qr = a.qr();
    let mut q = qr.q();
    let rd = qr.r();
    for j in 0..c {
        if rd[(j, j)] < 0.0 {
            q.column_mut(j).neg_mut();
        }
    }
    let q = if rows >= cols { q } else { q.transpose() };
    q * gain
}

/// One dense layer, its weight orthogonal with `gain` and its bias zero.
#[allow(clippy::too_many_arguments)]
fn linear(
    p: &mut Params,
    name: &str,
    inp: usize,
    out: usize,
    gain: f64,
    act: Act,
    rng: &mut Rng,
) -> Result<Layer> {
    // Stored [in, out]: the orthogonal matrix of torch's [out, in] layout, transposed.
    let m = orthogonal(out, inp, gain, rng).transpose();
    let w: Vec<f32> = (0..inp)
        .flat_map(|i| (0..out).map(move |o| (i, o)))
        .map(|(i, o)| m[(i, o)] as f32)
        .collect();
    let (w, sw) = p.push_sunk(
        format!("{name}.weight"),
        Tensor::from_vec(w, (inp, out), &Device::Cpu)?,
    )?;
    let (b, sb) = p.push_sunk(
        format!("{name}.bias"),
        Tensor::zeros(out, DType::F32, &Device::Cpu)?,
    )?;
    Ok(Layer {
        w,
        b,
        act,
        sinks: (sw, sb),
    })
}

/// The hidden layers of an MLP (gain √2).
fn mlp(
    p: &mut Params,
    name: &str,
    inp: usize,
    hidden: &[usize],
    act: Activation,
    rng: &mut Rng,
) -> Result<Arc<[Layer]>> {
    let mut d = inp;
    let mut layers = Vec::new();
    for (i, &h) in hidden.iter().enumerate() {
        let name = format!("{name}.{i}");
        layers.push(linear(p, &name, d, h, 2f64.sqrt(), act.act(), rng)?);
        d = h;
    }
    Ok(layers.into())
}

/// Shape of the networks.
#[derive(Clone, Debug, PartialEq)]
pub struct NetSpec {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    pub activation: Activation,
    /// `Some` for the Gaussian: how ln σ is made, and its initial value.
    pub log_std: Option<(LogStd, f64)>,
}

/// The actor's raw heads for a batch: `[batch, act_dim]` each, f32.
pub struct Heads {
    pub p0: Tensor,
    pub p1: Tensor,
}

pub struct ActorCritic {
    pub params: Params,
    /// Names of the actor's parameters come first in `params`; this many of them.
    pub n_actor: usize,
    /// The actor's trunk and heads (one, or two without a state-independent ln σ), and the
    /// critic's trunk and value head, each network run as one op.
    actor: (Arc<[Layer]>, Arc<[Layer]>),
    log_std: Option<Var>,
    critic: (Arc<[Layer]>, Arc<[Layer]>),
    anchor: Var,
    pub spec: NetSpec,
}

impl ActorCritic {
    /// Builds and initialises the networks with CleanRL's gains: √2 hidden, 0.01 policy heads,
    /// 1 value head, zero biases.
    pub fn new(spec: NetSpec, rng: &mut Rng) -> Result<Self> {
        let mut p = Params::default();
        let trunk = mlp(
            &mut p,
            "actor.trunk",
            spec.obs_dim,
            &spec.actor_hidden,
            spec.activation,
            rng,
        )?;
        let h = *spec.actor_hidden.last().unwrap_or(&spec.obs_dim);
        let (a, id) = (spec.act_dim, Act::Identity);
        let mut heads = vec![linear(&mut p, "actor.head0", h, a, 0.01, id, rng)?];
        let log_std = match spec.log_std {
            Some((LogStd::StateIndependent, init)) => {
                let t = Tensor::full(init as f32, (1, a), &Device::Cpu)?;
                Some(p.push("actor.log_std".into(), t)?)
            }
            _ => {
                heads.push(linear(&mut p, "actor.head1", h, a, 0.01, id, rng)?);
                None
            }
        };
        let n_actor = p.vars.len();
        let critic = mlp(
            &mut p,
            "critic.trunk",
            spec.obs_dim,
            &spec.critic_hidden,
            spec.activation,
            rng,
        )?;
        let hc = *spec.critic_hidden.last().unwrap_or(&spec.obs_dim);
        let value = linear(&mut p, "critic.value", hc, 1, 1.0, id, rng)?;
        // A head-produced ln σ starts at its configured value through the bias.
        if let (Some((LogStd::Head, init)), Some(h1)) = (spec.log_std, heads.get(1)) {
            h1.b.set(&Tensor::full(init as f32, a, &Device::Cpu)?)?;
        }
        Ok(ActorCritic {
            params: p,
            n_actor,
            actor: (trunk, heads.into()),
            log_std,
            critic: (critic, Arc::new([value])),
            anchor: anchor()?,
            spec,
        })
    }

    /// The actor's raw heads for observations `[batch, obs_dim]`.
    pub fn actor(&self, obs: &Tensor) -> Result<Heads> {
        let (trunk, heads) = &self.actor;
        let out = stack(obs, &self.anchor, trunk, heads)?;
        match &self.log_std {
            Some(ls) => Ok(Heads {
                p1: ls.as_tensor().broadcast_as(out.shape())?,
                p0: out,
            }),
            None => {
                let a = self.spec.act_dim;
                Ok(Heads {
                    p0: out.narrow(1, 0, a)?,
                    p1: out.narrow(1, a, a)?,
                })
            }
        }
    }

    /// State values `[batch]`.
    pub fn value(&self, obs: &Tensor) -> Result<Tensor> {
        let (trunk, head) = &self.critic;
        stack(obs, &self.anchor, trunk, head)?.squeeze(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The gradients the dense layers leave in their sinks are candle's for the same network
    /// composed of candle's own ops (matmul, broadcast add, tanh), for every parameter, and
    /// nothing an earlier, uncollected backward pass left is carried over.
    #[test]
    fn sunk_gradients_match_candle_composition() {
        let spec = NetSpec {
            obs_dim: 5,
            act_dim: 2,
            actor_hidden: vec![7, 6],
            critic_hidden: vec![4],
            activation: Activation::Tanh,
            log_std: Some((LogStd::StateIndependent, -0.5)),
        };
        let net = ActorCritic::new(spec, &mut Rng::seed_from(2)).unwrap();
        let mut rng = Rng::seed_from(3);
        let obs: Vec<f32> = (0..9 * 5).map(|_| rng.normal() as f32).collect();
        let x = Tensor::from_vec(obs, (9, 5), &Device::Cpu).unwrap();
        let loss_of = |p0: &Tensor, p1: &Tensor, v: &Tensor| {
            let a = p0.sqr().unwrap().sum_all().unwrap();
            let b = p1.exp().unwrap().sum_all().unwrap();
            let c = (v * 3.0).unwrap().sin().unwrap().sum_all().unwrap();
            ((a + b).unwrap() + c).unwrap()
        };
        let h = net.actor(&x).unwrap();
        let loss = loss_of(&h.p0, &h.p1, &net.value(&x).unwrap());
        loss.backward().unwrap(); // left in the sinks, never taken
        let got = net.params.gradients(&loss).unwrap();

        let var = |name: &str| net.params.get(name).unwrap().as_tensor().clone();
        let layer = |h: &Tensor, name: &str, tanh: bool| {
            let w = var(&format!("{name}.weight"));
            let b = var(&format!("{name}.bias"));
            let z = h.matmul(&w).unwrap().broadcast_add(&b).unwrap();
            if tanh {
                z.tanh().unwrap()
            } else {
                z
            }
        };
        let t = layer(&layer(&x, "actor.trunk.0", true), "actor.trunk.1", true);
        let p0 = layer(&t, "actor.head0", false);
        let p1 = var("actor.log_std").broadcast_as(p0.shape()).unwrap();
        let v = layer(&layer(&x, "critic.trunk.0", true), "critic.value", false)
            .squeeze(1)
            .unwrap();
        let grads = loss_of(&p0, &p1, &v).backward().unwrap();
        assert_eq!(got.len(), net.params.vars.len());
        for ((name, v), g) in net.params.vars.iter().zip(&got) {
            let want = grads.get(v.as_tensor()).unwrap();
            let want = want.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(g.len(), want.len(), "{name}");
            for (a, b) in g.iter().zip(&want) {
                assert!((a - b).abs() < 1e-4 * (1.0 + b.abs()), "{name}: {a} vs {b}");
            }
        }
        assert!(got.iter().flatten().any(|&g| g != 0.0));
        // Buffers handed back are overwritten whole: the same gradients again, to the bit.
        net.params
            .recycle(got.iter().map(|g| vec![f32::NAN; g.len()]).collect());
        assert_eq!(net.params.gradients(&loss).unwrap(), got);
    }

    #[test]
    fn orthogonal_is_orthogonal_with_gain() {
        let mut rng = Rng::seed_from(1);
        for (r, c) in [(64, 8), (8, 64), (33, 33)] {
            let m = orthogonal(r, c, 2.0, &mut rng);
            let g = if r >= c {
                m.transpose() * &m
            } else {
                &m * m.transpose()
            };
            let k = r.min(c);
            for i in 0..k {
                for j in 0..k {
                    let want = if i == j { 4.0 } else { 0.0 };
                    assert!(
                        (g[(i, j)] - want).abs() < 1e-10,
                        "({r},{c}) G[{i},{j}] = {}",
                        g[(i, j)]
                    );
                }
            }
        }
    }

    #[test]
    fn shapes_and_initial_heads() {
        let spec = NetSpec {
            obs_dim: 8,
            act_dim: 2,
            actor_hidden: vec![64, 64],
            critic_hidden: vec![128, 128],
            activation: Activation::Tanh,
            log_std: Some((LogStd::StateIndependent, -0.5)),
        };
        let net = ActorCritic::new(spec, &mut Rng::seed_from(0)).unwrap();
        let obs = Tensor::ones((5, 8), DType::F32, &Device::Cpu).unwrap();
        let h = net.actor(&obs).unwrap();
        assert_eq!(h.p0.dims(), &[5, 2]);
        assert_eq!(h.p1.to_vec2::<f32>().unwrap()[4], vec![-0.5, -0.5]);
        // The 0.01-gain head keeps initial means near zero.
        assert!(
            h.p0.abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
                < 0.1
        );
        assert_eq!(net.value(&obs).unwrap().dims(), &[5]);
        // 8·64+64 + 64·64+64 + 64·2+2 + 2 (log_std) + 8·128+128 + 128·128+128 + 128+1
        assert_eq!(
            net.params.count(),
            576 + 4160 + 130 + 2 + 1152 + 16512 + 129
        );
        assert_eq!(net.n_actor, 7);
    }

    #[test]
    fn same_seed_same_weights() {
        let spec = NetSpec {
            obs_dim: 3,
            act_dim: 1,
            actor_hidden: vec![4],
            critic_hidden: vec![4],
            activation: Activation::Relu,
            log_std: None,
        };
        let a = ActorCritic::new(spec.clone(), &mut Rng::seed_from(9)).unwrap();
        let b = ActorCritic::new(spec, &mut Rng::seed_from(9)).unwrap();
        for ((na, va), (nb, vb)) in a.params.vars.iter().zip(&b.params.vars) {
            assert_eq!(na, nb);
            let x = va.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(x, vb.flatten_all().unwrap().to_vec1::<f32>().unwrap());
        }
    }
}
