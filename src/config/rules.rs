//! The range checks of `[policy]`, `[ppo]` and `[train]`, one rule a line: the key, its
//! value, and what is allowed. The first rule broken is reported.

use std::fmt::Display;
use std::ops::{Bound, RangeBounds};

use super::{Config, EnvThreads};
use crate::policy::gaussian::{LOG_STD_MAX, LOG_STD_MIN};

/// Most transitions one rollout may hold (`n_envs × n_steps`): 2^24, 512 times SB3's default
/// 16 × 2048. The run checks the memory this needs once the observation size is known.
pub const MAX_ROLLOUT: usize = 1 << 24;

/// One check: `key` (dotted) holds `value`; `ok` says whether that is allowed.
struct Rule {
    key: &'static str,
    value: String,
    ok: bool,
    allowed: String,
}

fn rule(key: &'static str, value: impl Display, ok: bool, allowed: impl Into<String>) -> Rule {
    Rule {
        key,
        value: value.to_string(),
        ok,
        allowed: allowed.into(),
    }
}

/// A whole number in `lo..=hi` (`hi = u64::MAX`: no upper limit).
fn count(key: &'static str, v: impl Into<u64>, lo: u64, hi: u64) -> Rule {
    let v = v.into();
    let allowed = if hi == u64::MAX {
        format!("at least {lo}")
    } else {
        format!("{lo} to {hi}")
    };
    rule(key, v, (lo..=hi).contains(&v), allowed)
}

/// A finite real number in `range`.
fn real(key: &'static str, v: f64, range: impl RangeBounds<f64>) -> Rule {
    let allowed = match (range.start_bound(), range.end_bound()) {
        (Bound::Included(a), Bound::Included(b)) => format!("[{a}, {b}]"),
        (Bound::Excluded(a), Bound::Included(b)) => format!("({a}, {b}]"),
        (Bound::Included(a), Bound::Unbounded) => format!(">= {a}"),
        (Bound::Excluded(a), Bound::Unbounded) => format!("> {a}"),
        _ => "a finite number".into(),
    };
    rule(key, v, v.is_finite() && range.contains(&v), allowed)
}

/// An optional real number: absent (`none`) is always allowed.
fn optional(key: &'static str, v: Option<f64>, range: impl RangeBounds<f64>) -> Rule {
    match v {
        None => rule(key, "none", true, ""),
        Some(x) => {
            let mut r = real(key, x, range);
            r.allowed += " or none (off)";
            r
        }
    }
}

fn layers(key: &'static str, h: &[usize]) -> Rule {
    let ok = !h.is_empty() && h.len() <= 8 && h.iter().all(|&n| (1..=4096).contains(&n));
    rule(
        key,
        format!("{h:?}"),
        ok,
        "1 to 8 layers of 1 to 4096 units",
    )
}

const POSITIVE: (Bound<f64>, Bound<f64>) = (Bound::Excluded(0.0), Bound::Unbounded);

// A table: one rule a line reads better than rustfmt's one argument a line.
#[rustfmt::skip]
fn rules(c: &Config) -> Vec<Rule> {
    let (p, o, t) = (&c.policy, &c.ppo, &c.train);
    let families = crate::policy::FAMILIES;
    // Overflow counts as too large.
    let rollout = o.n_envs.saturating_mul(o.n_steps);
    let as_u64 = |n: usize| n as u64;
    vec![
        rule("policy.distribution", format!("{:?}", p.distribution),
            families.contains(&p.distribution.as_str()), format!("one of {families:?}")),
        layers("policy.actor_hidden", &p.actor_hidden),
        layers("policy.critic_hidden", &p.critic_hidden),
        real("policy.log_std_init", p.log_std_init, LOG_STD_MIN..=LOG_STD_MAX),
        count("ppo.n_envs", as_u64(o.n_envs), 1, 1024),
        count("ppo.n_steps", as_u64(o.n_steps), 1, u64::MAX),
        rule("ppo.n_steps", o.n_steps, rollout <= MAX_ROLLOUT,
            format!("n_envs × n_steps at most {MAX_ROLLOUT} (here n_envs = {})", o.n_envs)),
        // SB3 only warns; a short last minibatch skips advantage normalisation if it is 1.
        rule("ppo.batch_size", o.batch_size, o.batch_size >= 1 && rollout % o.batch_size.max(1) == 0,
            format!("a divisor of n_envs × n_steps = {rollout}, so that every minibatch is full")),
        count("ppo.n_epochs", as_u64(o.n_epochs), 1, u64::MAX),
        real("ppo.gamma", o.gamma, 0.0..=1.0),
        real("ppo.gae_lambda", o.gae_lambda, 0.0..=1.0),
        real("ppo.clip_range", o.clip_range, POSITIVE),
        optional("ppo.clip_range_vf", o.clip_range_vf, POSITIVE),
        // Far above any use (SB3: 0 and 0.5; the tune spaces stay below 1), and far below the
        // values whose products overflow the f32 gradients.
        real("ppo.ent_coef", o.ent_coef, 0.0..=100.0),
        real("ppo.vf_coef", o.vf_coef, 0.0..=100.0),
        real("ppo.max_grad_norm", o.max_grad_norm, POSITIVE),
        optional("ppo.target_kl", o.target_kl, POSITIVE),
        real("ppo.actor_lr", o.actor_lr, (Bound::Excluded(0.0), Bound::Included(1.0))),
        real("ppo.critic_lr", o.critic_lr, (Bound::Excluded(0.0), Bound::Included(1.0))),
        count("ppo.noise_hold", as_u64(o.noise_hold), 1, 1_000_000),
        count("train.total_timesteps", t.total_timesteps, 1, u64::MAX),
        count("train.eval_episodes", t.eval_episodes, 1, u64::MAX),
        count("train.final_eval_episodes", t.final_eval_episodes, 1, u64::MAX),
        count("train.checkpoint_every", t.checkpoint_every, 1, u64::MAX),
        match t.env_threads {
            EnvThreads::Fixed(n) => count("train.env_threads", as_u64(n), 1, 64),
            EnvThreads::Auto => rule("train.env_threads", "\"auto\"", true, String::new()),
        },
    ]
}

/// The first rule `c` breaks, as the message that names it (`parse` adds where the key was
/// written).
pub(super) fn validate(c: &Config) -> std::result::Result<(), (&'static str, String)> {
    match rules(c).into_iter().find(|r| !r.ok) {
        None => Ok(()),
        Some(r) => Err((
            r.key,
            format!(
                "{} = {} is out of range: allowed {}",
                shown(r.key),
                r.value,
                r.allowed
            ),
        )),
    }
}

/// `ppo.gamma` as a message names it: `[ppo] gamma`.
pub(super) fn shown(key: &str) -> String {
    match key.split_once('.') {
        Some((table, rest)) => format!("[{table}] {rest}"),
        None => format!("[{key}]"),
    }
}
