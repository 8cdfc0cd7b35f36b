//! `play --env lunar`: the per-episode table (or CSV) and the trace of the lander.

use std::fmt::Write as _;

use super::Format;
use crate::env::lunar::Outcome;

use crate::render::episode::Played;
use crate::render::lunar::LunarRecording;

/// How a played episode ended: the lander's outcome, or a time limit of its own when a
/// replayed file ran out first.
pub fn outcome(p: &Played<LunarRecording>) -> &'static str {
    let names = [
        Outcome::Landed,
        Outcome::Crashed,
        Outcome::OutOfBounds,
        Outcome::Truncated,
    ];
    let done = p.last.as_ref().filter(|s| s.done());
    done.and_then(|s| {
        names
            .iter()
            .map(|o| o.name())
            .find(|n| s.info.events.iter().any(|e| e == n))
    })
    .unwrap_or(Outcome::Truncated.name())
}

/// What `play` prints for these episodes.
pub fn report(played: &[Played<LunarRecording>], format: Format) -> String {
    let mut s = String::new();
    match format {
        Format::Csv => s.push_str("seed,return,length,outcome\n"),
        Format::Table => s.push_str(" seed     return  length  outcome\n"),
    }
    for p in played {
        let _ = match format {
            Format::Csv => writeln!(s, "{},{:.4},{},{}", p.seed, p.ret, p.steps, outcome(p)),
            Format::Table => writeln!(
                s,
                "{:>5} {:>10.2} {:>7}  {}",
                p.seed,
                p.ret,
                p.steps,
                outcome(p)
            ),
        };
    }
    if format == Format::Table {
        s.push_str(&summary(played));
    }
    s
}

fn summary(played: &[Played<LunarRecording>]) -> String {
    let n = played.len().max(1) as f64;
    let mean = played.iter().map(|p| p.ret).sum::<f64>() / n;
    let var = played.iter().map(|p| (p.ret - mean).powi(2)).sum::<f64>() / n;
    let min = played.iter().map(|p| p.ret).fold(f64::INFINITY, f64::min);
    let max = played
        .iter()
        .map(|p| p.ret)
        .fold(f64::NEG_INFINITY, f64::max);
    let above = played.iter().filter(|p| p.ret > 200.0).count();
    let mean_len = played.iter().map(|p| f64::from(p.steps)).sum::<f64>() / n;
    format!(
        "episodes {}  mean {:.2}  std {:.2}  min {:.2}  max {:.2}  above_200 {}  mean_length {:.1}\n",
        played.len(),
        mean,
        var.sqrt(),
        min,
        max,
        above,
        mean_len
    )
}

const TRACE_HEADER: &str =
    "step,a0,a1,x,y,vx,vy,angle,angular_velocity,leg0,leg1,reward,terminated,truncated\n";

/// One row per recorded state: the reset's own zero-action step as step 0, then each step.
pub fn trace(rec: &LunarRecording) -> String {
    let mut t = String::from(TRACE_HEADER);
    for f in &rec.frames {
        let _ = write!(t, "{},{},{}", f.step, f.action[0], f.action[1]);
        for v in &f.obs {
            let _ = write!(t, ",{v}");
        }
        let _ = writeln!(
            t,
            ",{},{},{}",
            f.reward,
            u8::from(f.terminated),
            u8::from(f.truncated)
        );
    }
    t
}
