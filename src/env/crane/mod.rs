//! The 4-DOF mini crawler crane (`crane`): move the hook from a start in the start zone to a
//! goal inside a walled pen without touching walls or ground. The task is described in
//! `docs/crane.md`; every number in it is a [`CraneConfig`] field.
//!
//! `kinematics` (actuators, forward kinematics) and `geometry` (the rapier3d collision world)
//! know nothing of episodes; this module turns them into an [`Env`]; `scripted` is the
//! reference controller. Depends only on [`crate::env`] and [`crate::rng`].
//!
//! ```
//! use crane_rl::env::crane::{Crane, CraneConfig, Scripted};
//! use crane_rl::env::{Env, ResetOptions};
//! let cfg = CraneConfig::default();
//! let mut env = Crane::new(cfg.clone()).unwrap();
//! let mut ctl = Scripted::new(&cfg);
//! let mut obs = env.reset(Some(1), &ResetOptions::default()).unwrap();
//! loop {
//!     let step = env.step(&ctl.act(&obs)).unwrap();
//!     if step.done() {
//!         assert_eq!(step.info.metric("success"), Some(1.0));
//!         break;
//!     }
//!     obs = step.obs;
//! }
//! ```

mod config;
mod geometry;
mod kinematics;
mod scripted;
mod sway;
#[cfg(test)]
mod tests;

pub use config::{
    CraneConfig, DividerConfig, GoalBox, JointLimits, ObstacleConfig, PenConfig, RewardConfig,
    StartZone, OBS_XY_HALF_WIDTH, OBS_Z_HEIGHT,
};
pub use geometry::{Contact, Part, World};
pub use kinematics::{forward, ChainPose, JointMotion, Joints, Point};
pub use scripted::Scripted;
pub use sway::Sway;

/// The replay version of the crane in the default mode. A checkpoint resumes only under the
/// version it was written with (`run::resume`'s fingerprint, through [`replay_version`]). Bump
/// it in any commit that changes what a seed and a sequence of actions produce (dynamics,
/// substeps, collisions, rewards, resets, observations); a change that keeps every number
/// bit-identical (a refactor) leaves it. A change of a default bumps it too: the defaults are
/// the task that results are compared on.
pub const REPLAY_VERSION: u32 = 1;
/// The same for sway mode, which has its own so that a change to the swing does not strand the
/// default mode's checkpoints (it was [`REPLAY_VERSION`] until the swing's checks were sized by
/// the hook's speed).
pub const SWAY_REPLAY_VERSION: u32 = 2;

/// The replay version a run of this config replays under.
pub fn replay_version(cfg: &CraneConfig) -> u32 {
    if cfg.sway {
        SWAY_REPLAY_VERSION
    } else {
        REPLAY_VERSION
    }
}

/// The action components in order (each a joint's speed command in [-1, 1]).
pub const ACTION_NAMES: [&str; 4] = ["slew", "luff", "telescope", "hoist"];

use crate::env::{check_action, BoxSpace, Env, EnvError, Info, ResetOptions, Step};
use crate::rng::Rng;

/// Start draws (hook position, then luff, then collision check) before giving up; the default
/// zone needs about one.
const MAX_START_DRAWS: usize = 10_000;
/// Cap on collision checks per control step (see [`Crane::substeps`]).
const MAX_SUBSTEPS: usize = 64;
/// The deepest edge-grazing contact of the hook or boom (in sway mode also the rope) that
/// collision checks may miss (m).
const GRAZE_DEPTH_M: f64 = 0.002;
/// Physics steps per control step in sway mode: 12.5 ms at the default 20 Hz, short against
/// the pendulum's ≥ 0.9 s period. Always this many, however many collision checks the step
/// takes, so that the swing does not depend on them.
const SWAY_SUBSTEPS: usize = 4;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    NotReset,
    Running,
    Done,
}

/// The crane environment. See the module docs.
#[derive(Clone)]
pub struct Crane {
    cfg: CraneConfig,
    world: World,
    obs_space: BoxSpace,
    act_space: BoxSpace,
    rng: Rng,
    phase: Phase,
    q: Joints,
    v: Joints,
    goal: Point,
    pose: ChainPose,
    distance: f64,
    steps: u32,
    limit_hits: u32,
    /// Collision-free separation that substeps must not exceed (m).
    substep_travel: f64,
    /// Collision checks the last step took.
    checks: usize,
    contacts: Vec<Contact>,
    /// The swinging hook, in sway mode only.
    sway: Option<Sway>,
}

/// Refuses a config whose fastest motion would need more than [`MAX_SUBSTEPS`] collision checks
/// in one step (every joint at its top speed, the boom fully out, and in sway mode the hook
/// swinging at its speed limit relative to the tip), rather than capping the checks and letting
/// a part pass through an obstacle unseen.
fn check_substeps(cfg: &CraneConfig, substep_travel: f64) -> Result<(), EnvError> {
    let top = cfg.joints().map(|j| j.max_speed);
    let boom_max = cfg.boom_base_length + cfg.telescope.max;
    let swing = cfg.sway.then(|| sway::max_relative_speed(cfg.hoist.max));
    let worst = kinematics::max_point_travel(&top, boom_max, cfg.dt_s)
        + swing.map_or(0.0, |v| v * cfg.dt_s);
    let needed = (worst / substep_travel).ceil();
    if needed > MAX_SUBSTEPS as f64 {
        let (with_swing, lower) = match swing {
            Some(v) => (
                format!(
                    " and the swinging hook at up to {v:.2} m/s from the tip (√(2 g hoist.max))"
                ),
                "the max_speed values, hoist.max or dt_s",
            ),
            None => (String::new(), "the max_speed values or dt_s"),
        };
        return Err(EnvError::Config(format!(
            "at the joints' max_speed{with_swing} a point of the crane moves up to {worst:.3} m \
             in one dt_s = {} s step, which needs {needed} collision checks of \
             {substep_travel:.4} m; at most {MAX_SUBSTEPS} are allowed: lower {lower}",
            cfg.dt_s
        )));
    }
    Ok(())
}

impl Crane {
    /// Builds the environment; refuses an invalid config.
    pub fn new(cfg: CraneConfig) -> Result<Self, EnvError> {
        cfg.validate()?;
        let world = World::new(&cfg)?;
        let thinnest_part = cfg.rope_radius.min(cfg.boom_radius).min(cfg.hook_radius) * 2.0;
        // Crossing a face: a part cannot jump the thinnest wall if it moves less than the wall
        // plus its own diameter between checks. Grazing an edge or corner is the harder case: a
        // ball of radius r whose centre moves d between checks can miss a contact only if it
        // would have gone less than d²/(8r) deep, so d ≤ √(8 r δ) bounds the missed depth by
        // δ for the hook and the boom. A vertical rope meets no edge before the hook below it
        // does; in sway mode it slants and can, so its radius bounds the spacing there too.
        let mut graze_radius = cfg.hook_radius.min(cfg.boom_radius);
        if cfg.sway {
            graze_radius = graze_radius.min(cfg.rope_radius);
        }
        let graze = (8.0 * graze_radius * GRAZE_DEPTH_M).sqrt();
        let substep_travel = (world.thinnest_obstacle() + thinnest_part).min(graze);
        check_substeps(&cfg, substep_travel)?;
        // A placeholder until the first reset.
        let q = [0.0, cfg.luff.min, cfg.telescope.min, cfg.hoist.min];
        let pose = forward(&cfg, &q);
        Ok(Crane {
            obs_space: BoxSpace::uniform(cfg.obs_dim(), -1.0, 1.0),
            act_space: BoxSpace::uniform(4, -1.0, 1.0),
            world,
            rng: Rng::seed_from(0),
            phase: Phase::NotReset,
            q,
            v: [0.0; 4],
            goal: [0.0; 3],
            pose,
            distance: 0.0,
            steps: 0,
            limit_hits: 0,
            substep_travel,
            checks: 0,
            contacts: Vec::new(),
            sway: None,
            cfg,
        })
    }

    pub fn config(&self) -> &CraneConfig {
        &self.cfg
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// Joint positions q0..q3 (rad, rad, m, m).
    pub fn joints(&self) -> Joints {
        self.q
    }

    /// Joint velocities (rad/s, rad/s, m/s, m/s): hidden state of the default observation.
    pub fn joint_velocities(&self) -> Joints {
        self.v
    }

    pub fn goal(&self) -> Point {
        self.goal
    }

    pub fn tip(&self) -> Point {
        self.pose.tip
    }

    pub fn hook(&self) -> Point {
        self.pose.hook
    }

    /// Hook-to-goal distance (m).
    pub fn distance(&self) -> f64 {
        self.distance
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Collision checks for one step: enough that no point of boom, rope or hook moves more
    /// than the thinnest obstacle plus the thinnest part's diameter between two checks (no part
    /// passes through an obstacle unseen), and at most √(8 r δ) = 0.036 m for the boom's
    /// r = 0.08 and δ = 2 mm (no edge is grazed deeper than 2 mm unseen). At the default
    /// maximum speeds a point moves at most (4.5·(0.5 + 0.25) + 0.5 + 0.8)·0.05 = 0.234 m per
    /// step, i.e. 7 checks; a resting crane needs 1. The 1 cm rope is not bounded this way: in
    /// the default scene the hook below it meets any edge first. Sway mode adds the hook's
    /// speed relative to the tip ([`Crane::checks`]).
    pub fn substeps(&self, motions: &[JointMotion; 4]) -> usize {
        self.checks(motions, 0.0)
    }

    /// Collision checks for one step in which the hook moves at most `hook_speed` (m/s)
    /// relative to the tip: the joints' bound of [`Crane::substeps`] plus `hook_speed · dt_s`,
    /// so that the swinging hook, and the slanted rope between it and the tip, also move no
    /// more than the check spacing between checks. In sway mode the spacing also keeps the 1 cm
    /// rope from grazing an edge deeper than 2 mm unseen: 0.0126 m, so the fastest default
    /// joint motion takes 19 checks, and with the hook at its 10.4 m/s limit 60.
    pub fn checks(&self, motions: &[JointMotion; 4], hook_speed: f64) -> usize {
        let speed = motions.map(|m| m.max_speed());
        let boom_max = self.cfg.boom_base_length + motions[2].q_old.max(motions[2].q_new);
        let travel = kinematics::max_point_travel(&speed, boom_max, self.cfg.dt_s)
            + hook_speed * self.cfg.dt_s;
        ((travel / self.substep_travel).ceil() as usize).clamp(1, MAX_SUBSTEPS)
    }

    /// Collision checks the last step took (0 before the first).
    pub fn last_checks(&self) -> usize {
        self.checks
    }

    /// The joints `k/n` of the way through the step of `motions` (at `k = n` its end exactly).
    fn joints_at(&self, motions: &[JointMotion; 4], k: usize, n: usize) -> Joints {
        if k == n {
            motions.map(|m| m.q_new)
        } else {
            let t = self.cfg.dt_s * k as f64 / n as f64;
            let joints = self.cfg.joints();
            std::array::from_fn(|i| motions[i].at(joints[i], t))
        }
    }

    /// Sway mode: the hook's swing over the step of `motions`, as [`SWAY_SUBSTEPS`] physics
    /// steps with the tip following the joints. Returns the hook at the start and at the end of
    /// each physics step with its offset from the tip there, and the fastest the offset moved
    /// (m/s); `None` in the default mode.
    fn swing(&mut self, motions: &[JointMotion; 4]) -> Option<(Swing, f64)> {
        let mut sway = self.sway.take()?;
        let h = self.cfg.dt_s / SWAY_SUBSTEPS as f64;
        let mut swing: Swing =
            [(self.pose.hook, sub(&self.pose.hook, &self.pose.tip)); SWAY_SUBSTEPS + 1];
        let mut fastest: f64 = 0.0;
        for k in 1..=SWAY_SUBSTEPS {
            let q = self.joints_at(motions, k, SWAY_SUBSTEPS);
            let tip = forward(&self.cfg, &q).tip;
            let hook = sway.advance(&tip, q[3], h);
            let offset = sub(&hook, &tip);
            fastest = fastest.max(kinematics::distance(&offset, &swing[k - 1].1) / h);
            swing[k] = (hook, offset);
        }
        self.sway = Some(sway);
        Some((swing, fastest))
    }

    fn contacts_at(&mut self, q: &Joints) -> bool {
        self.pose = forward(&self.cfg, q);
        self.contacts_at_pose()
    }

    fn contacts_at_pose(&mut self) -> bool {
        self.world.set_pose(&self.pose);
        self.world.contacts(&mut self.contacts);
        !self.contacts.is_empty()
    }

    fn contact_names(&self) -> Vec<String> {
        self.contacts
            .iter()
            .map(|c| format!("{}-{}", c.part.name(), self.world.obstacle_name(c.obstacle)))
            .collect()
    }

    /// The observation of the spec: q by joint range, goal by [-5, 5]² × [0, 5], then the
    /// optional velocities and hook position; every value clipped into [-1, 1].
    pub fn observation(&self) -> Vec<f32> {
        let mut obs = Vec::with_capacity(self.cfg.obs_dim());
        for (q, j) in self.q.iter().zip(self.cfg.joints()) {
            obs.push(2.0 * (q - j.min) / j.range() - 1.0);
        }
        let point = |p: &Point, obs: &mut Vec<f64>| {
            obs.push(p[0] / OBS_XY_HALF_WIDTH);
            obs.push(p[1] / OBS_XY_HALF_WIDTH);
            obs.push(2.0 * p[2] / OBS_Z_HEIGHT - 1.0);
        };
        point(&self.goal, &mut obs);
        if self.cfg.include_velocities {
            for (v, j) in self.v.iter().zip(self.cfg.joints()) {
                obs.push(v / j.max_speed);
            }
        }
        if self.cfg.include_hook {
            point(&self.pose.hook, &mut obs);
        }
        obs.iter().map(|x| x.clamp(-1.0, 1.0) as f32).collect()
    }

    fn info(&self, success: bool, collision: bool, events: Vec<String>) -> Info {
        let mut info = Info {
            events,
            ..Info::default()
        };
        let m = &mut info.metrics;
        m.insert("success", f64::from(u8::from(success)));
        m.insert("collision", f64::from(u8::from(collision)));
        m.insert("limit_hits", f64::from(self.limit_hits));
        m.insert("distance", self.distance);
        m.insert("steps", f64::from(self.steps));
        m.insert("time_s", f64::from(self.steps) * self.cfg.dt_s);
        info
    }

    fn draw_goal(&mut self) -> Point {
        let g = &self.cfg.goal;
        [
            self.rng.uniform_range(g.x_min, g.x_max),
            self.rng.uniform_range(g.y_min, g.y_max),
            self.rng.uniform_range(g.z_min, g.z_max),
        ]
    }

    /// The spec's start: hook centre uniform in the zone, then the luff angle uniform over the
    /// angles that reach it within the telescope and hoist limits, redrawn until the pose is
    /// collision-free. The feasible luff angles form one interval (radius `R = L cos q1` and
    /// rope `q3 = h0 + R tan q1 - z` are monotone in q1 on [0, π/2)), so drawing uniformly on it
    /// is what rejection from the whole luff range gives, without its unbounded loop.
    fn draw_start(&mut self) -> Result<Joints, EnvError> {
        let c = self.cfg.clone();
        let s = &c.start;
        let boom_min = c.boom_base_length + c.telescope.min;
        let boom_max = c.boom_base_length + c.telescope.max;
        for _ in 0..MAX_START_DRAWS {
            let azimuth = self.rng.uniform_range(s.azimuth_min, s.azimuth_max);
            let radius = self.rng.uniform_range(s.radius_min, s.radius_max);
            let z = self.rng.uniform_range(s.z_min, s.z_max);
            let mut lo = c.luff.min;
            let mut hi = c.luff.max;
            // L = R / cos q1 within the telescope range.
            lo = lo.max((radius / boom_min).min(1.0).acos());
            if radius > boom_max {
                continue;
            }
            hi = hi.min((radius / boom_max).acos());
            // q3 = h0 + R tan q1 - z within the hoist range.
            lo = lo.max(((z + c.hoist.min - c.pivot_height) / radius).atan());
            hi = hi.min(((z + c.hoist.max - c.pivot_height) / radius).atan());
            if lo > hi {
                continue;
            }
            let luff = self.rng.uniform_range(lo, hi);
            let q = [
                azimuth,
                luff,
                (radius / luff.cos() - c.boom_base_length).clamp(c.telescope.min, c.telescope.max),
                (c.pivot_height + radius * luff.tan() - z).clamp(c.hoist.min, c.hoist.max),
            ];
            if !self.contacts_at(&q) {
                return Ok(q);
            }
        }
        Err(EnvError::Config(format!(
            "crane: no collision-free start found in {MAX_START_DRAWS} draws; check [start]"
        )))
    }

    fn pinned_start(&mut self, q: &[f64]) -> Result<Joints, EnvError> {
        let bad = |reason: String| EnvError::BadOption {
            name: "start".into(),
            reason,
        };
        let q: Joints = q
            .try_into()
            .map_err(|_| bad(format!("needs 4 values q0,q1,q2,q3, got {}", q.len())))?;
        for (i, (x, j)) in q.iter().zip(self.cfg.joints()).enumerate() {
            if x.is_nan() {
                return Err(bad(format!("q{i} is not a number")));
            }
            if x.is_infinite() {
                return Err(bad(format!("q{i} = {x} is not finite")));
            }
            if *x < j.min || *x > j.max {
                return Err(bad(format!(
                    "q{i} = {x} is outside its limits [{}, {}]",
                    j.min, j.max
                )));
            }
        }
        if self.contacts_at(&q) {
            return Err(bad(format!(
                "the start pose is in collision ({})",
                self.contact_names().join(", ")
            )));
        }
        Ok(q)
    }

    fn pinned_goal(g: &[f64]) -> Result<Point, EnvError> {
        let bad = |reason: String| EnvError::BadOption {
            name: "goal".into(),
            reason,
        };
        let g: Point = g
            .try_into()
            .map_err(|_| bad(format!("needs 3 values x,y,z, got {}", g.len())))?;
        let h = OBS_XY_HALF_WIDTH;
        if let Some(i) = g.iter().position(|x| x.is_nan()) {
            return Err(bad(format!("{} is not a number", ["x", "y", "z"][i])));
        }
        if !g.iter().all(|x| x.is_finite())
            || g[0].abs() > h
            || g[1].abs() > h
            || g[2] < 0.0
            || g[2] > OBS_Z_HEIGHT
        {
            return Err(bad(format!(
                "({}, {}, {}) must be finite and inside [-{h}, {h}]² × [0, {OBS_Z_HEIGHT}]",
                g[0], g[1], g[2]
            )));
        }
        Ok(g)
    }
}

/// The hook at the start and at the end of each physics step of a control step, with its offset
/// from the tip there.
type Swing = [(Point, Point); SWAY_SUBSTEPS + 1];

fn sub(a: &Point, b: &Point) -> Point {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The swinging hook `k/n` of the way through the step, with the tip at `tip` then: at the end
/// of a physics step where it is, in between at the tip plus the offset interpolated linearly,
/// so that it moves relative to the tip no faster than the fastest physics step.
fn swing_hook(swing: &Swing, tip: &Point, k: usize, n: usize) -> Point {
    let (j, r) = ((k * SWAY_SUBSTEPS) / n, (k * SWAY_SUBSTEPS) % n);
    if r == 0 {
        return swing[j].0;
    }
    let f = r as f64 / n as f64;
    let (a, b) = (swing[j].1, swing[j + 1].1);
    std::array::from_fn(|i| tip[i] + a[i] + (b[i] - a[i]) * f)
}

impl Env for Crane {
    fn id(&self) -> &'static str {
        "crane"
    }

    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }

    /// Goal first, then start, and both are always drawn, so pinning one through `options`
    /// leaves the other as the seed would have drawn it.
    fn reset(&mut self, seed: Option<u64>, options: &ResetOptions) -> Result<Vec<f32>, EnvError> {
        // A refused reset (unknown option, bad goal or start) leaves the environment needing a
        // reset, never still in the previous episode or half way into a new one.
        self.phase = Phase::NotReset;
        if let Some(name) = options
            .values
            .keys()
            .find(|k| *k != "start" && *k != "goal")
        {
            return Err(EnvError::BadOption {
                name: name.clone(),
                reason: "unknown option (known: start, goal)".into(),
            });
        }
        let goal = match options.values.get("goal") {
            Some(g) => Some(Self::pinned_goal(g)?),
            None => None,
        };
        if let Some(seed) = seed {
            self.rng = Rng::seed_from(seed);
        }
        let drawn_goal = self.draw_goal();
        let q = match options.values.get("start") {
            Some(q) => self.pinned_start(q)?,
            None => self.draw_start()?,
        };
        self.goal = goal.unwrap_or(drawn_goal);
        self.q = q;
        self.v = [0.0; 4];
        self.pose = forward(&self.cfg, &q);
        self.world.set_pose(&self.pose);
        // A fresh rapier world per episode, so that reset(seed) does not depend on history.
        self.sway = self.cfg.sway.then(|| {
            let max_speed = sway::max_relative_speed(self.cfg.hoist.max);
            Sway::new(
                &self.pose.tip,
                &self.pose.hook,
                q[3],
                self.cfg.hook_radius,
                max_speed,
            )
        });
        self.checks = 0;
        self.distance = kinematics::distance(&self.pose.hook, &self.goal);
        self.steps = 0;
        self.limit_hits = 0;
        self.phase = Phase::Running;
        Ok(self.observation())
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        check_action(&self.act_space, action)?;
        match self.phase {
            Phase::NotReset => return Err(EnvError::NotReset),
            Phase::Done => return Err(EnvError::StepAfterDone),
            Phase::Running => {}
        }
        let dt = self.cfg.dt_s;
        let joints = self.cfg.joints();
        let motions: [JointMotion; 4] = std::array::from_fn(|i| {
            JointMotion::step(joints[i], self.q[i], self.v[i], f64::from(action[i]), dt)
        });
        let collided = self.advance(&motions);
        let previous = self.distance;
        self.distance = kinematics::distance(&self.pose.hook, &self.goal);
        self.steps += 1;
        let (reward, success, events) = self.score(previous, &motions, collided);
        let terminated = collided || success;
        let truncated = !terminated && self.steps >= self.cfg.max_steps;
        if terminated || truncated {
            self.phase = Phase::Done;
        }
        Ok(Step {
            obs: self.observation(),
            reward,
            terminated,
            truncated,
            info: self.info(success, collided, events),
        })
    }
}

impl Crane {
    /// Moves the joints by one step's motions, checking for contacts along the way (the swing
    /// first, as it does not depend on the checks, then the checks along it). A crane that
    /// touches something stops where it first touched, at rest; whether it did is returned.
    fn advance(&mut self, motions: &[JointMotion; 4]) -> bool {
        let swing = self.swing(motions);
        let n = match &swing {
            Some((_, fastest)) => self.checks(motions, *fastest),
            None => self.substeps(motions),
        };
        self.checks = n;
        for k in 1..=n {
            let q = self.joints_at(motions, k, n);
            self.pose = forward(&self.cfg, &q);
            if let Some((swing, _)) = &swing {
                self.pose.hook = swing_hook(swing, &self.pose.tip, k, n);
            }
            if self.contacts_at_pose() {
                self.q = q;
                self.v = [0.0; 4];
                return true;
            }
        }
        self.q = motions.map(|m| m.q_new);
        self.v = motions.map(|m| m.v_new);
        false
    }

    /// The step's reward (Table 4's structure: progress, the goal bonus, the collision and
    /// joint-limit penalties), whether it reached the goal, and its events, given the distance
    /// before the step.
    fn score(
        &mut self,
        previous: f64,
        motions: &[JointMotion; 4],
        collided: bool,
    ) -> (f64, bool, Vec<String>) {
        let r = &self.cfg.reward;
        let mut reward = r.c3 * (previous - self.distance);
        let mut events = Vec::new();
        // A crane stopped by a collision did not reach the positions where a joint would clamp.
        if !collided && motions.iter().any(|m| m.clamped) {
            reward += r.c6;
            self.limit_hits += 1;
            for (i, m) in motions.iter().enumerate() {
                if m.clamped {
                    events.push(format!("limit:q{i}"));
                }
            }
        }
        // A collision wins over reaching the goal in the same step.
        let success = !collided && self.distance <= r.success_distance;
        if collided {
            reward += r.c5;
            events.extend(
                self.contact_names()
                    .into_iter()
                    .map(|c| format!("collision:{c}")),
            );
        } else if success {
            reward += r.c4;
            events.push("success".into());
        }
        (reward, success, events)
    }
}
