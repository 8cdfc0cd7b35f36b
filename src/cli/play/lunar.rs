//! `crane-rl play --env lunar`: Gymnasium's heuristic, random or zero actions (or actions
//! replayed from a CSV file) on seeds `seed..seed + episodes`.

use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

use super::{Format, PlayArgs};
use crate::cli::emit;
use crate::env::lunar::{Controller, LunarConfig, LunarLander, Outcome};
use crate::env::{Env, ResetOptions};
use crate::error::{Error, Result};
use crate::rng::derive_seed;

/// Where the actions of an episode come from.
enum Actor {
    Controller(Controller),
    /// A trained policy, deterministic.
    Model(Box<crate::run::TrainedPolicy>),
    /// Rows of a CSV file, applied from the first step of every episode.
    Replay(Vec<[f32; 2]>),
}

struct EpisodeResult {
    seed: u64,
    ret: f64,
    length: u32,
    outcome: Outcome,
}

pub fn run(args: &PlayArgs, out: &mut dyn Write) -> Result<()> {
    if args.start.is_some() || args.goal.is_some() {
        return Err(Error::usage(
            "--start and --goal pin the crane's start joints and goal; --env lunar has neither",
        ));
    }
    let model = super::trained(args)?;
    let env_cfg = match model.as_ref().map(|m| &m.config.env) {
        Some(crate::config::EnvConfig::Lunar(c)) => c.clone(),
        _ => LunarConfig::default(),
    };
    let mut actor = match (&args.actions, model) {
        (Some(path), _) => Actor::Replay(read_actions(path)?),
        (None, Some(m)) => Actor::Model(Box::new(m)),
        (None, None) => {
            Actor::Controller(Controller::from_name(&args.policy).ok_or_else(|| {
                Error::usage(format!(
                    "--policy: unknown lunar policy `{}` (known: {})",
                    args.policy,
                    Controller::NAMES
                ))
            })?)
        }
    };
    let mut env = LunarLander::new(env_cfg)?;
    let mut trace = args.trace.as_ref().map(|p| (p, String::from(TRACE_HEADER)));
    let mut results = Vec::with_capacity(args.episodes.min(1 << 20) as usize);
    if args.format == Format::Csv {
        emit(out, "seed,return,length,outcome\n")?;
    } else {
        emit(out, " seed     return  length  outcome\n")?;
    }
    for i in 0..args.episodes {
        let seed = args.seed.wrapping_add(i);
        let r = run_episode(&mut env, &mut actor, seed, trace.as_mut().map(|t| &mut t.1))?;
        if let Some((path, text)) = trace.take() {
            crate::run::files::write_atomic(path, text.as_bytes())?;
        }
        let line = match args.format {
            Format::Csv => format!(
                "{},{:.4},{},{}\n",
                r.seed,
                r.ret,
                r.length,
                r.outcome.name()
            ),
            Format::Table => format!(
                "{:>5} {:>10.2} {:>7}  {}\n",
                r.seed,
                r.ret,
                r.length,
                r.outcome.name()
            ),
        };
        emit(out, &line)?;
        results.push(r);
    }
    if args.format == Format::Table {
        emit(out, &summary(&results))?;
    }
    Ok(())
}

const TRACE_HEADER: &str =
    "step,a0,a1,x,y,vx,vy,angle,angular_velocity,leg0,leg1,reward,terminated,truncated\n";

fn run_episode(
    env: &mut LunarLander,
    actor: &mut Actor,
    seed: u64,
    mut trace: Option<&mut String>,
) -> Result<EpisodeResult> {
    let mut obs = env.reset(Some(seed), &ResetOptions::default())?;
    if let Actor::Controller(c) = actor {
        // Its own stream: seeding it with the env's seed would tie its actions to the terrain.
        c.reseed(derive_seed(seed, 1));
    }
    let (mut ret, mut length) = (0.0, 0u32);
    loop {
        let action = match actor {
            Actor::Controller(c) => c.act(&obs),
            Actor::Model(m) => {
                let a = m.act(&obs)?;
                [a[0], a[1]]
            }
            Actor::Replay(rows) => match rows.get(length as usize) {
                Some(a) => *a,
                // The file ran out before the episode ended: a time limit of its own.
                None => {
                    return Ok(EpisodeResult {
                        seed,
                        ret,
                        length,
                        outcome: Outcome::Truncated,
                    })
                }
            },
        };
        let step = env.step(&action)?;
        ret += step.reward;
        length += 1;
        if let Some(t) = trace.as_deref_mut() {
            let _ = write!(t, "{},{},{}", length, action[0], action[1]);
            for v in &step.obs {
                let _ = write!(t, ",{v}");
            }
            let _ = writeln!(
                t,
                ",{},{},{}",
                step.reward, step.terminated as u8, step.truncated as u8
            );
        }
        if step.done() {
            let outcome = env.outcome().unwrap_or(Outcome::Truncated);
            return Ok(EpisodeResult {
                seed,
                ret,
                length,
                outcome,
            });
        }
        obs = step.obs;
    }
}

fn summary(results: &[EpisodeResult]) -> String {
    let n = results.len().max(1) as f64;
    let mean = results.iter().map(|r| r.ret).sum::<f64>() / n;
    let var = results.iter().map(|r| (r.ret - mean).powi(2)).sum::<f64>() / n;
    let min = results.iter().map(|r| r.ret).fold(f64::INFINITY, f64::min);
    let max = results
        .iter()
        .map(|r| r.ret)
        .fold(f64::NEG_INFINITY, f64::max);
    let above = results.iter().filter(|r| r.ret > 200.0).count();
    let mean_len = results.iter().map(|r| r.length as f64).sum::<f64>() / n;
    format!(
        "episodes {}  mean {:.2}  std {:.2}  min {:.2}  max {:.2}  above_200 {}  mean_length {:.1}\n",
        results.len(),
        mean,
        var.sqrt(),
        min,
        max,
        above,
        mean_len
    )
}

/// Reads a CSV of `main,lateral` rows (an optional non-numeric header line is skipped).
fn read_actions(path: &Path) -> Result<Vec<[f32; 2]>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |line: usize, message: String| Error::BadFile {
        path: path.to_path_buf(),
        message: format!("row {line}: {message}"),
    };
    let mut rows = Vec::new();
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let raw = raw.trim();
        if raw.is_empty() {
            continue;
        }
        let cells: Vec<&str> = raw.split(',').map(str::trim).collect();
        if cells.len() != 2 {
            return Err(bad(
                line,
                format!(
                    "{} columns, lunar actions have 2 (main, lateral)",
                    cells.len()
                ),
            ));
        }
        let parsed: Vec<Option<f32>> = cells.iter().map(|c| c.parse::<f32>().ok()).collect();
        if line == 1 && parsed.iter().all(Option::is_none) {
            continue;
        }
        let mut action = [0.0f32; 2];
        for (j, (cell, value)) in cells.iter().zip(parsed).enumerate() {
            let v = value.ok_or_else(|| bad(line, format!("`{cell}` is not a number")))?;
            if v.is_nan() {
                return Err(bad(line, format!("column {} is NaN", j + 1)));
            }
            if !(-1.0..=1.0).contains(&v) {
                return Err(bad(
                    line,
                    format!("column {} is {v}, outside [-1, 1]", j + 1),
                ));
            }
            action[j] = v;
        }
        rows.push(action);
    }
    if rows.is_empty() {
        return Err(Error::BadFile {
            path: path.to_path_buf(),
            message: "no action rows".into(),
        });
    }
    Ok(rows)
}
