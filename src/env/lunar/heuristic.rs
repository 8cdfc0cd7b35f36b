//! Built-in lunar controllers: Gymnasium's scripted `heuristic` (the fidelity yardstick:
//! it scores 280 on Box2D), a uniform random policy and the zero action.

use crate::rng::Rng;

/// Gymnasium's `heuristic(env, s)` for the continuous lander: steer the angle towards the
/// pad, hover at a height proportional to the horizontal offset, and once a leg touches only
/// brake the fall.
pub fn heuristic(s: &[f32]) -> [f32; 2] {
    let s: [f64; 8] = std::array::from_fn(|i| s.get(i).copied().unwrap_or(0.0) as f64);
    // Point towards the centre, but never more than 0.4 rad (22°).
    let angle_targ = (s[0] * 0.5 + s[2] * 1.0).clamp(-0.4, 0.4);
    let hover_targ = 0.55 * s[0].abs();
    let mut angle_todo = (angle_targ - s[4]) * 0.5 - s[5] * 1.0;
    let mut hover_todo = (hover_targ - s[1]) * 0.5 - s[3] * 0.5;
    if s[6] != 0.0 || s[7] != 0.0 {
        angle_todo = 0.0;
        hover_todo = -s[3] * 0.5;
    }
    [
        (hover_todo * 20.0 - 1.0).clamp(-1.0, 1.0) as f32,
        (-angle_todo * 20.0).clamp(-1.0, 1.0) as f32,
    ]
}

/// A controller `crane-rl play --env lunar` can run.
#[derive(Clone, Debug)]
pub enum Controller {
    Heuristic,
    /// Uniform in [-1, 1]² from its own generator (reseeded per episode by the caller).
    Random(Rng),
    Zero,
}

impl Controller {
    /// The controller named on the command line; `None` for an unknown name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "heuristic" => Some(Controller::Heuristic),
            "random" => Some(Controller::Random(Rng::seed_from(0))),
            "zero" => Some(Controller::Zero),
            _ => None,
        }
    }

    pub const NAMES: &'static str = "heuristic, random, zero";

    /// Restarts the controller's own randomness for the episode with this seed.
    pub fn reseed(&mut self, seed: u64) {
        if let Controller::Random(rng) = self {
            *rng = Rng::seed_from(seed);
        }
    }

    pub fn act(&mut self, obs: &[f32]) -> [f32; 2] {
        match self {
            Controller::Heuristic => heuristic(obs),
            Controller::Random(rng) => [
                rng.uniform_range(-1.0, 1.0) as f32,
                rng.uniform_range(-1.0, 1.0) as f32,
            ],
            Controller::Zero => [0.0, 0.0],
        }
    }
}
