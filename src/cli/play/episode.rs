//! One episode of `play`, the same loop for both environments: reset, act, step until the
//! episode ends or a replay runs out, optionally recording every state for a trace or a
//! picture.

use super::controller::Controller;
use crate::env::{Env, ResetOptions, Step};
use crate::error::Result;

/// Keeps the states of an episode (the crane's and the lander's recordings).
pub trait Recorder<E>: Sized {
    /// The state right after reset.
    fn start(env: &E, obs: &[f32]) -> Option<Self>;
    /// The state after a step with `action`.
    fn record(&mut self, env: &E, action: &[f32], step: &Step);
}

/// How an episode went.
pub struct Played<R> {
    pub seed: u64,
    pub steps: u32,
    pub ret: f64,
    /// The last step, if any was taken.
    pub last: Option<Step>,
    /// Every event of the episode, in order.
    pub events: Vec<String>,
    pub recording: Option<R>,
}

pub fn play<E: Env, R: Recorder<E>>(
    env: &mut E,
    seed: u64,
    options: &ResetOptions,
    mut controller: Controller<'_>,
    record: bool,
) -> Result<Played<R>> {
    let mut obs = env.reset(Some(seed), options)?;
    let dim = env.action_space().dim();
    let mut p = Played {
        seed,
        steps: 0,
        ret: 0.0,
        last: None,
        events: Vec::new(),
        recording: if record { R::start(env, &obs) } else { None },
    };
    while let Some(action) = controller.act(&obs, p.steps as usize, dim)? {
        let step = env.step(&action)?;
        p.steps += 1;
        p.ret += step.reward;
        if let Some(r) = p.recording.as_mut() {
            r.record(env, &action, &step);
        }
        p.events.extend(step.info.events.iter().cloned());
        let done = step.done();
        obs.clone_from(&step.obs);
        p.last = Some(step);
        if done {
            break;
        }
    }
    Ok(p)
}
