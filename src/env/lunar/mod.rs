//! A port of Gymnasium's `LunarLanderContinuous-v3` (Box2D) to rapier2d: the paper's sanity
//! environment, whose reward scale is known (solved = 200).
//!
//! `config` holds the options Gymnasium's constructor takes, `draws` where the random numbers
//! come from (a seeded [`crate::rng::Rng`] or a recorded list, for replaying Gymnasium
//! episodes), `world` builds and steps the rapier scene with Box2D's semantics (impulses,
//! touching contacts, sleep), `lander` is the [`Env`](super::Env), `heuristic` Gymnasium's
//! scripted controller. Depends only on [`super`] and
//! [`crate::rng`]. The port and how faithful it is: `docs/lunar-lander.md`.

mod config;
mod draws;
mod heuristic;
mod lander;
mod world;

pub use config::LunarConfig;
pub use draws::Draws;
pub use heuristic::heuristic;
pub use lander::{LanderView, LunarLander, Outcome};
#[doc(hidden)]
pub use world::{LunarPhysics, LunarProbe};

/// The replay version of LunarLander. A checkpoint resumes only under the version it was
/// written with (`run::resume`'s fingerprint). Bump it in any commit that changes what a seed
/// and a sequence of actions produce (dynamics, contacts, wind, rewards, resets, observations);
/// a change that keeps every number bit-identical (a refactor) leaves it.
/// 2: contact softness, skin and the time-of-impact touching rule fitted on the recorded
/// Gymnasium episodes.
/// 3: 12 stabilisation passes and a 0.01 m skin, refitted on the same episodes.
/// 4: the legs' contact flags latch as Gymnasium's (any EndContact clears a leg's flag), so
/// a leg crossing from one terrain edge to the next reads "no contact" and the wind applies;
/// the surface is one oriented polyline, so a sliding foot crosses the edges' joints.
pub const REPLAY_VERSION: u32 = 4;

/// The action components in order, as Gymnasium's LunarLanderContinuous reads them: the main and the lateral engine.
pub const ACTION_NAMES: [&str; 2] = ["main", "lateral"];

/// Gymnasium's constants, in its units (pixels where it uses pixels).
pub(crate) mod consts {
    pub const FPS: f64 = 50.0;
    pub const DT_S: f32 = 1.0 / 50.0;
    /// Pixels per metre.
    pub const SCALE: f64 = 30.0;
    pub const MAIN_ENGINE_POWER: f64 = 13.0;
    pub const SIDE_ENGINE_POWER: f64 = 0.6;
    pub const INITIAL_RANDOM: f64 = 1000.0;
    pub const LANDER_POLY_PX: [(f64, f64); 6] = [
        (-14.0, 17.0),
        (-17.0, 0.0),
        (-17.0, -10.0),
        (17.0, -10.0),
        (17.0, 0.0),
        (14.0, 17.0),
    ];
    pub const LEG_AWAY_PX: f64 = 20.0;
    pub const LEG_DOWN_PX: f64 = 18.0;
    pub const LEG_W_PX: f64 = 2.0;
    pub const LEG_H_PX: f64 = 8.0;
    pub const SIDE_ENGINE_HEIGHT_PX: f64 = 14.0;
    /// Gymnasium uses 17 instead of SIDE_ENGINE_HEIGHT for the x offset of the side engines.
    pub const SIDE_ENGINE_X_PX: f64 = 17.0;
    pub const SIDE_ENGINE_AWAY_PX: f64 = 12.0;
    pub const MAIN_ENGINE_Y_LOCATION_PX: f64 = 4.0;
    pub const VIEWPORT_W_PX: f64 = 600.0;
    pub const VIEWPORT_H_PX: f64 = 400.0;
    pub const W: f64 = VIEWPORT_W_PX / SCALE;
    pub const H: f64 = VIEWPORT_H_PX / SCALE;
    pub const CHUNKS: usize = 11;
    pub const HELIPAD_Y: f64 = H / 4.0;
    pub const MAX_EPISODE_STEPS: u32 = 1000;
}
