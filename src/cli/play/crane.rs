//! `crane-rl play --env crane`: the scripted, random or zero controller, or a replay of logged
//! commands, on the crane; one line per episode and a summary, or CSV.

use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

use super::{Format, PlayArgs};
use crate::cli::emit;
use crate::env::crane::{Crane, CraneConfig, Scripted};
use crate::env::{Env, ResetOptions};
use crate::error::{Error, Result};
use crate::rng::{derive_seed, Rng};

/// Who chooses the actions.
enum Controller<'a> {
    Scripted(Box<Scripted>),
    /// A trained policy, deterministic.
    Model(&'a crate::run::TrainedPolicy),
    Random(Rng),
    Zero,
    Replay(&'a [[f32; 4]]),
}

/// One finished (or replay-exhausted) episode.
struct Outcome {
    seed: u64,
    success: bool,
    collision: bool,
    steps: u32,
    ret: f64,
    events: Vec<String>,
}

/// Stream index of the random controller's generator, apart from the environment's.
const RANDOM_POLICY_STREAM: u64 = 1;

pub fn run(args: &PlayArgs, out: &mut dyn Write) -> Result<()> {
    let model = super::trained(args)?;
    let cfg = match model.as_ref().map(|m| &m.config.env) {
        Some(crate::config::EnvConfig::Crane(c)) => c.clone(),
        _ => CraneConfig::default(),
    };
    let replay = match &args.actions {
        Some(path) => Some(read_actions(path)?),
        None => None,
    };
    if replay.is_none()
        && model.is_none()
        && !matches!(args.policy.as_str(), "scripted" | "random" | "zero")
    {
        return Err(Error::usage(format!(
            "--policy: `{}` is not a crane controller (known: scripted, random, zero)",
            args.policy
        )));
    }
    let mut options = ResetOptions::default();
    if let Some(q) = &args.start {
        options.values.insert("start".into(), q.clone());
    }
    if let Some(g) = &args.goal {
        options.values.insert("goal".into(), g.clone());
    }
    let mut env = Crane::new(cfg.clone())?;

    let mut outcomes = Vec::new();
    let mut trace = args.trace.as_ref().map(|_| String::from(TRACE_HEADER));
    for i in 0..args.episodes {
        let seed = args.seed.wrapping_add(i);
        let controller = match (&replay, args.policy.as_str()) {
            (Some(rows), _) => Controller::Replay(rows),
            (None, _) if model.is_some() => match &model {
                Some(m) => Controller::Model(m),
                None => Controller::Zero,
            },
            (None, "scripted") => Controller::Scripted(Box::new(Scripted::new(&cfg))),
            (None, "random") => {
                Controller::Random(Rng::seed_from(derive_seed(seed, RANDOM_POLICY_STREAM)))
            }
            _ => Controller::Zero,
        };
        let trace = if i == 0 { trace.as_mut() } else { None };
        outcomes.push(episode(&mut env, seed, &options, controller, trace)?);
    }

    // Everything the user gave has been accepted by now; only then does a file appear.
    if let (Some(path), Some(text)) = (&args.trace, &trace) {
        crate::run::files::write_atomic(path, text.as_bytes())?;
    }
    match args.format {
        Format::Csv => {
            let mut s = String::from("seed,success,collision,steps,return\n");
            for o in &outcomes {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{:.4}",
                    o.seed,
                    u8::from(o.success),
                    u8::from(o.collision),
                    o.steps,
                    o.ret
                );
            }
            emit(out, &s)
        }
        Format::Table => emit(out, &table(&outcomes)),
    }
}

fn episode(
    env: &mut Crane,
    seed: u64,
    options: &ResetOptions,
    mut controller: Controller<'_>,
    mut trace: Option<&mut String>,
) -> Result<Outcome> {
    let mut obs = env.reset(Some(seed), options)?;
    if let Some(t) = trace.as_deref_mut() {
        trace_row(t, env, 0, 0.0, &[]);
    }
    let mut o = Outcome {
        seed,
        success: false,
        collision: false,
        steps: 0,
        ret: 0.0,
        events: Vec::new(),
    };
    loop {
        let action: Vec<f32> = match &mut controller {
            Controller::Scripted(s) => s.act(&obs),
            Controller::Model(m) => m.act(&obs)?,
            Controller::Random(rng) => (0..4)
                .map(|_| rng.uniform_range(-1.0, 1.0) as f32)
                .collect(),
            Controller::Zero => vec![0.0; 4],
            Controller::Replay(rows) => match rows.get(o.steps as usize) {
                Some(row) => row.to_vec(),
                // The log ran out before the episode ended.
                None => break,
            },
        };
        let step = env.step(&action)?;
        o.steps += 1;
        o.ret += step.reward;
        if let Some(t) = trace.as_deref_mut() {
            trace_row(t, env, o.steps, step.reward, &step.info.events);
        }
        for e in &step.info.events {
            if e.starts_with("collision:") || e == "success" {
                o.events.push(e.clone());
            }
        }
        if step.done() {
            o.success = step.info.metric("success") == Some(1.0);
            o.collision = step.info.metric("collision") == Some(1.0);
            break;
        }
        obs = step.obs;
    }
    Ok(o)
}

fn table(outcomes: &[Outcome]) -> String {
    let mut s = format!(
        "{:>8} {:>7} {:>9} {:>6} {:>10}  events\n",
        "seed", "success", "collision", "steps", "return"
    );
    for o in outcomes {
        let _ = writeln!(
            s,
            "{:>8} {:>7} {:>9} {:>6} {:>10.2}  {}",
            o.seed,
            if o.success { "yes" } else { "no" },
            if o.collision { "yes" } else { "no" },
            o.steps,
            o.ret,
            o.events.join(" ")
        );
    }
    let n = outcomes.len() as f64;
    let successes: Vec<&Outcome> = outcomes.iter().filter(|o| o.success).collect();
    let collisions = outcomes.iter().filter(|o| o.collision).count();
    let mean_steps = if successes.is_empty() {
        "-".to_string()
    } else {
        format!(
            "{:.1}",
            successes.iter().map(|o| f64::from(o.steps)).sum::<f64>() / successes.len() as f64
        )
    };
    let mean_return = outcomes.iter().map(|o| o.ret).sum::<f64>() / n;
    let _ = writeln!(
        s,
        "episodes {}  success_rate {:.3} ({}/{})  collision_rate {:.3} ({}/{})  mean_steps_success {}  mean_return {:.2}",
        outcomes.len(),
        successes.len() as f64 / n,
        successes.len(),
        outcomes.len(),
        collisions as f64 / n,
        collisions,
        outcomes.len(),
        mean_steps,
        mean_return
    );
    s
}

const TRACE_HEADER: &str =
    "step,q0,q1,q2,q3,v0,v1,v2,v3,tip_x,tip_y,tip_z,hook_x,hook_y,hook_z,distance,reward,events\n";

fn trace_row(t: &mut String, env: &Crane, step: u32, reward: f64, events: &[String]) {
    let _ = write!(t, "{step}");
    let q = env.joints();
    let v = env.joint_velocities();
    let (tip, hook) = (env.tip(), env.hook());
    for x in q.iter().chain(&v).chain(&tip).chain(&hook) {
        let _ = write!(t, ",{x:.6}");
    }
    let _ = writeln!(t, ",{:.6},{reward:.6},{}", env.distance(), events.join(";"));
}

/// Writes next to the target and renames, so a reader never sees half a trace and a failed
/// run leaves any old file as it was.
/// Reads logged commands: one row of 4 numbers in [-1, 1] per step; a first row with no number
/// in it is a header.
fn read_actions(path: &Path) -> Result<Vec<[f32; 4]>> {
    let bad = |message: String| Error::BadFile {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut rows = Vec::new();
    for (index, record) in reader.records().enumerate() {
        let record = record.map_err(|e| bad(format!("not valid CSV: {e}")))?;
        let row = record.position().map_or(index as u64 + 1, |p| p.line());
        if index == 0 && record.iter().all(|f| f.parse::<f64>().is_err()) {
            continue;
        }
        if record.len() != 4 {
            return Err(bad(format!(
                "row {row}: expected 4 values (slew, luff, telescope, hoist), got {}",
                record.len()
            )));
        }
        let mut a = [0f32; 4];
        for (k, field) in record.iter().enumerate() {
            let col = k + 1;
            let x: f32 = field.parse().map_err(|_| {
                bad(format!(
                    "row {row}, column {col}: `{field}` is not a number"
                ))
            })?;
            if !x.is_finite() {
                return Err(bad(format!(
                    "row {row}, column {col}: {field} is not a finite number"
                )));
            }
            if !(-1.0..=1.0).contains(&x) {
                return Err(bad(format!(
                    "row {row}, column {col}: {x} is outside [-1, 1]"
                )));
            }
            a[k] = x;
        }
        rows.push(a);
    }
    if rows.is_empty() {
        return Err(bad("no action rows".into()));
    }
    Ok(rows)
}
