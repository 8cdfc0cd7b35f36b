//! One episode played from reset to its end (or until the actor has no more actions),
//! optionally recording every state for a trace or a picture: the one loop behind `play` and
//! the report's rendered test episodes.

use crate::env::crane::Crane;
use crate::env::lunar::LunarLander;
use crate::env::{Env, EnvError, ResetOptions, Step};

use super::crane::CraneRecording;
use super::lunar::LunarRecording;

/// Keeps the states of an episode (the crane's and the lander's recordings).
pub trait Recorder<E>: Sized {
    /// The state right after reset.
    fn start(env: &E, obs: &[f32]) -> Option<Self>;
    /// The state after a step with `action`.
    fn record(&mut self, env: &E, action: &[f32], step: &Step);
}

impl Recorder<Crane> for CraneRecording {
    fn start(env: &Crane, _obs: &[f32]) -> Option<Self> {
        Some(CraneRecording::new(env))
    }

    fn record(&mut self, env: &Crane, _action: &[f32], step: &Step) {
        CraneRecording::record(self, env, step.reward, &step.info.events);
    }
}

impl Recorder<LunarLander> for LunarRecording {
    fn start(env: &LunarLander, obs: &[f32]) -> Option<Self> {
        LunarRecording::new(env, obs)
    }

    fn record(&mut self, env: &LunarLander, action: &[f32], step: &Step) {
        let a = [
            action.first().copied().unwrap_or(0.0),
            action.get(1).copied().unwrap_or(0.0),
        ];
        LunarRecording::record(self, env, a, step);
    }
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

/// Plays one episode from `env.reset(seed)`: `act(obs, step)` gives the action of each step
/// (`None` ends the episode early, as a replay that ran out does).
pub fn play<E, R, F, Err>(
    env: &mut E,
    seed: u64,
    options: &ResetOptions,
    mut act: F,
    record: bool,
) -> Result<Played<R>, Err>
where
    E: Env,
    R: Recorder<E>,
    F: FnMut(&[f32], usize) -> Result<Option<Vec<f32>>, Err>,
    Err: From<EnvError>,
{
    let mut obs = env.reset(Some(seed), options)?;
    let mut p = Played {
        seed,
        steps: 0,
        ret: 0.0,
        last: None,
        events: Vec::new(),
        recording: if record { R::start(env, &obs) } else { None },
    };
    while let Some(action) = act(&obs, p.steps as usize)? {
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
