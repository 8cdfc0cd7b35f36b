//! The training configuration: one TOML file with tables `[env]`, `[policy]`, `[ppo]` and
//! `[train]`, checked completely before anything runs.
//!
//! Every key, its default and its allowed range is a field below (this is the one place the
//! defaults are written). Unknown keys, wrong types and out-of-range values are refused with
//! the file, line, key and what is allowed. `--set table.key=value` overrides are all applied
//! to the file's settings before anything is checked, so their order does not matter and a bad
//! value in the file can be fixed by one; `--set ppo.target_kl=none` switches an optional key
//! off ([`OPTIONAL`]). `parse` turns text into a config, `rules` holds the range checks.
//!
//! The `[env]` table holds `id` (`lunar` or `crane`) and that environment's own settings
//! ([`LunarConfig`], [`CraneConfig`]).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::env::crane::CraneConfig;
use crate::env::lunar::LunarConfig;
use crate::error::{Error, Result};
use crate::policy::network::{Activation, LogStd};
use crate::policy::Deterministic;

mod parse;
mod rules;

pub use parse::{env_from_table, parse, OPTIONAL};
pub use rules::MAX_ROLLOUT;

/// `[policy]`: the action distribution and the networks.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    /// `gaussian` (tanh-squashed), `kumaraswamy` or `beta`.
    pub distribution: String,
    /// Hidden sizes of the actor's shared trunk.
    pub actor_hidden: Vec<usize>,
    /// Hidden sizes of the critic.
    pub critic_hidden: Vec<usize>,
    /// `tanh` or `relu`.
    pub activation: Activation,
    /// Gaussian only: `state_independent` (one parameter per action) or `head`.
    pub log_std: LogStd,
    /// Gaussian only: initial ln σ, in [-20, 20], the range the family clamps ln σ to.
    pub log_std_init: f64,
    /// Evaluation action: `mean` or `mode` (the Gaussian always uses tanh(μ)).
    pub deterministic: Deterministic,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            distribution: "gaussian".into(),
            actor_hidden: vec![64, 64],
            critic_hidden: vec![64, 64],
            activation: Activation::Tanh,
            log_std: LogStd::StateIndependent,
            log_std_init: 0.0,
            deterministic: Deterministic::Mean,
        }
    }
}

/// Learning-rate schedule over the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    Constant,
    /// Linear decay to 0 at the end of training, SB3's way: each update uses the fraction of
    /// the budget that remains after its rollout.
    Linear,
}

/// `[ppo]`: SB3's names and defaults, plus the paper's separate learning rates.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    pub n_envs: usize,
    pub n_steps: usize,
    pub batch_size: usize,
    pub n_epochs: usize,
    pub gamma: f64,
    pub gae_lambda: f64,
    pub clip_range: f64,
    /// Value clipping around the rollout's values; absent = off.
    pub clip_range_vf: Option<f64>,
    pub ent_coef: f64,
    pub vf_coef: f64,
    pub max_grad_norm: f64,
    /// Early stop of an update when approx KL exceeds 1.5 × this; absent = off.
    pub target_kl: Option<f64>,
    pub normalize_advantage: bool,
    pub actor_lr: f64,
    pub critic_lr: f64,
    pub lr_schedule: LrSchedule,
    /// Running observation normalisation (SB3's VecNormalize `norm_obs`).
    pub normalize_obs: bool,
    /// Reward scaling by the running std of the discounted return (VecNormalize `norm_reward`).
    pub normalize_reward: bool,
    /// Rollout steps over which each environment keeps its exploration noise (1 = a fresh
    /// draw every step, the usual PPO). Longer holds make exploration correlated in time, as
    /// gSDE's `sde_sample_freq` does; every step's action is still a draw of π(· | s).
    /// Written to a run's config.toml only when it is not 1.
    #[serde(skip_serializing_if = "is_one")]
    pub noise_hold: usize,
}

fn is_one(n: &usize) -> bool {
    *n == 1
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            n_envs: 16,
            n_steps: 2048,
            batch_size: 64,
            n_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_range: 0.2,
            clip_range_vf: None,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: None,
            normalize_advantage: true,
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            lr_schedule: LrSchedule::Constant,
            normalize_obs: false,
            normalize_reward: false,
            noise_hold: 1,
        }
    }
}

/// `[train]`: the run's length, seed, evaluation and checkpoints.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub total_timesteps: u64,
    pub seed: u64,
    /// Timesteps between validation evaluations (0 = only at the end).
    pub eval_freq: u64,
    /// Episodes per periodic evaluation.
    pub eval_episodes: u64,
    /// Episodes of the final evaluation.
    pub final_eval_episodes: u64,
    /// Updates between checkpoints.
    pub checkpoint_every: u64,
    /// Threads stepping the environments (the network math always uses one).
    pub env_threads: EnvThreads,
    /// How the validation evaluations act: `deterministic` (the `[policy] deterministic`
    /// action) or `sampled` (draws of the policy, each episode's from its own seeded stream).
    /// They choose the best model and score the tuner's trials.
    #[serde(skip_serializing_if = "EvalActions::is_deterministic")]
    pub eval_actions: EvalActions,
}

/// `train.eval_actions`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EvalActions {
    #[default]
    Deterministic,
    Sampled,
}

impl EvalActions {
    fn is_deterministic(&self) -> bool {
        *self == EvalActions::Deterministic
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            total_timesteps: 1_200_000,
            seed: 0,
            eval_freq: 50_000,
            eval_episodes: 10,
            final_eval_episodes: 25,
            checkpoint_every: 5,
            env_threads: EnvThreads::Auto,
            eval_actions: EvalActions::Deterministic,
        }
    }
}

/// `train.env_threads`: a thread count, or `"auto"`: the cores this run may take (all of them
/// for a run alone, a share when the sweeper or tuner trains several at once), at most one
/// per environment. Stepping is the same on any number of threads, bit for bit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EnvThreads {
    Auto,
    Fixed(usize),
}

impl EnvThreads {
    /// The thread count for `n_envs` environments when `cores` cores are this run's.
    pub fn resolve(self, n_envs: usize, cores: usize) -> usize {
        match self {
            EnvThreads::Fixed(n) => n,
            EnvThreads::Auto => cores.clamp(1, n_envs.max(1)),
        }
    }
}

impl Serialize for EnvThreads {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            EnvThreads::Auto => s.serialize_str("auto"),
            EnvThreads::Fixed(n) => s.serialize_u64(*n as u64),
        }
    }
}

impl<'de> Deserialize<'de> for EnvThreads {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = EnvThreads;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a thread count or \"auto\"")
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> std::result::Result<Self::Value, E> {
                match u64::try_from(v) {
                    Ok(v) => self.visit_u64(v),
                    Err(_) => Err(E::invalid_value(serde::de::Unexpected::Signed(v), &self)),
                }
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> std::result::Result<Self::Value, E> {
                // The range (1 to 64) is checked with the other rules.
                Ok(EnvThreads::Fixed(usize::try_from(v).unwrap_or(usize::MAX)))
            }
            fn visit_str<E: serde::de::Error>(
                self,
                v: &str,
            ) -> std::result::Result<Self::Value, E> {
                match v {
                    "auto" => Ok(EnvThreads::Auto),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// The environment and its settings.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "id", rename_all = "lowercase")]
// One config per run: the size difference between variants costs nothing.
#[allow(clippy::large_enum_variant)]
pub enum EnvConfig {
    Lunar(LunarConfig),
    Crane(CraneConfig),
}

impl EnvConfig {
    pub fn id(&self) -> &'static str {
        self.kind().id
    }

    /// What the rest of the program asks of this environment ([`crate::env::kind`]).
    pub fn kind(&self) -> &'static crate::env::kind::Kind {
        match self {
            EnvConfig::Lunar(_) => &crate::env::kind::LUNAR,
            EnvConfig::Crane(_) => &crate::env::kind::CRANE,
        }
    }

    /// A new environment with these settings.
    pub fn make(&self) -> std::result::Result<Box<dyn crate::env::Env>, crate::env::EnvError> {
        Ok(match self {
            EnvConfig::Lunar(c) => Box::new(crate::env::lunar::LunarLander::new(c.clone())?),
            EnvConfig::Crane(c) => Box::new(crate::env::crane::Crane::new(c.clone())?),
        })
    }
}

/// A whole, checked configuration.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Config {
    pub env: EnvConfig,
    pub policy: PolicyConfig,
    pub ppo: PpoConfig,
    pub train: TrainConfig,
}

/// Parses, checks and resolves a config file with `--set` overrides.
pub fn load(path: &Path, overrides: &[String]) -> Result<Config> {
    let text = crate::error::read_text(path)?;
    parse(path, &text, overrides)
}

impl Config {
    /// The resolved config as TOML, every default written out.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Runtime(format!("cannot write the config: {e}")))
    }

    /// A short name for run folders: `lunar-kumaraswamy-seed0`.
    pub fn run_name(&self) -> String {
        format!(
            "{}-{}-seed{}",
            self.env.id(),
            self.policy.distribution,
            self.train.seed
        )
    }
}

/// The default run folder of a config.
pub fn default_run_dir(cfg: &Config) -> PathBuf {
    PathBuf::from("runs").join(cfg.run_name())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_str(text: &str, overrides: &[&str]) -> Result<Config> {
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        parse(Path::new("test.toml"), text, &o)
    }

    #[test]
    fn an_env_table_given_as_data_is_checked_as_a_files_is() {
        let table = |t: &str| t.parse::<toml::Table>().unwrap();
        let good = env_from_table("MiniCrane-v0", "crane", table("max_steps = 3")).unwrap();
        let EnvConfig::Crane(c) = &good else {
            panic!("not a crane: {good:?}")
        };
        assert_eq!(c.max_steps, 3);
        // The same words as from a file, with the source where the file and line would be.
        let text = "[env]\nid = \"crane\"\n[env.slew]\nmax_speed = -1.0\n";
        let from_file = parse_str(text, &[]).unwrap_err().to_string();
        let from_data = env_from_table(
            "MiniCrane-v0",
            "crane",
            table("slew = { max_speed = -1.0 }"),
        )
        .unwrap_err()
        .to_string();
        let words = from_data.strip_prefix("MiniCrane-v0: ").unwrap();
        assert!(from_file.ends_with(words), "{from_file} / {from_data}");
        let unknown = env_from_table("X", "nope", toml::Table::new()).unwrap_err();
        assert!(unknown.to_string().contains("unknown environment `nope`"));
    }

    fn err(text: &str, overrides: &[&str]) -> String {
        match parse_str(text, overrides) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    const GOOD: &str = "[env]\nid = \"lunar\"\n\n[policy]\ndistribution = \"kumaraswamy\"\n\n[ppo]\nn_steps = 1024\ngamma = 0.999\n";

    #[test]
    fn defaults_fill_what_is_not_written() {
        let c = parse_str(GOOD, &[]).unwrap();
        assert_eq!(c.env, EnvConfig::Lunar(LunarConfig::default()));
        assert_eq!(c.ppo.n_steps, 1024);
        assert_eq!(c.ppo.batch_size, 64);
        assert_eq!(c.policy.distribution, "kumaraswamy");
        // The resolved TOML reads back to the same config.
        let again = parse_str(&c.to_toml().unwrap(), &[]).unwrap();
        assert_eq!(again, c);
    }

    #[test]
    fn errors_name_file_line_key_and_what_is_allowed() {
        let e = err("[env]\nid = \"lunar\"\n[ppo]\nn_stepz = 3\n", &[]);
        assert!(
            e.contains("test.toml") && e.contains("line 4") && e.contains("n_stepz"),
            "{e}"
        );
        assert!(e.contains("n_steps"), "lists the allowed keys: {e}");
        let e = err("[env]\nid = \"lunar\"\n[ppo]\ngamma = \"high\"\n", &[]);
        assert!(e.contains("line 4") && e.contains("gamma"), "{e}");
        let e = err("[env]\nid = \"lunar\"\n[ppo]\n\ngamma = 1.5\n", &[]);
        assert!(
            e.contains("line 5") && e.contains("gamma = 1.5") && e.contains("[0, 1]"),
            "{e}"
        );
        // An integer TOML cannot hold: toml's message names no key, ours adds it.
        let e = err(
            "[env]\nid = \"lunar\"\n[train]\ntotal_timesteps = 18446744073709551615\n",
            &[],
        );
        assert!(
            e.contains("line 4") && e.contains("`total_timesteps`"),
            "{e}"
        );
        // Not a key: a line inside a multi-line string or array.
        let e = err("[env]\nid = \"\"\"\ntotal_timesteps = \\q\"\"\"\n", &[]);
        assert!(
            e.contains("line 3") && !e.contains("`total_timesteps`"),
            "{e}"
        );
        let e = err("[policy]\nactor_hidden = [\n 64,\n gamma = 3,\n]\n", &[]);
        assert!(e.contains("line 4") && !e.contains("`gamma`"), "{e}");
        let e = err("[env]\nid = \"moon\"\n", &[]);
        assert!(
            e.contains("line 2") && e.contains("moon") && e.contains("lunar, crane"),
            "{e}"
        );
        let e = err("[env]\nid = \"lunar\"\n\ngravity = 5.0\n", &[]);
        assert!(e.contains("line 4") && e.contains("gravity"), "{e}");
        let e = err("[env]\nid = \"crane\"\nmax_steps = \"x\"\n", &[]);
        assert!(e.contains("line 3") && e.contains("max_steps"), "{e}");
        let e = err("[env]\nid = \"crane\"\nmax_steps = 0\n", &[]);
        assert!(e.contains("line 3") && e.contains("max_steps"), "{e}");
        let e = err("[env]\nid = \"crane\"\nwobble = 1\n", &[]);
        assert!(e.contains("line 3") && e.contains("wobble"), "{e}");
        let e = err(
            "[env]\nid = \"lunar\"\n[policy]\ndistribution = \"weibull\"\n",
            &[],
        );
        assert!(e.contains("line 4") && e.contains("kumaraswamy"), "{e}");
        let e = err(
            "[env]\nid = \"lunar\"\n[ppo]\nn_steps = 4\nn_envs = 2\nbatch_size = 9\n",
            &[],
        );
        assert!(e.contains("batch_size = 9") && e.contains("8"), "{e}");
        let e = err("[env\nid = 1", &[]);
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn env_threads_is_a_count_or_auto() {
        let with = |v: &str| format!("{GOOD}[train]\nenv_threads = {v}\n");
        assert_eq!(
            parse_str(GOOD, &[]).unwrap().train.env_threads,
            EnvThreads::Auto
        );
        let c = parse_str(&with("3"), &[]).unwrap();
        assert_eq!(c.train.env_threads, EnvThreads::Fixed(3));
        assert_eq!(parse_str(&c.to_toml().unwrap(), &[]).unwrap(), c);
        let c = parse_str(&with("2"), &["train.env_threads=auto"]).unwrap();
        assert_eq!(c.train.env_threads, EnvThreads::Auto);
        assert_eq!(parse_str(&c.to_toml().unwrap(), &[]).unwrap(), c);
        let e = err(&with("\"many\""), &[]);
        assert!(e.contains("env_threads") && e.contains("\"auto\""), "{e}");
        for bad in ["0", "65"] {
            let e = err(&with(bad), &[]);
            assert!(
                e.contains("env_threads") && e.contains("1 to 64"),
                "{bad}: {e}"
            );
        }
        let e = err(&with("-1"), &[]);
        assert!(e.contains("env_threads") && e.contains("\"auto\""), "{e}");
        // Auto takes the run's cores, one thread per environment at most.
        assert_eq!(EnvThreads::Auto.resolve(16, 2), 2);
        assert_eq!(EnvThreads::Auto.resolve(1, 8), 1);
        assert_eq!(EnvThreads::Auto.resolve(16, 0), 1);
        assert_eq!(EnvThreads::Fixed(3).resolve(1, 8), 3);
    }

    #[test]
    fn overrides_apply_and_are_checked() {
        let c = parse_str(
            GOOD,
            &[
                "ppo.ent_coef=0.01",
                "policy.distribution=beta",
                "train.seed=7",
            ],
        )
        .unwrap();
        assert_eq!(c.ppo.ent_coef, 0.01);
        assert_eq!(c.policy.distribution, "beta");
        assert_eq!(c.train.seed, 7);
        let e = err(GOOD, &["ppo.gamma=2"]);
        assert!(
            e.contains("--set ppo.gamma=2") && e.contains("[0, 1]"),
            "{e}"
        );
        let e = err(GOOD, &["ppo.bogus=1"]);
        assert!(
            e.contains("--set ppo.bogus=1") && e.contains("bogus"),
            "{e}"
        );
        let e = err(GOOD, &["gamma"]);
        assert!(e.contains("table.key=value"), "{e}");
    }

    #[test]
    fn overrides_are_all_applied_before_one_check() {
        // Each flag alone leaves an invalid config (48 does not divide 4 × 8, 32 does not divide
        // 4 × 12); both together are valid, in either order.
        let base = "[env]\nid = \"lunar\"\n[ppo]\nn_envs = 4\nn_steps = 8\nbatch_size = 32\n";
        let sets = ["ppo.n_steps=12", "ppo.batch_size=48"];
        let a = parse_str(base, &sets).unwrap();
        let b = parse_str(base, &[sets[1], sets[0]]).unwrap();
        assert_eq!((a.ppo.n_steps, a.ppo.batch_size), (12, 48));
        assert_eq!(a, b);
        // A bad value in the file is fixed by --set, and a bad override is the one blamed.
        let bad_file = "[env]\nid = \"lunar\"\n[ppo]\ngamma = 1.5\n";
        assert_eq!(
            parse_str(bad_file, &["ppo.gamma=0.9"]).unwrap().ppo.gamma,
            0.9
        );
        let bad_type = "[env]\nid = \"lunar\"\n[ppo]\ngamma = \"high\"\n";
        assert_eq!(
            parse_str(bad_type, &["ppo.gamma=0.5"]).unwrap().ppo.gamma,
            0.5
        );
        let e = err(bad_file, &["ppo.gamma=0.9", "ppo.gamma=7"]);
        assert!(e.starts_with("--set ppo.gamma=7:"), "{e}");
        let e = err(bad_file, &["ppo.ent_coef=0.1"]);
        assert!(
            e.contains("test.toml: line 4:") && e.contains("gamma = 1.5"),
            "{e}"
        );
    }

    #[test]
    fn a_set_inside_a_nested_table_changes_only_that_leaf() {
        // The joints have no struct-wide default, so a partial table used to lose the other
        // three numbers ("missing field `min`"), from `--set` and from the file alike.
        let crane = "[env]\nid = \"crane\"\n";
        let d = CraneConfig::default();
        let crane_of = |c: Config| match c.env {
            EnvConfig::Crane(c) => c,
            other => panic!("not the crane: {other:?}"),
        };
        let c = crane_of(parse_str(crane, &["env.slew.max_speed=0.4"]).unwrap());
        assert_eq!(c.slew.max_speed, 0.4);
        assert_eq!(
            (c.slew.min, c.slew.max, c.slew.max_accel),
            (d.slew.min, d.slew.max, d.slew.max_accel)
        );
        assert_eq!(
            CraneConfig {
                slew: d.slew.clone(),
                ..c
            },
            d
        );
        // Into a table the file writes: the file's other keys stay.
        let file = format!("{crane}[env.hoist]\nmin = 0.3\nmax = 5.0\n[env.reward]\nc3 = 5.0\n");
        let c =
            crane_of(parse_str(&file, &["env.hoist.max_speed=0.6", "env.reward.c4=50"]).unwrap());
        assert_eq!(
            (
                c.hoist.min,
                c.hoist.max,
                c.hoist.max_speed,
                c.hoist.max_accel
            ),
            (0.3, 5.0, 0.6, d.hoist.max_accel)
        );
        assert_eq!(
            (c.reward.c3, c.reward.c4, c.reward.c5),
            (5.0, 50.0, d.reward.c5)
        );
        // A bad leaf is still blamed on its flag, after all the flags are applied.
        let e = err(crane, &["env.slew.max_speed=-1"]);
        assert!(e.starts_with("--set env.slew.max_speed=-1:"), "{e}");
        let e = err(crane, &["env.slew.max_sped=1"]);
        assert!(
            e.starts_with("--set env.slew.max_sped=1:") && e.contains("max_sped"),
            "{e}"
        );
        // The resolved config reads back to itself.
        let c = parse_str(crane, &["env.slew.max_speed=0.4"]).unwrap();
        assert_eq!(parse_str(&c.to_toml().unwrap(), &[]).unwrap(), c);
    }

    #[test]
    fn optional_keys_can_be_switched_off() {
        let text = "[env]\nid = \"lunar\"\n[ppo]\ntarget_kl = 0.02\nclip_range_vf = 0.2\n";
        let on = parse_str(text, &[]).unwrap();
        assert_eq!(
            (on.ppo.target_kl, on.ppo.clip_range_vf),
            (Some(0.02), Some(0.2))
        );
        let off = parse_str(text, &["ppo.target_kl=none", "ppo.clip_range_vf=none"]).unwrap();
        assert_eq!((off.ppo.target_kl, off.ppo.clip_range_vf), (None, None));
        // Off survives the resolved config.toml.
        assert_eq!(parse_str(&off.to_toml().unwrap(), &[]).unwrap(), off);
        let e = err(text, &["ppo.gamma=none"]);
        assert!(
            e.contains("--set ppo.gamma=none") && e.contains("ppo.target_kl"),
            "{e}"
        );
        let e = err(text, &["ppo.target_kl=-1"]);
        assert!(e.contains("> 0 or none"), "{e}");
    }

    #[test]
    fn batch_size_must_divide_the_rollout() {
        let text = "[env]\nid = \"lunar\"\n[ppo]\nn_envs = 4\nn_steps = 100\nbatch_size = 64\n";
        let e = err(text, &[]);
        assert!(
            e.contains("line 6")
                && e.contains("batch_size = 64")
                && e.contains("divisor of n_envs × n_steps = 400"),
            "{e}"
        );
        assert!(parse_str(text, &["ppo.batch_size=80"]).is_ok());
    }

    #[test]
    fn huge_sizes_are_refused_without_overflow() {
        for n in ["1099511627776", "9223372036854775807"] {
            let e = err(GOOD, &[&format!("ppo.n_steps={n}")]);
            assert!(
                e.contains(&format!("n_steps = {n}")) && e.contains("at most 16777216"),
                "{e}"
            );
        }
        let e = err(GOOD, &["ppo.n_steps=-1"]);
        assert!(e.starts_with("--set ppo.n_steps=-1: [ppo] n_steps:"), "{e}");
        // The largest rollout allowed passes the check.
        let ok = parse_str(GOOD, &["ppo.n_envs=1024", "ppo.n_steps=16384"]).unwrap();
        assert_eq!(ok.ppo.n_envs * ok.ppo.n_steps, MAX_ROLLOUT);
        assert!(parse_str(GOOD, &["ppo.n_envs=1024", "ppo.n_steps=16385"]).is_err());
    }
}
