//! The [`Env`] itself: reset draws the terrain and the initial push, step fires the engines,
//! advances the world one 1/50 s step and scores it, all in Gymnasium's order.

use rapier2d::prelude::Vec2;

use super::consts::*;
use super::world::{LunarPhysics, LunarProbe, LunarWorld};
use super::{Draws, LunarConfig};
use crate::env::{check_action, BoxSpace, Env, EnvError, Info, ResetOptions, Step};
use crate::rng::Rng;

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The lander came to rest (Box2D put it to sleep): +100.
    Landed,
    /// The hull touched the moon: -100.
    Crashed,
    /// |x| ≥ 1 in observation units: -100.
    OutOfBounds,
    /// Cut by the time limit.
    Truncated,
}

impl Outcome {
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Landed => "landed",
            Outcome::Crashed => "crashed",
            Outcome::OutOfBounds => "out_of_bounds",
            Outcome::Truncated => "truncated",
        }
    }
}

/// What one episode carries between steps.
struct Episode {
    world: LunarWorld,
    /// The previous step's shaping term (None before the reset step).
    prev_shaping: Option<f64>,
    /// Latched at the hull's first touch, as Gymnasium's `game_over`.
    game_over: bool,
    /// Gymnasium's latched `ground_contact` flags ([`LunarWorld::leg_touching`]), as of the
    /// last step: what the observation, the leg reward and the wind's test read.
    leg_contact: [bool; 2],
    /// Box2D's angle is unwrapped; rapier's rotation is not, so the turns are counted here.
    angle_rad: f64,
    wrapped_angle_rad: f32,
    wind_idx: i64,
    torque_idx: i64,
    steps: u32,
    outcome: Option<Outcome>,
    /// Terrain heights at the chunk x positions (m).
    terrain_y: [f64; CHUNKS],
    /// The last step's main-engine power (0 or 0.5..1) and side power (signed, 0 or 0.5..1).
    engines: [f64; 2],
}

impl Episode {
    /// Gymnasium's wind and turbulence, applied while no leg touches: a force on the hull and
    /// a torque for one step, each `tanh(sin(0.02 k) + sin(0.01 π k))` of its own clock `k`.
    fn blow(&mut self, config: &LunarConfig) {
        // tanh(sin(2kx) + sin(πkx)) with k = 0.01 never repeats.
        let wave = |k: i64| {
            let k = k as f64;
            ((0.02 * k).sin() + (std::f64::consts::PI * 0.01 * k).sin()).tanh()
        };
        let wind = wave(self.wind_idx) * config.wind_power;
        self.wind_idx += 1;
        self.world
            .hull_force_for_one_step(Vec2::new(wind as f32, 0.0));
        let torque = wave(self.torque_idx) * config.turbulence_power;
        self.torque_idx += 1;
        self.world.hull_torque_for_one_step(torque as f32);
    }

    /// The engines' impulses for the clipped action `a` (each with its dispersion draws);
    /// the main and side engines' powers, which the fuel cost reads.
    fn fire_engines(&mut self, a: [f64; 2], draws: &mut Draws) -> Result<(f64, f64), EnvError> {
        let pos = self.world.hull_state().position;
        let angle = self.angle_rad;
        let (x, y) = (pos.x as f64, pos.y as f64);
        let tip = (angle.sin(), angle.cos());
        let side = (-tip.1, tip.0);
        let d0 = draws.uniform(-1.0, 1.0)? / SCALE;
        let d1 = draws.uniform(-1.0, 1.0)? / SCALE;

        self.engines = [0.0; 2];
        let mut m_power = 0.0;
        if a[0] > 0.0 {
            m_power = (a[0].clamp(0.0, 1.0) + 1.0) * 0.5;
            self.engines[0] = m_power;
            let reach = MAIN_ENGINE_Y_LOCATION_PX / SCALE + 2.0 * d0;
            let ox = tip.0 * reach + side.0 * d1;
            let oy = -tip.1 * reach - side.1 * d1;
            let k = MAIN_ENGINE_POWER * m_power;
            self.world.hull_impulse_at(
                Vec2::new((-ox * k) as f32, (-oy * k) as f32),
                Vec2::new((x + ox) as f32, (y + oy) as f32),
            );
        }
        let mut s_power = 0.0;
        if a[1].abs() > 0.5 {
            let direction = a[1].signum();
            s_power = a[1].abs().clamp(0.5, 1.0);
            self.engines[1] = direction * s_power;
            let lever = 3.0 * d1 + direction * SIDE_ENGINE_AWAY_PX / SCALE;
            let ox = tip.0 * d0 + side.0 * lever;
            let oy = -tip.1 * d0 - side.1 * lever;
            let k = SIDE_ENGINE_POWER * s_power;
            self.world.hull_impulse_at(
                Vec2::new((-ox * k) as f32, (-oy * k) as f32),
                Vec2::new(
                    (x + ox - tip.0 * SIDE_ENGINE_X_PX / SCALE) as f32,
                    (y + oy + tip.1 * SIDE_ENGINE_HEIGHT_PX / SCALE) as f32,
                ),
            );
        }
        Ok((m_power, s_power))
    }

    /// After the physics step: the contacts, the unwrapped angle, and Gymnasium's 8
    /// observations; whether the lander has come to rest.
    fn observe(&mut self) -> ([f64; 8], bool) {
        if self.world.hull_touching() {
            self.game_over = true;
        }
        for (i, c) in self.leg_contact.iter_mut().enumerate() {
            *c = self.world.leg_touching(i);
        }
        let asleep = self.world.asleep();
        let hull = self.world.hull_state();
        let wrapped = hull.wrapped_angle_rad;
        let mut turn = wrapped - self.wrapped_angle_rad;
        if turn > std::f32::consts::PI {
            turn -= 2.0 * std::f32::consts::PI;
        } else if turn < -std::f32::consts::PI {
            turn += 2.0 * std::f32::consts::PI;
        }
        self.wrapped_angle_rad = wrapped;
        self.angle_rad += turn as f64;
        // Box2D zeroes the velocities of bodies it puts to sleep.
        let (vel, angvel) = if asleep {
            (Vec2::ZERO, 0.0)
        } else {
            (hull.velocity, hull.angular_velocity_rad_s)
        };
        let pos = hull.position;
        let state = [
            (pos.x as f64 - W / 2.0) / OBS_X_SCALE,
            (pos.y as f64 - OBS_Y_OFFSET) / OBS_Y_SCALE,
            vel.x as f64 * (W / 2.0) / FPS,
            vel.y as f64 * (H / 2.0) / FPS,
            self.angle_rad,
            20.0 * angvel as f64 / FPS,
            if self.leg_contact[0] { 1.0 } else { 0.0 },
            if self.leg_contact[1] { 1.0 } else { 0.0 },
        ];
        (state, asleep)
    }

    /// Gymnasium's reward: the change of the shaping term, the fuel cost of the engines'
    /// `powers`, and the terminal ±100; the episode's outcome if it ended.
    fn score(
        &mut self,
        state: &[f64; 8],
        powers: (f64, f64),
        asleep: bool,
    ) -> (f64, Option<Outcome>) {
        let shaping = -100.0 * (state[0] * state[0] + state[1] * state[1]).sqrt()
            - 100.0 * (state[2] * state[2] + state[3] * state[3]).sqrt()
            - 100.0 * state[4].abs()
            + 10.0 * state[6]
            + 10.0 * state[7];
        let mut reward = match self.prev_shaping {
            Some(prev) => shaping - prev,
            None => 0.0,
        };
        self.prev_shaping = Some(shaping);
        reward -= powers.0 * 0.30;
        reward -= powers.1 * 0.03;

        // Gymnasium's order: a crash or leaving the screen pays -100, then coming to rest
        // pays +100 and wins.
        let mut outcome = None;
        if self.game_over || state[0].abs() >= 1.0 {
            reward = -100.0;
            outcome = Some(if self.game_over {
                Outcome::Crashed
            } else {
                Outcome::OutOfBounds
            });
        }
        if asleep {
            reward = 100.0;
            outcome = Some(Outcome::Landed);
        }
        (reward, outcome)
    }
}

/// What the current episode looks like: the bodies as the world holds them, for drawing.
#[derive(Clone, Debug, PartialEq)]
pub struct LanderView {
    /// Hull origin (m) and its unwrapped angle (rad).
    pub hull: ([f64; 2], f64),
    /// Each leg's centre (m) and angle (rad).
    pub legs: [([f64; 2], f64); 2],
    pub leg_contact: [bool; 2],
    /// Terrain heights (m) at x = 0, 2, …, 20 m.
    pub terrain_y: Vec<f64>,
    /// Main-engine power (0 when off) and side-engine power, signed by direction (0 when off).
    pub engines: [f64; 2],
}

/// Gymnasium's `LunarLanderContinuous-v3` on rapier2d.
pub struct LunarLander {
    config: LunarConfig,
    physics: LunarPhysics,
    draws: Draws,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    episode: Option<Episode>,
}

/// Observation scaling, Gymnasium's `state` formula.
const OBS_X_SCALE: f64 = W / 2.0;
const OBS_Y_OFFSET: f64 = HELIPAD_Y + LEG_DOWN_PX / SCALE;
const OBS_Y_SCALE: f64 = H / 2.0;

impl LunarLander {
    /// A lander drawing from a seeded [`Rng`] (seed 0 until the first `reset(Some(seed))`).
    pub fn new(config: LunarConfig) -> Result<Self, EnvError> {
        Self::with_draws(config, Draws::Seeded(Rng::seed_from(0)))
    }

    /// A lander with its random numbers from `draws` (e.g. recorded from Gymnasium).
    pub fn with_draws(config: LunarConfig, draws: Draws) -> Result<Self, EnvError> {
        Self::with_physics(config, draws, LunarPhysics::default())
    }

    /// A lander under other solver and contact settings than the port's: for the calibration
    /// example, not for experiments.
    #[doc(hidden)]
    pub fn with_physics(
        config: LunarConfig,
        draws: Draws,
        physics: LunarPhysics,
    ) -> Result<Self, EnvError> {
        config.validate()?;
        let tau = 2.0 * std::f32::consts::PI;
        Ok(LunarLander {
            config,
            physics,
            draws,
            observation_space: BoxSpace {
                low: vec![-2.5, -2.5, -10.0, -10.0, -tau, -10.0, -0.0, -0.0],
                high: vec![2.5, 2.5, 10.0, 10.0, tau, 10.0, 1.0, 1.0],
            },
            action_space: BoxSpace::uniform(2, -1.0, 1.0),
            episode: None,
        })
    }

    /// Replaces the draw source; takes effect at the next reset.
    pub fn set_draws(&mut self, draws: Draws) {
        self.draws = draws;
    }

    pub fn config(&self) -> &LunarConfig {
        &self.config
    }

    /// How the current episode ended, once it has.
    pub fn outcome(&self) -> Option<Outcome> {
        self.episode.as_ref().and_then(|e| e.outcome)
    }

    /// Steps taken in the current episode (the reset step not counted).
    pub fn elapsed_steps(&self) -> u32 {
        self.episode.as_ref().map_or(0, |e| e.steps)
    }

    /// The bodies, terrain and engines of the current episode.
    pub fn view(&self) -> Option<LanderView> {
        let e = self.episode.as_ref()?;
        let [hull, l0, l1] = e.world.body_poses();
        let xy = |p: Vec2| [f64::from(p.x), f64::from(p.y)];
        Some(LanderView {
            hull: (xy(hull.0), e.angle_rad),
            legs: [(xy(l0.0), f64::from(l0.1)), (xy(l1.0), f64::from(l1.1))],
            leg_contact: e.leg_contact,
            terrain_y: e.terrain_y.to_vec(),
            engines: e.engines,
        })
    }

    /// Velocities, joint angles, sleep timer and penetrations inside the world, for the
    /// calibration example.
    #[doc(hidden)]
    pub fn probe(&self) -> Option<LunarProbe> {
        Some(self.episode.as_ref()?.world.probe())
    }

    /// The hull's and legs' masses (kg) and the hull's centre of mass in its own frame (m):
    /// what the tests compare with Box2D's.
    pub fn mass_properties(&self) -> Option<(f32, f32, Vec2)> {
        let e = self.episode.as_ref()?;
        Some(e.world.part_masses())
    }

    fn terrain(&mut self) -> Result<[f64; CHUNKS], EnvError> {
        let mut height = [0.0; CHUNKS + 1];
        for h in height.iter_mut() {
            *h = self.draws.uniform(0.0, H / 2.0)?;
        }
        for h in &mut height[CHUNKS / 2 - 2..=CHUNKS / 2 + 2] {
            *h = HELIPAD_Y;
        }
        let mut smooth = [0.0; CHUNKS];
        for (i, s) in smooth.iter_mut().enumerate() {
            // Python's height[-1] is the last element; 0.33 (not 1/3) is Gymnasium's.
            let before = if i == 0 {
                height[CHUNKS]
            } else {
                height[i - 1]
            };
            *s = 0.33 * (before + height[i] + height[i + 1]);
        }
        Ok(smooth)
    }

    /// One control step on the current episode; `action` already checked. Returns the step
    /// (truncation not yet decided) and the terminal outcome, if any.
    /// One step, in Gymnasium's order: wind, engines, physics, observe, score.
    fn advance(&mut self, action: [f64; 2]) -> Result<(Step, Option<Outcome>), EnvError> {
        let Some(e) = self.episode.as_mut() else {
            return Err(EnvError::NotReset);
        };
        if self.config.enable_wind && !(e.leg_contact[0] || e.leg_contact[1]) {
            e.blow(&self.config);
        }
        let powers = e.fire_engines(action.map(|v| v.clamp(-1.0, 1.0)), &mut self.draws)?;
        e.world.step();
        let (state, asleep) = e.observe();
        let (reward, outcome) = e.score(&state, powers, asleep);
        let step = Step {
            obs: state.iter().map(|&v| v as f32).collect(),
            reward,
            terminated: outcome.is_some(),
            truncated: false,
            info: Info::default(),
        };
        Ok((step, outcome))
    }
}

impl Env for LunarLander {
    fn id(&self) -> &'static str {
        "lunar"
    }

    fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>, options: &ResetOptions) -> Result<Vec<f32>, EnvError> {
        // A refused reset ends the previous episode too: stepping it on would be a surprise.
        self.episode = None;
        if let Some(name) = options.values.keys().next() {
            return Err(EnvError::BadOption {
                name: name.clone(),
                reason: "lunar takes no reset options".into(),
            });
        }
        if let Some(seed) = seed {
            self.draws.reseed(seed);
        }
        self.episode = None;
        let smooth_y = self.terrain()?;
        let mut world = LunarWorld::new(self.config.gravity as f32, &smooth_y, &self.physics);
        let fx = self.draws.uniform(-INITIAL_RANDOM, INITIAL_RANDOM)?;
        let fy = self.draws.uniform(-INITIAL_RANDOM, INITIAL_RANDOM)?;
        world.initial_push(Vec2::new(fx as f32, fy as f32));
        let (wind_idx, torque_idx) = if self.config.enable_wind {
            (
                self.draws.integer(-9999, 9999)?,
                self.draws.integer(-9999, 9999)?,
            )
        } else {
            (0, 0)
        };
        self.episode = Some(Episode {
            world,
            prev_shaping: None,
            game_over: false,
            leg_contact: [false; 2],
            angle_rad: 0.0,
            wrapped_angle_rad: 0.0,
            wind_idx,
            torque_idx,
            steps: 0,
            outcome: None,
            terrain_y: smooth_y,
            engines: [0.0; 2],
        });
        // Gymnasium returns the observation of one zero-action step taken inside reset.
        let (step, _) = self.advance([0.0, 0.0])?;
        Ok(step.obs)
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        check_action(&self.action_space, action)?;
        match &self.episode {
            None => return Err(EnvError::NotReset),
            Some(e) if e.outcome.is_some() => return Err(EnvError::StepAfterDone),
            Some(_) => {}
        }
        let (mut step, terminal) = self.advance([action[0] as f64, action[1] as f64])?;
        let max_steps = self.config.max_episode_steps;
        let Some(e) = self.episode.as_mut() else {
            return Err(EnvError::NotReset);
        };
        e.steps += 1;
        let outcome = match terminal {
            Some(o) => Some(o),
            None if e.steps >= max_steps => Some(Outcome::Truncated),
            None => None,
        };
        // Gymnasium's TimeLimit flags truncation at the limit even on a terminal step.
        step.truncated = e.steps >= max_steps;
        if let Some(o) = outcome {
            e.outcome = Some(o);
            step.info
                .metrics
                .insert("landed", (o == Outcome::Landed) as u8 as f64);
            step.info
                .metrics
                .insert("crashed", (o == Outcome::Crashed) as u8 as f64);
            step.info
                .metrics
                .insert("out_of_bounds", (o == Outcome::OutOfBounds) as u8 as f64);
            step.info.events.push(o.name().to_string());
        }
        Ok(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::lunar::heuristic;

    fn lander() -> LunarLander {
        LunarLander::new(LunarConfig::default()).unwrap()
    }

    fn reset(env: &mut LunarLander, seed: u64) -> Vec<f32> {
        env.reset(Some(seed), &ResetOptions::default()).unwrap()
    }

    /// Gymnasium's recorded episodes: `(policy, draws, actions, observations)`.
    type GoldenEpisode = (String, Vec<f64>, Vec<[f32; 2]>, Vec<[f32; 8]>);

    fn golden() -> Vec<GoldenEpisode> {
        golden_file("lunar_golden.json")
    }

    /// One recorded file of `tests/data/`, parsed.
    fn recorded(name: &str) -> serde_json::Value {
        let path = format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
    }

    /// The episodes of one recorded file in `tests/data/`, with the wind and torque indices
    /// among the draws when the file has them (wind on).
    fn golden_file(name: &str) -> Vec<GoldenEpisode> {
        let v = recorded(name);
        let nums = |x: &serde_json::Value| -> Vec<f64> {
            x.as_array()
                .unwrap()
                .iter()
                .map(|n| n.as_f64().unwrap())
                .collect()
        };
        v["episodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| {
                let mut draws = nums(&e["terrain_heights"]);
                draws.extend(nums(&e["initial_force"]));
                if !e["wind_indices"].is_null() {
                    draws.extend(nums(&e["wind_indices"]));
                }
                draws.extend(nums(&e["reset_dispersion"]));
                let mut actions = Vec::new();
                let mut obs = vec![std::array::from_fn(|i| nums(&e["reset_obs"])[i] as f32)];
                for s in e["steps"].as_array().unwrap() {
                    draws.extend(nums(&s["dispersion"]));
                    let a = nums(&s["action"]);
                    actions.push([a[0] as f32, a[1] as f32]);
                    let o = nums(&s["obs"]);
                    obs.push(std::array::from_fn(|i| o[i] as f32));
                }
                (
                    e["policy"].as_str().unwrap().to_string(),
                    draws,
                    actions,
                    obs,
                )
            })
            .collect()
    }

    /// Worst |ours - Box2D| per observation dimension (x, y, vx, vy, angle, angular velocity)
    /// over the first 10 free-flight steps and over the whole free flight, and the number of
    /// free-flight steps compared.
    fn free_flight_deviation(
        config: &LunarConfig,
        episodes: Vec<GoldenEpisode>,
    ) -> ([f32; 6], [f32; 6], usize) {
        let mut early = [0.0f32; 6];
        let mut worst = [0.0f32; 6];
        let mut flight_steps = 0;
        for (_, draws, actions, obs) in episodes {
            let mut env = LunarLander::with_draws(config.clone(), Draws::recorded(draws)).unwrap();
            let mut ours = vec![env.reset(None, &ResetOptions::default()).unwrap()];
            for a in &actions {
                let s = env.step(a).unwrap();
                let done = s.done();
                ours.push(s.obs);
                if done {
                    break;
                }
            }
            // Free flight: up to (not including) the first step either side reports a contact.
            for (k, (g, o)) in obs.iter().zip(&ours).enumerate() {
                if g[6] + g[7] + o[6] + o[7] > 0.0 {
                    break;
                }

                for d in 0..6 {
                    let err = (g[d] - o[d]).abs();
                    worst[d] = worst[d].max(err);
                    if k < 10 {
                        early[d] = early[d].max(err);
                    }
                }
                flight_steps += 1;
            }
        }
        (early, worst, flight_steps)
    }

    #[test]
    fn lunar_golden_free_flight_tracks_box2d() {
        let (early, worst, flight_steps) = free_flight_deviation(&LunarConfig::default(), golden());
        eprintln!("first 10 steps {early:?}, all {flight_steps} steps {worst:?}");
        assert!(
            flight_steps > 2000,
            "only {flight_steps} free-flight steps compared"
        );
        // The bounds are 1.3 to 2.4 times the deviations this test prints (recorded in
        // docs/lunar-lander.md). What is left comes from Box2D's first-step leg snap (its lift
        // and turn are modelled, not replayed; its legs then close from ±0.54 rad, ours start
        // at ±0.4) and f32 rounding, amplified by the open-loop replay of actions over up to
        // 200 steps.
        assert!(early.iter().all(|&e| e < 0.005), "first 10 steps {early:?}");
        let bound = [0.02, 0.012, 0.04, 0.012, 0.032, 0.016];
        for d in 0..6 {
            assert!(worst[d] < bound[d], "dim {d}: {} >= {}", worst[d], bound[d]);
        }
    }

    /// The same replay with Gymnasium's wind on (wind_power 15, turbulence_power 1.5, the
    /// defaults), the wind and torque indices taken from the recording. Over the first 10
    /// steps the wind alone (up to 3 m/s² sideways) would move vx by up to 0.12 in observation
    /// units, so a wrong wave, sign, index step or point of application fails the bound.
    /// Whole flights are printed, not bounded: the heuristic's actions replayed open-loop while
    /// hovering against the wind drift for hundreds of steps (its episodes run to 739), and
    /// the hull's crash step, which the leg-contact filter does not exclude, is not free
    /// flight (random episodes jump there by up to 3.3 in 0.4·ω).
    #[test]
    fn lunar_golden_wind_early_flight_tracks_box2d() {
        let config = LunarConfig {
            enable_wind: true,
            ..LunarConfig::default()
        };
        let (early, worst, flight_steps) =
            free_flight_deviation(&config, golden_file("lunar_golden_wind.json"));
        eprintln!("wind: first 10 steps {early:?}, all {flight_steps} steps {worst:?}");
        assert!(
            flight_steps > 2000,
            "only {flight_steps} free-flight steps compared"
        );
        assert!(early.iter().all(|&e| e < 0.005), "first 10 steps {early:?}");
    }

    fn shaping(s: &[f32]) -> f64 {
        let s: Vec<f64> = s.iter().map(|&v| v as f64).collect();
        -100.0 * (s[0] * s[0] + s[1] * s[1]).sqrt()
            - 100.0 * (s[2] * s[2] + s[3] * s[3]).sqrt()
            - 100.0 * s[4].abs()
            + 10.0 * s[6]
            + 10.0 * s[7]
    }

    #[test]
    fn lunar_action_mapping_thresholds_and_clipping() {
        let first = |a: [f32; 2]| {
            let mut env = lander();
            reset(&mut env, 3);
            env.step(&a).unwrap()
        };
        let off = first([0.0, 0.0]);
        // a0 = 0 keeps the main engine off, |a1| = 0.5 the side engines.
        assert_eq!(first([0.0, 0.5]).obs, off.obs);
        assert_eq!(first([-1.0, -0.5]).obs, off.obs);
        assert_ne!(first([0.01, 0.0]).obs, off.obs);
        assert_ne!(first([0.0, 0.51]).obs, off.obs);
        // Clipping: beyond 1 is full power.
        assert_eq!(first([5.0, -3.0]).obs, first([1.0, -1.0]).obs);
        assert_eq!(first([5.0, -3.0]).reward, first([1.0, -1.0]).reward);
        let mut env = lander();
        reset(&mut env, 3);
        assert!(matches!(
            env.step(&[f32::NAN, 0.0]),
            Err(EnvError::NonFiniteAction { index: 0, .. })
        ));
        assert!(matches!(
            env.step(&[0.0]),
            Err(EnvError::ActionShape {
                expected: 2,
                got: 1
            })
        ));
    }

    #[test]
    fn lunar_reward_is_shaping_difference_minus_fuel() {
        let mut env = lander();
        let mut obs = reset(&mut env, 11);
        let mut rng = Rng::seed_from(5);
        for _ in 0..60 {
            let a = [
                rng.uniform_range(-1.0, 1.0) as f32,
                rng.uniform_range(-1.0, 1.0) as f32,
            ];
            let s = env.step(&a).unwrap();
            if s.done() {
                break;
            }
            let m = if a[0] > 0.0 {
                (a[0] as f64 + 1.0) / 2.0
            } else {
                0.0
            };
            let side = if a[1].abs() > 0.5 {
                (a[1].abs() as f64).clamp(0.5, 1.0)
            } else {
                0.0
            };
            let expected = shaping(&s.obs) - shaping(&obs) - 0.3 * m - 0.03 * side;
            // The observation is f32; the reward comes from the f64 state.
            assert!(
                (s.reward - expected).abs() < 1e-3,
                "{} vs {expected}",
                s.reward
            );
            obs = s.obs;
        }
    }

    #[test]
    fn lunar_terminal_rewards_latch_and_step_after_done_is_an_error() {
        // Zero actions from seed 0: a free fall that ends on the hull.
        let mut env = lander();
        reset(&mut env, 0);
        let mut last = None;
        for _ in 0..1000 {
            let s = env.step(&[0.0, 0.0]).unwrap();
            if s.done() {
                last = Some(s);
                break;
            }
        }
        let last = last.expect("a free fall ends");
        assert!(last.terminated && last.reward == -100.0);
        assert_eq!(env.outcome(), Some(Outcome::Crashed));
        assert_eq!(last.info.metric("crashed"), Some(1.0));
        assert_eq!(env.step(&[0.0, 0.0]), Err(EnvError::StepAfterDone));
        assert_eq!(env.step(&[1.0, 0.0]), Err(EnvError::StepAfterDone));
        // The heuristic comes to rest with both legs down: +100 wins over the shaping.
        let mut obs = reset(&mut env, 0);
        loop {
            let s = env.step(&heuristic(&obs)).unwrap();
            if s.done() {
                assert_eq!(env.outcome(), Some(Outcome::Landed));
                assert!(s.terminated && s.reward == 100.0);
                break;
            }
            obs = s.obs;
        }
        let mut fresh = lander();
        assert_eq!(fresh.step(&[0.0, 0.0]), Err(EnvError::NotReset));
    }

    #[test]
    fn lunar_truncates_at_the_step_limit() {
        let config = LunarConfig {
            max_episode_steps: 5,
            ..Default::default()
        };
        let mut env = LunarLander::new(config).unwrap();
        let mut obs = reset(&mut env, 1);
        for k in 1..=5 {
            let s = env.step(&heuristic(&obs)).unwrap();
            assert_eq!(s.truncated, k == 5);
            assert!(!s.terminated);
            obs = s.obs;
        }
        assert_eq!(env.outcome(), Some(Outcome::Truncated));
        assert_eq!(env.step(&[0.0, 0.0]), Err(EnvError::StepAfterDone));
    }

    #[test]
    fn lunar_seeded_episodes_repeat_and_differ_across_seeds() {
        let run = |seed| {
            let mut env = lander();
            let mut obs = reset(&mut env, seed);
            let mut all = obs.clone();
            for _ in 0..100 {
                let s = env.step(&heuristic(&obs)).unwrap();
                all.extend(&s.obs);
                if s.done() {
                    break;
                }
                obs = s.obs;
            }
            all
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
        let mut env = lander();
        let opts = ResetOptions {
            values: [("goal".to_string(), vec![1.0])].into(),
        };
        assert!(matches!(
            env.reset(Some(1), &opts),
            Err(EnvError::BadOption { .. })
        ));
    }

    #[test]
    fn lunar_observations_stay_inside_the_declared_bounds() {
        let mut env = lander();
        let space = env.observation_space().clone();
        let mut rng = Rng::seed_from(9);
        let mut steps = 0;
        for seed in 0..200 {
            let mut obs = reset(&mut env, seed);
            assert!(space.contains(&obs), "{obs:?}");
            loop {
                let a = if seed % 2 == 0 {
                    [
                        rng.uniform_range(-1.0, 1.0) as f32,
                        rng.uniform_range(-1.0, 1.0) as f32,
                    ]
                } else {
                    heuristic(&obs)
                };
                let s = env.step(&a).unwrap();
                steps += 1;
                assert!(space.contains(&s.obs), "seed {seed}: {:?}", s.obs);
                if s.done() {
                    break;
                }
                obs = s.obs;
            }
        }
        assert!(steps > 20_000, "{steps}");
    }

    #[test]
    fn lunar_mass_properties_match_box2d() {
        let mut env = lander();
        reset(&mut env, 0);
        let (hull, leg, com) = env.mass_properties().unwrap();
        assert!((hull - 4.8167).abs() < 1e-3 && (leg - 0.0711).abs() < 1e-3);
        assert!((com.y - 0.1013).abs() < 1e-3);
    }

    /// The spec's fidelity bar (Gymnasium on Box2D: mean 280.3, 99 of 100 above 200).
    #[test]
    fn lunar_heuristic_scores_like_gymnasium() {
        let mut env = lander();
        let mut returns = Vec::new();
        for seed in 0..100 {
            let mut obs = reset(&mut env, seed);
            let mut ret = 0.0;
            loop {
                let s = env.step(&heuristic(&obs)).unwrap();
                ret += s.reward;
                if s.done() {
                    break;
                }
                obs = s.obs;
            }
            returns.push(ret);
        }
        let mean = returns.iter().sum::<f64>() / 100.0;
        let above = returns.iter().filter(|&&r| r > 200.0).count();
        assert!(
            mean >= 250.0 && above >= 95,
            "mean {mean}, {above} above 200"
        );
    }

    /// The heuristic with wind against Gymnasium 1.4.0 / Box2D's (wind_power 15,
    /// turbulence_power 1.5), recorded on seeds 0..499 with numpy's draws in
    /// `tests/data/lunar_wind_heuristic_gymnasium.json`: mean 200.6 (std 138.4), 80.0% above
    /// 200, mean length 351.7 (std 189.6; 13 of 500 run to the time limit), and 208 of the
    /// 429 landings come to rest with a leg flag down (Gymnasium's latched `ground_contact`).
    /// The port's seeds 0..99 are a different sample of the same distribution, so each figure
    /// must lie within two standard errors of Gymnasium's for a sample of that size. Before
    /// the flags latched as Gymnasium's: mean length 280.1, no landing with a flag down.
    #[test]
    fn lunar_wind_heuristic_scores_like_gymnasium() {
        let v = recorded("lunar_wind_heuristic_gymnasium.json");
        let recorded = v["episodes"].as_array().unwrap();
        let field =
            |k: &str| -> Vec<f64> { recorded.iter().map(|e| e[k].as_f64().unwrap()).collect() };
        let mean_sd = |xs: &[f64]| {
            let n = xs.len() as f64;
            let m = xs.iter().sum::<f64>() / n;
            let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
            (m, var.sqrt())
        };
        let box2d_returns = field("return");
        let (box2d_mean, box2d_sd) = mean_sd(&box2d_returns);
        let (box2d_len, box2d_len_sd) = mean_sd(&field("length"));
        let box2d_above = box2d_returns.iter().filter(|&&r| r > 200.0).count() as f64
            / box2d_returns.len() as f64;
        let box2d_landed: Vec<&serde_json::Value> = recorded
            .iter()
            .filter(|e| e["outcome"] == "landed")
            .collect();
        let box2d_flag_down = box2d_landed
            .iter()
            .filter(|e| e["final_legs"].as_array().unwrap().iter().any(|f| f == 0))
            .count() as f64
            / box2d_landed.len() as f64;

        let config = LunarConfig {
            enable_wind: true,
            ..LunarConfig::default()
        };
        let mut env = LunarLander::new(config).unwrap();
        let (mut returns, mut lengths) = (Vec::new(), Vec::new());
        let (mut landed, mut flag_down) = (0u32, 0u32);
        for seed in 0..100 {
            let mut obs = reset(&mut env, seed);
            let (mut ret, mut len) = (0.0, 0.0);
            loop {
                let s = env.step(&heuristic(&obs)).unwrap();
                ret += s.reward;
                len += 1.0;
                let done = s.done();
                obs = s.obs;
                if done {
                    break;
                }
            }
            if env.outcome() == Some(Outcome::Landed) {
                landed += 1;
                flag_down += u32::from(obs[6] == 0.0 || obs[7] == 0.0);
            }
            returns.push(ret);
            lengths.push(len);
        }
        let k = returns.len() as f64;
        let mean = returns.iter().sum::<f64>() / k;
        let above = returns.iter().filter(|&&r| r > 200.0).count() as f64 / k;
        let mean_len = lengths.iter().sum::<f64>() / k;
        let share = f64::from(flag_down) / f64::from(landed.max(1));
        eprintln!(
            "wind heuristic: mean {mean:.1} (Box2D {box2d_mean:.1}), above 200 {above:.2} \
             ({box2d_above:.2}), mean length {mean_len:.1} ({box2d_len:.1}), landings with a \
             flag down {flag_down} of {landed} ({box2d_flag_down:.2})"
        );
        let se = |sd: f64, n: f64| 2.0 * sd / n.sqrt();
        assert!(
            (mean - box2d_mean).abs() <= se(box2d_sd, k),
            "mean {mean:.1} against Box2D's {box2d_mean:.1}"
        );
        let p = box2d_above;
        assert!(
            (above - p).abs() <= se((p * (1.0 - p)).sqrt(), k),
            "share above 200 {above:.2} against Box2D's {p:.2}"
        );
        assert!(
            (mean_len - box2d_len).abs() <= se(box2d_len_sd, k),
            "mean length {mean_len:.1} against Box2D's {box2d_len:.1}"
        );
        let p = box2d_flag_down;
        assert!(
            (share - p).abs() <= se((p * (1.0 - p)).sqrt(), f64::from(landed)),
            "landings with a flag down {share:.2} against Box2D's {p:.2}"
        );
    }

    /// Runs `policy` (`heuristic`, `random` or `zero`; random from a generator seeded with
    /// the episode's seed) on seeds 0..100 and returns the outcomes and the mean length.
    fn outcomes(policy: &str) -> (std::collections::BTreeMap<&'static str, u32>, f64) {
        let mut env = lander();
        let mut counts = std::collections::BTreeMap::new();
        let mut steps = 0;
        for seed in 0..100 {
            let mut rng = Rng::seed_from(seed);
            let mut act = |obs: &[f32]| match policy {
                "heuristic" => heuristic(obs),
                "random" => [
                    rng.uniform_range(-1.0, 1.0) as f32,
                    rng.uniform_range(-1.0, 1.0) as f32,
                ],
                _ => [0.0, 0.0],
            };
            let mut obs = reset(&mut env, seed);
            loop {
                let s = env.step(&act(&obs)).unwrap();
                steps += 1;
                if s.done() {
                    break;
                }
                obs = s.obs;
            }
            *counts.entry(env.outcome().unwrap().name()).or_insert(0) += 1;
        }
        (counts, steps as f64 / 100.0)
    }

    /// Gymnasium 1.4.0 / Box2D, seeds 0..99, zero actions: 100 of 100 crash, mean length
    /// 70.4 (50..113). The legs' 40 N·m motors yield on a free-fall impact and the hull hits.
    #[test]
    fn lunar_zero_policy_crashes_like_box2d() {
        let (counts, mean_len) = outcomes("zero");
        let crashed = counts.get("crashed").copied().unwrap_or(0);
        assert!(crashed >= 97, "{counts:?}");
        assert!((60.0..=80.0).contains(&mean_len), "mean length {mean_len}");
    }

    /// Gymnasium 1.4.0 / Box2D, seeds 0..99, uniform random actions (numpy's stream, so not
    /// the same actions): 71 crash, 29 leave the screen, none survive to the limit; mean
    /// length 109.1 (69..203).
    #[test]
    fn lunar_random_policy_ends_like_box2d() {
        let (counts, mean_len) = outcomes("random");
        let crashed = counts.get("crashed").copied().unwrap_or(0);
        let out = counts.get("out_of_bounds").copied().unwrap_or(0);
        assert!(crashed + out >= 97, "{counts:?}");
        assert!((55..=85).contains(&crashed), "{counts:?}");
        assert!((94.0..=124.0).contains(&mean_len), "mean length {mean_len}");
    }

    /// One recorded episode replayed: the recorded actions, then (past their end) zero
    /// actions with zero dispersion for up to `extra` steps. Returns our rewards, one per step
    /// taken, and whether the last one ended the episode.
    fn replay(draws: &[f64], actions: &[[f32; 2]], extra: usize) -> (Vec<f64>, bool) {
        let mut draws = draws.to_vec();
        draws.extend(std::iter::repeat_n(0.0, 2 * extra));
        let mut env =
            LunarLander::with_draws(LunarConfig::default(), Draws::recorded(draws)).unwrap();
        env.reset(None, &ResetOptions::default()).unwrap();
        let mut rewards = Vec::new();
        let past_end = vec![[0.0f32; 2]; extra];
        for a in actions.iter().chain(&past_end) {
            let s = env.step(a).unwrap();
            rewards.push(s.reward);
            if s.done() {
                return (rewards, true);
            }
        }
        (rewards, false)
    }

    /// Box2D's return (the recorded rewards) and ours for every recorded zero and random
    /// episode, and Box2D's and our length of every recorded heuristic episode (it ends when
    /// the lander falls asleep), replayed with the recorded draws and actions. The contact
    /// and solver constants were fitted on seeds 100..=104 (`tools/fit_lunar_contact.rs`);
    /// the bounds are the targets, on the other half, 105..=109: mean |return diff| < 5 and
    /// the sleep step within 3 on average (measured 4.86, and 2.2 steps late on average, at
    /// most 4; before the fits 6.33 and 12.8, at most 19).
    #[test]
    fn lunar_golden_returns_and_sleep_steps() {
        let v = recorded("lunar_golden.json");
        let episodes = v["episodes"].as_array().unwrap();
        // [fit half, test half]
        let mut crash_diffs = [Vec::new(), Vec::new()];
        let mut sleep_diffs = [Vec::new(), Vec::new()];
        for ((policy, draws, actions, _), e) in golden().into_iter().zip(episodes) {
            let seed = e["seed"].as_u64().unwrap();
            let half = (seed >= 105) as usize;
            let box2d: f64 = e["steps"]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| s["reward"].as_f64().unwrap())
                .sum();
            let (rewards, ended) = replay(&draws, &actions, 100);
            let ours: f64 = rewards.iter().sum();
            if policy == "heuristic" {
                let diff = rewards.len() as i64 - actions.len() as i64;
                eprintln!(
                    "{policy} {seed}: Box2D asleep at {} ({box2d:.1}), ours at {}{} ({ours:.1}), {diff:+}",
                    actions.len(),
                    rewards.len(),
                    if ended { "" } else { " (not ended)" },
                );
                assert!(ended, "{policy} {seed} never fell asleep");
                sleep_diffs[half].push(diff);
            } else {
                let diff = (ours - box2d).abs();
                eprintln!(
                    "{policy} {seed}: Box2D {box2d:.1} in {} steps, ours {ours:.1} in {}, |diff| {diff:.1}",
                    actions.len(),
                    rewards.len()
                );
                crash_diffs[half].push(diff);
            }
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let abs: Vec<Vec<f64>> = sleep_diffs
            .iter()
            .map(|h| h.iter().map(|d| d.abs() as f64).collect())
            .collect();
        for (h, name) in ["fit", "test"].iter().enumerate() {
            eprintln!(
                "{name} half: zero+random mean |return diff| {:.2}; heuristic sleep step diffs {:?}",
                mean(&crash_diffs[h]),
                sleep_diffs[h]
            );
        }
        let test_return = mean(&crash_diffs[1]);
        assert!(
            test_return < 5.0,
            "test half: mean |return diff| {test_return}"
        );
        let test_sleep = mean(&abs[1]);
        let worst = abs[1].iter().copied().fold(0.0, f64::max);
        assert!(
            test_sleep <= 3.0 && worst <= 4.0,
            "test half: sleep steps off by {test_sleep} on average, {worst} at worst"
        );
    }

    /// Gymnasium's recorded zero and random episodes, replayed with their draws and
    /// actions: each ends at -100 within a few steps of Box2D's end (past the recorded
    /// actions the engines stay off, for at most 8 steps).
    #[test]
    fn lunar_golden_zero_and_random_episodes_end_like_box2d() {
        for (policy, mut draws, actions, _) in golden() {
            if policy == "heuristic" {
                continue;
            }
            // Two dispersion draws per extra step, zero dispersion.
            draws.extend([0.0; 16]);
            let mut env =
                LunarLander::with_draws(LunarConfig::default(), Draws::recorded(draws)).unwrap();
            env.reset(None, &ResetOptions::default()).unwrap();
            let mut last = None;
            let past_end = [[0.0f32; 2]; 8];
            for (k, a) in actions.iter().chain(&past_end).enumerate() {
                let s = env.step(a).unwrap();
                if s.done() {
                    last = Some((k + 1, s.reward));
                    break;
                }
            }
            let (len, reward) = last.unwrap_or((actions.len() + past_end.len(), 0.0));
            eprintln!(
                "{policy}: Box2D {} steps, ours {len} ({reward})",
                actions.len()
            );
            assert_eq!(
                reward, -100.0,
                "{policy}: ours ended at {len} with {reward}"
            );
            // Later: at most the 8 zero-action steps past the recording. Earlier: zero seed
            // 102 ends 9 steps before Box2D (its lander bounces on one leg for 12 steps, ours
            // for 3; with the contact constants before the fit it ended 6 steps early).
            assert!(
                len <= actions.len() + 8 && len + 10 >= actions.len(),
                "{policy}: {len} steps, Box2D {}",
                actions.len()
            );
        }
    }
}
