//! The reference controller of the spec: climb above the highest obstacle on the way, slew to
//! the goal azimuth with the radius set by luff and telescope, then descend onto the goal.
//!
//! It reads only the observation (joints and goal), like a learned policy, and drives each
//! joint with a saturated proportional command towards a target. The travel pose keeps the
//! boom as long and as steep as the goal radius allows, which gives the most clearance over
//! walls and divider.

use super::config::CraneConfig;
use super::geometry::World;
use super::kinematics::{forward, Joints, Point};
use super::{OBS_XY_HALF_WIDTH, OBS_Z_HEIGHT};

/// Time constant of the proportional joint commands (s): slow enough that the 0.1 s
/// acceleration lag of the actuators does not make it overshoot.
const TAU_S: f64 = 0.3;
/// Clearance above the highest obstacle on the way (m), beyond the hook radius.
const CLEARANCE_M: f64 = 0.25;
/// Distance kept from the telescope's and luff's hard limits, so that targets never push a
/// joint into a clamp (which costs reward).
const LIMIT_MARGIN: f64 = 0.05;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    /// Raise the hook to the safe height and set the travel luff and telescope.
    Lift,
    /// Turn to the goal azimuth at the safe height.
    Slew,
    /// Lower the hook onto the goal.
    Descend,
}

#[derive(Clone, Debug)]
struct Plan {
    goal: Point,
    azimuth: f64,
    luff: f64,
    telescope: f64,
    safe_z: f64,
    stage: Stage,
}

/// The scripted crane controller. Call [`Scripted::reset`] between episodes (it also replans
/// by itself when the goal in the observation changes).
#[derive(Clone, Debug)]
pub struct Scripted {
    cfg: CraneConfig,
    /// World-frame boxes (min, max) of every obstacle except ground and turret.
    obstacles: Vec<([f64; 3], [f64; 3])>,
    plan: Option<Plan>,
}

impl Scripted {
    /// A controller for the crane built from `cfg` (an invalid config leaves it without
    /// obstacles, which the environment itself would have refused anyway).
    pub fn new(cfg: &CraneConfig) -> Self {
        let mut obstacles = Vec::new();
        if let Ok(world) = World::new(cfg) {
            for i in 0..world.obstacle_count() {
                let name = world.obstacle_name(i);
                if name == "ground" || name == "turret" {
                    continue;
                }
                if let Some(b) = world.obstacle_aabb(i) {
                    obstacles.push((
                        [b.mins.x as f64, b.mins.y as f64, b.mins.z as f64],
                        [b.maxs.x as f64, b.maxs.y as f64, b.maxs.z as f64],
                    ));
                }
            }
        }
        Scripted {
            cfg: cfg.clone(),
            obstacles,
            plan: None,
        }
    }

    pub fn reset(&mut self) {
        self.plan = None;
    }

    /// Joints and goal decoded from the first 7 observation values.
    fn decode(&self, obs: &[f32]) -> (Joints, Point) {
        let o = |i: usize| f64::from(obs.get(i).copied().unwrap_or(0.0));
        let j = self.cfg.joints();
        let q = std::array::from_fn(|i| j[i].min + (o(i) + 1.0) / 2.0 * j[i].range());
        let goal = [
            o(4) * OBS_XY_HALF_WIDTH,
            o(5) * OBS_XY_HALF_WIDTH,
            (o(6) + 1.0) / 2.0 * OBS_Z_HEIGHT,
        ];
        (q, goal)
    }

    /// Highest obstacle top the hook or boom can pass over while slewing from `from` to `to`
    /// (rad): any obstacle whose footprint, widened by the hook radius and the clearance,
    /// meets the swept sector out to the longest boom.
    fn highest_on_the_way(&self, from: f64, to: f64) -> f64 {
        let reach = self.cfg.boom_base_length + self.cfg.telescope.max;
        let pad = self.cfg.hook_radius + CLEARANCE_M;
        let n_az = (((to - from).abs() / 1f64.to_radians()).ceil() as usize).max(1);
        let n_r = (reach / 0.05).ceil() as usize;
        let mut top = 0.0f64;
        for (lo, hi) in &self.obstacles {
            if hi[2] <= top {
                continue;
            }
            let hit = (0..=n_az).any(|i| {
                let az = from + (to - from) * i as f64 / n_az as f64;
                let (s, c) = az.sin_cos();
                (0..=n_r).any(|k| {
                    let r = reach * k as f64 / n_r as f64;
                    let (x, y) = (r * c, r * s);
                    x >= lo[0] - pad && x <= hi[0] + pad && y >= lo[1] - pad && y <= hi[1] + pad
                })
            });
            if hit {
                top = hi[2];
            }
        }
        top
    }

    fn plan(&self, q: &Joints, goal: Point) -> Plan {
        let c = &self.cfg;
        let radius = goal[0].hypot(goal[1]);
        let azimuth = goal[1]
            .atan2(goal[0])
            .clamp(c.slew.min + LIMIT_MARGIN, c.slew.max - LIMIT_MARGIN);
        let boom = c.boom_base_length + c.telescope.max - LIMIT_MARGIN;
        let luff = (radius / boom)
            .min(1.0)
            .acos()
            .clamp(c.luff.min + LIMIT_MARGIN, c.luff.max - LIMIT_MARGIN);
        let telescope = (radius / luff.cos() - c.boom_base_length).clamp(
            c.telescope.min + LIMIT_MARGIN,
            c.telescope.max - LIMIT_MARGIN,
        );
        let travel_tip_z = forward(c, &[azimuth, luff, telescope, c.hoist.min]).tip[2];
        let safe_z = (self.highest_on_the_way(q[0], azimuth) + c.hook_radius + CLEARANCE_M)
            .max(goal[2])
            .min(travel_tip_z - c.hoist.min - LIMIT_MARGIN);
        Plan {
            goal,
            azimuth,
            luff,
            telescope,
            safe_z,
            stage: Stage::Lift,
        }
    }

    /// The command in [-1, 1] that moves joint `i` from `q` towards `target`.
    fn drive(&self, i: usize, q: f64, target: f64) -> f32 {
        let j = self.cfg.joints()[i];
        let target = target.clamp(j.min, j.max);
        ((target - q) / (j.max_speed * TAU_S)).clamp(-1.0, 1.0) as f32
    }

    /// The rope length that puts the hook at height `z` under the current tip.
    fn rope_for(&self, q: &Joints, z: f64) -> f64 {
        let h = &self.cfg.hoist;
        (forward(&self.cfg, q).tip[2] - z).clamp(h.min + LIMIT_MARGIN, h.max - LIMIT_MARGIN)
    }

    /// The four joint commands for this observation.
    pub fn act(&mut self, obs: &[f32]) -> Vec<f32> {
        let (q, goal) = self.decode(obs);
        let stale = self
            .plan
            .as_ref()
            .is_none_or(|p| (0..3).any(|k| (p.goal[k] - goal[k]).abs() > 1e-4));
        if stale {
            self.plan = Some(self.plan(&q, goal));
        }
        let Some(mut plan) = self.plan.take() else {
            return vec![0.0; 4];
        };
        let hook_z = forward(&self.cfg, &q).hook[2];
        let set = (q[1] - plan.luff).abs() < 0.01 && (q[2] - plan.telescope).abs() < 0.02;
        if plan.stage == Stage::Lift && set && hook_z >= plan.safe_z - 0.05 {
            plan.stage = Stage::Slew;
        }
        if plan.stage == Stage::Slew && set && (q[0] - plan.azimuth).abs() < 0.005 {
            plan.stage = Stage::Descend;
        }
        let cmd = match plan.stage {
            Stage::Lift => {
                // Lowering the boom drops the hook faster than the hoist can lift it, so the
                // luff only comes down once the hook is high.
                let luff = if hook_z >= plan.safe_z - 0.3 {
                    plan.luff
                } else {
                    plan.luff.max(q[1])
                };
                vec![
                    self.drive(0, q[0], q[0]),
                    self.drive(1, q[1], luff),
                    self.drive(2, q[2], plan.telescope),
                    self.drive(3, q[3], self.rope_for(&q, plan.safe_z)),
                ]
            }
            Stage::Slew | Stage::Descend => {
                let z = if plan.stage == Stage::Slew {
                    plan.safe_z
                } else {
                    plan.goal[2]
                };
                vec![
                    self.drive(0, q[0], plan.azimuth),
                    self.drive(1, q[1], plan.luff),
                    self.drive(2, q[2], plan.telescope),
                    self.drive(3, q[3], self.rope_for(&q, z)),
                ]
            }
        };
        self.plan = Some(plan);
        cmd
    }
}
