//! `crane-rl dist`: the shape of one action distribution, in action space: the log-density at
//! chosen actions, the entropy, the mean and the mode. Log-densities and entropies come from
//! the code training runs (the fused kernels), not from a second copy of the formulas.

use std::io::Write;

use super::emit;
use crate::error::{Error, Result};
use crate::json;
use crate::nn::ops::LN_2;
use crate::policy::{
    self, beta, gaussian, kumaraswamy, ActionDistribution, Beta, Kumaraswamy, SquashedGaussian,
};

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

/// A distribution with its natural parameters, checked.
enum Family {
    Kumaraswamy { a: f64, b: f64 },
    Beta { a: f64, b: f64 },
    Gaussian { mu: f64, sigma: f64 },
}

/// What `dist` prints.
struct Shape {
    log_prob: Vec<(f64, f64)>,
    entropy: f64,
    mean: f64,
    mode: f64,
}

fn require(v: Option<f64>, flag: &str, family: &str) -> Result<f64> {
    let v = v.ok_or_else(|| Error::usage(format!("--family {family} needs {flag}")))?;
    if !v.is_finite() {
        return Err(Error::usage(format!("{flag} {v} is not a finite number")));
    }
    Ok(v)
}

fn refuse(v: Option<f64>, flag: &str, family: &str) -> Result<()> {
    match v {
        Some(_) => Err(Error::usage(format!(
            "{flag} does not apply to --family {family}"
        ))),
        None => Ok(()),
    }
}

/// The largest α or β `dist` evaluates.
const MAX_SHAPE: f64 = 1e6;

fn parse_family(args: &DistArgs) -> Result<Family> {
    let name = args.family.as_str();
    match name {
        "kumaraswamy" | "beta" => {
            refuse(args.mu, "--mu", name)?;
            refuse(args.sigma, "--sigma", name)?;
            let a = require(args.alpha, "--alpha", name)?;
            let b = require(args.beta, "--beta", name)?;
            for (flag, v) in [("--alpha", a), ("--beta", b)] {
                if v < 1.0 {
                    return Err(Error::usage(format!(
                        "{flag} {v} is below 1: the policies use α, β = 1 + softplus(head) ≥ 1"
                    )));
                }
                // Beyond it the moments lose their digits (a Kumaraswamy mean above 1 at
                // α = β = 1e10); the kernels are tested for heads up to 1e6.
                if v.is_nan() || v > MAX_SHAPE {
                    return Err(Error::usage(format!(
                        "{flag} {v} is above {MAX_SHAPE:e}, where the moments are no longer accurate"
                    )));
                }
            }
            Ok(if name == "beta" {
                Family::Beta { a, b }
            } else {
                Family::Kumaraswamy { a, b }
            })
        }
        "gaussian" => {
            refuse(args.alpha, "--alpha", name)?;
            refuse(args.beta, "--beta", name)?;
            let mu = require(args.mu, "--mu", name)?;
            let sigma = require(args.sigma, "--sigma", name)?;
            if sigma <= 0.0 {
                return Err(Error::usage(format!("--sigma {sigma} must be positive")));
            }
            let (lo, hi) = (gaussian::LOG_STD_MIN, gaussian::LOG_STD_MAX);
            if !(lo..=hi).contains(&sigma.ln()) {
                return Err(Error::usage(format!(
                    "--sigma {sigma} is outside [e^{lo}, e^{hi}]: the policies clamp ln σ to [{lo}, {hi}]"
                )));
            }
            Ok(Family::Gaussian { mu, sigma })
        }
        other => Err(Error::usage(format!(
            "--family: unknown family `{other}` (known: {})",
            crate::policy::FAMILIES.join(", ")
        ))),
    }
}

impl Family {
    fn distribution(&self) -> Box<dyn ActionDistribution> {
        match self {
            Family::Kumaraswamy { .. } => Box::new(Kumaraswamy),
            Family::Beta { .. } => Box::new(Beta),
            Family::Gaussian { .. } => Box::new(SquashedGaussian),
        }
    }

    /// (α, β) or (μ, σ).
    fn params(&self) -> (f64, f64) {
        match *self {
            Family::Kumaraswamy { a, b } | Family::Beta { a, b } => (a, b),
            Family::Gaussian { mu, sigma } => (mu, sigma),
        }
    }
}

/// The log-density at act = ±1: the limit of the formula (the training path never sees it: a
/// sample's latent is always inside). Kumaraswamy and Beta are finite at -1 only when α = 1
/// (then ln β - ln 2) and at +1 only when β = 1 (then ln α - ln 2).
fn boundary_log_prob(f: &Family, action: f64) -> f64 {
    match *f {
        Family::Kumaraswamy { a, b } | Family::Beta { a, b } => {
            let (edge_param, other) = if action < 0.0 { (a, b) } else { (b, a) };
            if edge_param == 1.0 {
                other.ln() - LN_2
            } else {
                f64::NEG_INFINITY
            }
        }
        Family::Gaussian { .. } => f64::NEG_INFINITY,
    }
}

/// Log-densities at the interior actions and the entropy, through the code PPO's loss runs
/// ([`policy::evaluate`]: the family's `log_prob_and_entropy`, its fused kernel if it has one)
/// at the raw heads that give the parameters. The squashed Gaussian's training entropy is that
/// of u, so its action-space entropy is integrated instead.
fn training_path(f: &Family, interior: &[f64]) -> Result<(Vec<f64>, f64)> {
    let d = f.distribution();
    let (p, q) = f.params();
    let [h0, h1] = d.heads_of(p, q);
    // The centre is appended for the entropy, which does not depend on the action.
    let latents: Vec<f64> = interior
        .iter()
        .chain([&0.0])
        .map(|&x| d.latent_of_action(x))
        .collect();
    let n = latents.len();
    let (mut lp, en) = policy::evaluate(&*d, &vec![h0; n], &vec![h1; n], &latents)?;
    lp.truncate(n - 1);
    let entropy = match *f {
        Family::Gaussian { mu, sigma } => gaussian::action_entropy(mu, sigma),
        _ => en[n - 1],
    };
    Ok((lp, entropy))
}

fn shape(f: &Family, at: &[f64]) -> Result<Shape> {
    for (i, &x) in at.iter().enumerate() {
        if !(-1.0..=1.0).contains(&x) {
            return Err(Error::usage(format!(
                "--at: action {} ({x}) is outside [-1, 1]",
                i + 1
            )));
        }
    }
    let interior: Vec<f64> = at.iter().copied().filter(|x| x.abs() < 1.0).collect();
    let (inner, entropy) = training_path(f, &interior)?;
    let mut inner = inner.into_iter();
    let log_prob = at
        .iter()
        .map(|&x| {
            let lp = if x.abs() < 1.0 {
                inner.next().unwrap_or(f64::NAN)
            } else {
                boundary_log_prob(f, x)
            };
            (x, lp)
        })
        .collect();
    let to_action = |x: f64| 2.0 * x - 1.0;
    let (mean, mode) = match *f {
        Family::Kumaraswamy { a, b } => (
            to_action(kumaraswamy::mean_x(a, b)),
            to_action(kumaraswamy::mode_x(a, b)),
        ),
        Family::Beta { a, b } => (to_action(beta::mean_x(a, b)), to_action(beta::mode_x(a, b))),
        Family::Gaussian { mu, sigma } => (
            gaussian::action_mean(mu, sigma),
            gaussian::action_mode_u(mu, sigma).tanh(),
        ),
    };
    Ok(Shape {
        log_prob,
        entropy,
        mean,
        mode,
    })
}

pub fn run(args: &DistArgs, out: &mut dyn Write) -> Result<()> {
    let family = parse_family(args)?;
    let s = shape(&family, &args.at)?;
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
            let params = match family {
                Family::Kumaraswamy { a, b } | Family::Beta { a, b } => {
                    serde_json::json!({"alpha": a, "beta": b})
                }
                Family::Gaussian { mu, sigma } => serde_json::json!({"mu": mu, "sigma": sigma}),
            };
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
