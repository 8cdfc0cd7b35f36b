//! A family added in one place reaches every command: the test-only `dummy` (policy/dummy.rs
//! and its line in the registry, nothing else) in `dist`, in training, in a sweep with
//! `--swap dummy` and in the report. It is the Kumaraswamy under another name, so what it
//! prints has known values.

use std::path::{Path, PathBuf};

use clap::Parser;

use super::{run, Cli};
use crate::error::Result;
use crate::policy::REGISTRY;

/// Runs one command line in this process and returns what it printed.
fn cli(args: &[&str]) -> Result<String> {
    let cli = Cli::try_parse_from(std::iter::once("crane-rl").chain(args.iter().copied()))
        .expect("the arguments parse");
    let mut out = Vec::new();
    run(cli, &mut out)?;
    Ok(String::from_utf8(out).expect("UTF-8 output"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("crane-rl-family-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn path(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 temporary path")
}

#[test]
fn every_family_names_parameters_that_dist_has_flags_for() {
    for f in REGISTRY {
        for p in f.params {
            assert!(super::dist::PARAM_FLAGS.contains(&p), "{}: --{p}", f.name);
        }
    }
    assert!(REGISTRY.iter().any(|f| f.name == "dummy"));
}

#[test]
fn a_new_family_is_in_dist() {
    let shape = |family: &str| -> serde_json::Value {
        let args = ["dist", "--family", family, "--alpha", "2", "--beta", "5"];
        let at = ["--at", "-1,-0.5,0.3,1", "--format", "json"];
        let text = cli(&[&args[..], &at[..]].concat()).unwrap();
        serde_json::from_str(&text).unwrap()
    };
    let (mut dummy, kumaraswamy) = (shape("dummy"), shape("kumaraswamy"));
    assert_eq!(dummy["family"], "dummy");
    dummy["family"] = "kumaraswamy".into();
    assert_eq!(dummy, kumaraswamy);
    let e = cli(&[
        "dist", "--family", "dummy", "--mu", "0", "--alpha", "2", "--beta", "5",
    ]);
    let e = e.unwrap_err().to_string();
    assert_eq!(e, "--mu does not apply to --family dummy");
    let e = cli(&["dist", "--family", "dummy", "--alpha", "0.5", "--beta", "5"]);
    assert!(e
        .unwrap_err()
        .to_string()
        .starts_with("--alpha 0.5 is below 1"));
}

#[test]
fn a_new_family_trains_in_a_sweep_and_is_reported() {
    let dir = tmp("sweep");
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        "[env]\nid = \"lunar\"\n\n[policy]\ndistribution = \"gaussian\"\nactor_hidden = [16, 16]\n\
         critic_hidden = [16, 16]\n\n[ppo]\nn_envs = 4\nn_steps = 128\nbatch_size = 128\n\
         n_epochs = 1\n\n[train]\ntotal_timesteps = 1024\neval_freq = 1024\neval_episodes = 2\n\
         final_eval_episodes = 2\n",
    )
    .unwrap();
    let sweep = dir.join("sw");
    let args = [
        "eval",
        "--no-progress",
        "--episodes",
        "2",
        "--seeds",
        "2",
        "--jobs",
        "1",
    ];
    let more = [
        "--swap",
        "dummy",
        "--config",
        path(&cfg),
        "--out",
        path(&sweep),
    ];
    cli(&[&args[..], &more[..]].concat()).unwrap();
    for seed in 0..2 {
        let run = sweep.join(format!("swap-dummy/seed{seed}"));
        let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
        assert!(config.contains("distribution = \"dummy\""), "{config}");
        assert!(run.join("model.safetensors").is_file());
        // The actor has a second head and no ln σ (`has_log_std: false`), where the Gaussian
        // base has its ln σ.
        let net = |variant: &str| {
            let config = sweep.join(format!("{variant}/seed{seed}/config.toml"));
            crate::run::network_of(&crate::config::load(&config, &[]).unwrap()).unwrap()
        };
        assert!(net("swap-dummy").log_std.is_none());
        assert!(net("base").log_std.is_some());
    }
    let report = dir.join("report");
    cli(&[
        "report",
        path(&sweep),
        "--out",
        path(&report),
        "--no-episodes",
    ])
    .unwrap();
    let index = std::fs::read_to_string(report.join("index.md")).unwrap();
    assert!(
        index.contains("| sw | swap-dummy | dummy | final |"),
        "{index}"
    );
    // Its panel in the density figure, and its runs in the sweep's figures.
    for figure in ["action-densities.svg", "lunar-episode-length.svg"] {
        let svg = std::fs::read_to_string(report.join("figures").join(figure)).unwrap();
        assert!(svg.contains("dummy"), "{figure}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
