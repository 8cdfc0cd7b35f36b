//! `crane-rl dist`: the shape of one action distribution, in action space: the log-density at
//! chosen actions, the entropy, the mean and the mode. Log-densities and entropies come from
//! the code training runs (the fused kernels), not from a second copy of the formulas.

use std::io::Write;

use super::emit;
use crate::error::{Error, Result};
use crate::json;
use crate::policy::{self, ActionDistribution};

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DistFormat {
    Csv,
    Json,
}

#[derive(clap::Args, Debug)]
pub struct DistArgs {
    /// Family: gaussian, kumaraswamy or beta.
    #[arg(long)]
    pub family: String,
    /// 1 ≤ α ≤ 1e6 (kumaraswamy, beta).
    #[arg(long, allow_hyphen_values = true)]
    pub alpha: Option<f64>,
    /// 1 ≤ β ≤ 1e6 (kumaraswamy, beta).
    #[arg(long, allow_hyphen_values = true)]
    pub beta: Option<f64>,
    /// μ of u before the tanh (gaussian).
    #[arg(long, allow_hyphen_values = true)]
    pub mu: Option<f64>,
    /// σ > 0 of u before the tanh (gaussian).
    #[arg(long, allow_hyphen_values = true)]
    pub sigma: Option<f64>,
    /// Actions in [-1, 1] at which to print the log-density, comma-separated.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub at: Vec<f64>,
    #[arg(long, value_enum, default_value_t = DistFormat::Csv)]
    pub format: DistFormat,
}

/// A registered family with its natural parameters, checked.
struct Chosen {
    family: &'static policy::Family,
    dist: Box<dyn ActionDistribution>,
    /// (α, β) or (μ, σ): the family's natural parameters, in `Family::params` order.
    p: f64,
    q: f64,
}

/// What `dist` prints.
struct Shape {
    log_prob: Vec<(f64, f64)>,
    entropy: f64,
    mean: f64,
    mode: f64,
}

/// The flags that take a natural parameter, each the name a family gives its parameter
/// (`Family::params`).
pub(super) const PARAM_FLAGS: [&str; 4] = ["alpha", "beta", "mu", "sigma"];

/// Every parameter flag with its value.
fn flags(args: &DistArgs) -> [(&'static str, Option<f64>); 4] {
    let values = [args.alpha, args.beta, args.mu, args.sigma];
    std::array::from_fn(|i| (PARAM_FLAGS[i], values[i]))
}

/// The family `--family` names, with the flags of its two natural parameters (each given and
/// finite, in the family's range) and no other parameter flag.
fn parse_family(args: &DistArgs) -> Result<Chosen> {
    let name = args.family.as_str();
    let family = policy::family(name).map_err(|_| {
        Error::usage(format!(
            "--family: unknown family `{name}` (known: {})",
            policy::FAMILIES.join(", ")
        ))
    })?;
    let given = flags(args);
    if let Some((flag, _)) = given
        .iter()
        .find(|(flag, v)| v.is_some() && !family.params.contains(flag))
    {
        return Err(Error::usage(format!(
            "--{flag} does not apply to --family {name}"
        )));
    }
    let mut values = [0.0; 2];
    for (value, param) in values.iter_mut().zip(family.params) {
        let v = given
            .iter()
            .find(|(flag, _)| *flag == param)
            .and_then(|f| f.1);
        let v = v.ok_or_else(|| Error::usage(format!("--family {name} needs --{param}")))?;
        if !v.is_finite() {
            return Err(Error::usage(format!(
                "--{param} {v} is not a finite number"
            )));
        }
        *value = v;
    }
    let dist = (family.make)();
    let [p, q] = values;
    if let Some((i, why)) = dist.natural_problem(p, q) {
        return Err(Error::usage(format!(
            "--{} {} {why}",
            family.params[i], values[i]
        )));
    }
    Ok(Chosen { family, dist, p, q })
}

/// Log-densities at the interior actions and the entropy, through the code PPO's loss runs
/// ([`policy::evaluate`]: the family's `log_prob_and_entropy`, its fused kernel if it has one)
/// at the raw heads that give the parameters. The squashed Gaussian's training entropy is that
/// of u, so its action-space entropy is integrated instead.
fn training_path(c: &Chosen, interior: &[f64]) -> Result<(Vec<f64>, f64)> {
    let d = &*c.dist;
    let [h0, h1] = d.heads_of(c.p, c.q);
    // The centre is appended for the entropy, which does not depend on the action.
    let latents: Vec<f64> = interior
        .iter()
        .chain([&0.0])
        .map(|&x| d.latent_of_action(x))
        .collect();
    let n = latents.len();
    let (mut lp, en) = policy::evaluate(d, &vec![h0; n], &vec![h1; n], &latents)?;
    lp.truncate(n - 1);
    Ok((lp, d.action_entropy(c.p, c.q, en[n - 1])))
}

fn shape(c: &Chosen, at: &[f64]) -> Result<Shape> {
    for (i, &x) in at.iter().enumerate() {
        if !(-1.0..=1.0).contains(&x) {
            return Err(Error::usage(format!(
                "--at: action {} ({x}) is outside [-1, 1]",
                i + 1
            )));
        }
    }
    let interior: Vec<f64> = at.iter().copied().filter(|x| x.abs() < 1.0).collect();
    let (inner, entropy) = training_path(c, &interior)?;
    let mut inner = inner.into_iter();
    let log_prob = at
        .iter()
        .map(|&x| {
            let lp = if x.abs() < 1.0 {
                inner.next().unwrap_or(f64::NAN)
            } else {
                c.dist.boundary_log_prob(c.p, c.q, x)
            };
            (x, lp)
        })
        .collect();
    let (mean, mode) = c.dist.action_mean_mode(c.p, c.q);
    Ok(Shape {
        log_prob,
        entropy,
        mean,
        mode,
    })
}

pub fn run(args: &DistArgs, out: &mut dyn Write) -> Result<()> {
    let chosen = parse_family(args)?;
    let s = shape(&chosen, &args.at)?;
    let text = match args.format {
        DistFormat::Csv => {
            let mut t = String::from("quantity,action,value\n");
            for (x, lp) in &s.log_prob {
                t += &format!("log_prob,{x},{lp}\n");
            }
            t += &format!(
                "entropy,,{}\nmean,,{}\nmode,,{}\n",
                s.entropy, s.mean, s.mode
            );
            t
        }
        DistFormat::Json => {
            let [n0, n1] = chosen.family.params;
            let params = serde_json::json!({n0: chosen.p, n1: chosen.q});
            let lp: Vec<_> = s
                .log_prob
                .iter()
                .map(|(x, v)| serde_json::json!({"action": x, "log_prob": json::number(*v)}))
                .collect();
            let doc = serde_json::json!({
                "family": args.family,
                "params": params,
                "space": "action",
                "log_prob": lp,
                "entropy": json::number(s.entropy),
                "mean": json::number(s.mean),
                "mode": json::number(s.mode),
            });
            format!("{doc:#}\n")
        }
    };
    emit(out, &text)
}
