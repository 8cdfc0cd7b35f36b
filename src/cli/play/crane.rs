//! `play --env crane`: the per-episode table (or CSV) and the trace of the crane.

use std::fmt::Write as _;

use super::Format;

use crate::render::crane::{CraneFrame, CraneRecording};
use crate::render::episode::Played;

fn metric(p: &Played<CraneRecording>, name: &str) -> bool {
    p.last
        .as_ref()
        .filter(|s| s.done())
        .and_then(|s| s.info.metric(name))
        == Some(1.0)
}

/// What `play` prints for these episodes.
pub fn report(played: &[Played<CraneRecording>], format: Format) -> String {
    match format {
        Format::Csv => {
            let mut s = String::from("seed,success,collision,steps,return\n");
            for p in played {
                let _ = writeln!(
                    s,
                    "{},{},{},{},{:.4}",
                    p.seed,
                    u8::from(metric(p, "success")),
                    u8::from(metric(p, "collision")),
                    p.steps,
                    p.ret
                );
            }
            s
        }
        Format::Table => table(played),
    }
}

fn table(played: &[Played<CraneRecording>]) -> String {
    let mut s = format!(
        "{:>8} {:>7} {:>9} {:>6} {:>10}  events\n",
        "seed", "success", "collision", "steps", "return"
    );
    let yes = |b: bool| if b { "yes" } else { "no" };
    for p in played {
        let events: Vec<&str> = p
            .events
            .iter()
            .filter(|e| e.starts_with("collision:") || *e == "success")
            .map(String::as_str)
            .collect();
        let _ = writeln!(
            s,
            "{:>8} {:>7} {:>9} {:>6} {:>10.2}  {}",
            p.seed,
            yes(metric(p, "success")),
            yes(metric(p, "collision")),
            p.steps,
            p.ret,
            events.join(" ")
        );
    }
    let n = played.len() as f64;
    let successes: Vec<_> = played.iter().filter(|p| metric(p, "success")).collect();
    let collisions = played.iter().filter(|p| metric(p, "collision")).count();
    let mean_steps = if successes.is_empty() {
        "-".to_string()
    } else {
        let total: f64 = successes.iter().map(|p| f64::from(p.steps)).sum();
        format!("{:.1}", total / successes.len() as f64)
    };
    let mean_return = played.iter().map(|p| p.ret).sum::<f64>() / n;
    let _ = writeln!(
        s,
        "episodes {}  success_rate {:.3} ({}/{})  collision_rate {:.3} ({}/{})  mean_steps_success {}  mean_return {:.2}",
        played.len(),
        successes.len() as f64 / n,
        successes.len(),
        played.len(),
        collisions as f64 / n,
        collisions,
        played.len(),
        mean_steps,
        mean_return
    );
    s
}

const TRACE_HEADER: &str =
    "step,q0,q1,q2,q3,v0,v1,v2,v3,tip_x,tip_y,tip_z,hook_x,hook_y,hook_z,distance,reward,events\n";

/// One row per recorded state, the start (step 0) first.
pub fn trace(rec: &CraneRecording) -> String {
    let mut t = String::from(TRACE_HEADER);
    for f in &rec.frames {
        row(&mut t, f);
    }
    t
}

fn row(t: &mut String, f: &CraneFrame) {
    let _ = write!(t, "{}", f.step);
    for x in f.q.iter().chain(&f.v).chain(&f.tip).chain(&f.hook) {
        let _ = write!(t, ",{x:.6}");
    }
    let _ = writeln!(
        t,
        ",{:.6},{:.6},{}",
        f.distance,
        f.reward,
        f.events.join(";")
    );
}
