//! Every number of the crane spec (`docs/crane.md`) that a TOML `[env]` table may
//! override, with the spec's values as defaults. Angles are radians, lengths metres, times
//! seconds.

use std::f64::consts::PI;

use serde::Deserialize;

use crate::env::EnvError;

/// One joint's hard limits and actuator bounds (rad and rad/s for revolute joints, m and m/s
/// for prismatic ones). A TOML table for a joint may give only some of the numbers: the config
/// loader writes it over that joint's defaults (serde alone cannot, they differ per joint).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct JointLimits {
    pub min: f64,
    pub max: f64,
    pub max_speed: f64,
    pub max_accel: f64,
}

impl JointLimits {
    pub fn range(&self) -> f64 {
        self.max - self.min
    }
}

/// The pen around the drop zone: four walls whose inner faces bound `x ∈ [x_min, x_max]`,
/// `y ∈ [y_min, y_max]`.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct PenConfig {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
    pub wall_thickness: f64,
    pub wall_height: f64,
}

impl Default for PenConfig {
    fn default() -> Self {
        PenConfig {
            x_min: -0.8,
            x_max: 0.8,
            y_min: 2.2,
            y_max: 3.8,
            wall_thickness: 0.1,
            wall_height: 1.0,
        }
    }
}

/// The wall between start zone and pen, radial along `azimuth` from `radius_min` to
/// `radius_max`.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct DividerConfig {
    pub enabled: bool,
    pub azimuth: f64,
    pub radius_min: f64,
    pub radius_max: f64,
    pub thickness: f64,
    pub height: f64,
}

impl Default for DividerConfig {
    fn default() -> Self {
        DividerConfig {
            enabled: true,
            azimuth: PI / 4.0,
            radius_min: 1.8,
            radius_max: 4.8,
            thickness: 0.1,
            height: 1.5,
        }
    }
}

/// An extra box obstacle (`[[env.obstacles]]`), rotated by `yaw` about the vertical.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    pub centre: [f64; 3],
    pub half_extents: [f64; 3],
    #[serde(default)]
    pub yaw: f64,
}

/// Where the hook starts: azimuth, horizontal radius and height of the hook centre.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartZone {
    pub azimuth_min: f64,
    pub azimuth_max: f64,
    pub radius_min: f64,
    pub radius_max: f64,
    pub z_min: f64,
    pub z_max: f64,
}

impl Default for StartZone {
    fn default() -> Self {
        StartZone {
            azimuth_min: -PI / 2.0,
            azimuth_max: 0.0,
            radius_min: 2.2,
            radius_max: 4.0,
            z_min: 0.3,
            z_max: 2.5,
        }
    }
}

/// The box the goal is drawn from (uniformly).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalBox {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
    pub z_min: f64,
    pub z_max: f64,
}

impl Default for GoalBox {
    fn default() -> Self {
        GoalBox {
            x_min: -0.5,
            x_max: 0.5,
            y_min: 2.5,
            y_max: 3.5,
            z_min: 0.25,
            z_max: 0.7,
        }
    }
}

/// The largest reward coefficient a config may set, in magnitude.
const MAX_REWARD_COEFFICIENT: f64 = 1e6;

/// Table 4 of the paper: `r = c3 (d_{t-1} - d_t) + r_b + r_p + r_l`.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// Progress reward per metre of hook-to-goal distance gained.
    pub c3: f64,
    /// Success bonus when the distance falls to `success_distance`.
    pub c4: f64,
    /// Collision penalty (the episode terminates).
    pub c5: f64,
    /// Penalty per step in which any joint is clamped at a hard limit.
    pub c6: f64,
    /// Hook-to-goal distance (m) that counts as reaching the goal.
    pub success_distance: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            c3: 10.0,
            c4: 100.0,
            // -200 was better for crane-gaussian on development seeds, no better on held-out
            // ones, and worse for the Kumaraswamy and the Beta (docs/crane-learning.md).
            c5: -100.0,
            c6: -1.0,
            success_distance: 0.1,
        }
    }
}

/// The whole crane environment's settings; `Default` is the spec.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct CraneConfig {
    /// Control period (s).
    pub dt_s: f64,
    /// Episode length limit (truncation).
    pub max_steps: u32,
    /// Append the 4 joint velocities (by their max speeds) to the observation.
    pub include_velocities: bool,
    /// Append the hook position (by the goal's bounds) to the observation.
    pub include_hook: bool,
    /// Hook as a dynamic rapier body on a rope joint of length q3, so it swings.
    pub sway: bool,
    /// q0: turret about z. Default ±170°, 0.5 rad/s, 5 rad/s².
    pub slew: JointLimits,
    /// q1: boom elevation above horizontal. Default [0°, 78°], 0.25 rad/s, 2.5 rad/s².
    pub luff: JointLimits,
    /// q2: boom extension. Default [0, 2.5] m, 0.5 m/s, 5 m/s².
    pub telescope: JointLimits,
    /// q3: rope length, tip to hook centre. Default [0.2, 5.5] m, 0.8 m/s, 8 m/s².
    pub hoist: JointLimits,
    /// Height of the luff pivot on the slew axis (h0).
    pub pivot_height: f64,
    /// Boom length at zero extension (L0).
    pub boom_base_length: f64,
    pub turret_radius: f64,
    pub turret_height: f64,
    pub boom_radius: f64,
    pub rope_radius: f64,
    pub hook_radius: f64,
    pub pen: PenConfig,
    pub divider: DividerConfig,
    pub obstacles: Vec<ObstacleConfig>,
    pub start: StartZone,
    pub goal: GoalBox,
    pub reward: RewardConfig,
}

impl Default for CraneConfig {
    fn default() -> Self {
        let deg = PI / 180.0;
        CraneConfig {
            dt_s: 0.05,
            max_steps: 2048,
            include_velocities: false,
            include_hook: false,
            sway: false,
            slew: JointLimits {
                min: -170.0 * deg,
                max: 170.0 * deg,
                max_speed: 0.5,
                max_accel: 5.0,
            },
            luff: JointLimits {
                min: 0.0,
                max: 78.0 * deg,
                max_speed: 0.25,
                max_accel: 2.5,
            },
            telescope: JointLimits {
                min: 0.0,
                max: 2.5,
                max_speed: 0.5,
                max_accel: 5.0,
            },
            hoist: JointLimits {
                min: 0.2,
                max: 5.5,
                max_speed: 0.8,
                max_accel: 8.0,
            },
            pivot_height: 0.9,
            boom_base_length: 2.0,
            turret_radius: 0.5,
            turret_height: 0.9,
            boom_radius: 0.08,
            rope_radius: 0.01,
            hook_radius: 0.1,
            pen: PenConfig::default(),
            divider: DividerConfig::default(),
            obstacles: Vec::new(),
            start: StartZone::default(),
            goal: GoalBox::default(),
            reward: RewardConfig::default(),
        }
    }
}

/// Half-width of the observation box for x and y, and its height for z (m): the spec maps
/// x, y by [-5, 5] and z by [0, 5].
pub const OBS_XY_HALF_WIDTH: f64 = 5.0;
pub const OBS_Z_HEIGHT: f64 = 5.0;

fn bad(msg: String) -> EnvError {
    EnvError::Config(format!("crane: {msg}"))
}

fn finite(name: &str, x: f64) -> Result<(), EnvError> {
    if x.is_finite() {
        Ok(())
    } else {
        Err(bad(format!("{name} = {x} is not a finite number")))
    }
}

fn positive(name: &str, x: f64) -> Result<(), EnvError> {
    finite(name, x)?;
    if x > 0.0 {
        Ok(())
    } else {
        Err(bad(format!("{name} = {x} must be positive")))
    }
}

fn interval(name: &str, lo: f64, hi: f64) -> Result<(), EnvError> {
    finite(&format!("{name} min"), lo)?;
    finite(&format!("{name} max"), hi)?;
    if lo < hi {
        Ok(())
    } else {
        Err(bad(format!("{name}: min {lo} must be below max {hi}")))
    }
}

impl CraneConfig {
    /// The joints in chain order q0..q3.
    pub fn joints(&self) -> [&JointLimits; 4] {
        [&self.slew, &self.luff, &self.telescope, &self.hoist]
    }

    /// Observation length: 7, plus 4 with velocities, plus 3 with the hook position.
    pub fn obs_dim(&self) -> usize {
        7 + if self.include_velocities { 4 } else { 0 } + if self.include_hook { 3 } else { 0 }
    }

    /// Refuses settings the simulator cannot honour, naming the field.
    pub fn validate(&self) -> Result<(), EnvError> {
        positive("dt_s", self.dt_s)?;
        if self.max_steps == 0 {
            return Err(bad("max_steps must be at least 1".into()));
        }
        self.validate_joints()?;
        self.validate_geometry()?;
        self.validate_rewards()?;
        self.validate_zones()
    }

    /// Each joint's range, speed and acceleration, and the ranges the kinematics assume.
    fn validate_joints(&self) -> Result<(), EnvError> {
        for (name, j) in ["slew", "luff", "telescope", "hoist"]
            .iter()
            .zip(self.joints())
        {
            interval(name, j.min, j.max)?;
            positive(&format!("{name}.max_speed"), j.max_speed)?;
            positive(&format!("{name}.max_accel"), j.max_accel)?;
        }
        if self.slew.min < -PI || self.slew.max > PI {
            return Err(bad("slew limits must lie within [-pi, pi]".into()));
        }
        // Start sampling and the observation of the tip assume the boom never points below the
        // horizontal nor past the vertical.
        if self.luff.min < 0.0 || self.luff.max >= PI / 2.0 {
            return Err(bad("luff limits must lie within [0, pi/2)".into()));
        }
        if self.telescope.min < 0.0 {
            return Err(bad("telescope.min must be at least 0".into()));
        }
        if self.hoist.min <= 0.0 {
            return Err(bad("hoist.min must be positive".into()));
        }
        Ok(())
    }

    /// The crane's and the scene's dimensions: pen, divider.
    fn validate_geometry(&self) -> Result<(), EnvError> {
        for (name, x) in [
            ("pivot_height", self.pivot_height),
            ("boom_base_length", self.boom_base_length),
            ("turret_radius", self.turret_radius),
            ("turret_height", self.turret_height),
            ("boom_radius", self.boom_radius),
            ("rope_radius", self.rope_radius),
            ("hook_radius", self.hook_radius),
            ("pen.wall_thickness", self.pen.wall_thickness),
            ("pen.wall_height", self.pen.wall_height),
            ("divider.thickness", self.divider.thickness),
            ("divider.height", self.divider.height),
            ("reward.success_distance", self.reward.success_distance),
        ] {
            positive(name, x)?;
        }
        if self.pivot_height < self.turret_height {
            return Err(bad(format!(
                "pivot_height {} is below turret_height {}: the luff pivot must sit at or above the turret's top",
                self.pivot_height, self.turret_height
            )));
        }
        interval("pen x", self.pen.x_min, self.pen.x_max)?;
        interval("pen y", self.pen.y_min, self.pen.y_max)?;
        finite("divider.azimuth", self.divider.azimuth)?;
        interval(
            "divider radius",
            self.divider.radius_min,
            self.divider.radius_max,
        )?;
        Ok(())
    }

    /// The reward coefficients: finite and within what f32 rewards hold.
    fn validate_rewards(&self) -> Result<(), EnvError> {
        for (name, c) in [
            ("reward.c3", self.reward.c3),
            ("reward.c4", self.reward.c4),
            ("reward.c5", self.reward.c5),
            ("reward.c6", self.reward.c6),
        ] {
            finite(name, c)?;
            // Rewards are stored and scaled as f32: a coefficient near f32's range overflows
            // the returns into infinities that stop training at its first update.
            if c.abs() > MAX_REWARD_COEFFICIENT {
                return Err(bad(format!(
                    "{name} = {c} is beyond ±{MAX_REWARD_COEFFICIENT:e} (rewards are f32; the paper's are 10 to 100)"
                )));
            }
        }
        Ok(())
    }

    /// The obstacles, and the start and goal zones.
    fn validate_zones(&self) -> Result<(), EnvError> {
        for (i, o) in self.obstacles.iter().enumerate() {
            for k in 0..3 {
                finite(&format!("obstacles[{i}].centre"), o.centre[k])?;
                positive(&format!("obstacles[{i}].half_extents"), o.half_extents[k])?;
            }
            finite(&format!("obstacles[{i}].yaw"), o.yaw)?;
        }
        let s = &self.start;
        interval("start azimuth", s.azimuth_min, s.azimuth_max)?;
        interval("start radius", s.radius_min, s.radius_max)?;
        interval("start z", s.z_min, s.z_max)?;
        if s.azimuth_min < self.slew.min || s.azimuth_max > self.slew.max {
            return Err(bad(
                "start azimuth range must lie inside the slew limits".into()
            ));
        }
        if s.radius_min <= 0.0 {
            return Err(bad("start.radius_min must be positive".into()));
        }
        let g = &self.goal;
        interval("goal x", g.x_min, g.x_max)?;
        interval("goal y", g.y_min, g.y_max)?;
        interval("goal z", g.z_min, g.z_max)?;
        let h = OBS_XY_HALF_WIDTH;
        if g.x_min < -h || g.x_max > h || g.y_min < -h || g.y_max > h {
            return Err(bad(format!("goal x and y must lie within [-{h}, {h}]")));
        }
        if g.z_min < 0.0 || g.z_max > OBS_Z_HEIGHT {
            return Err(bad(format!("goal z must lie within [0, {OBS_Z_HEIGHT}]")));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crane_config_defaults_validate_and_toml_overrides() {
        CraneConfig::default().validate().unwrap();
        let cfg: CraneConfig = toml::from_str(
            "max_steps = 100\n[reward]\nc3 = 5.0\n[[obstacles]]\ncentre = [1.0, 1.0, 0.5]\nhalf_extents = [0.1, 0.1, 0.5]\n",
        )
        .unwrap();
        assert_eq!(cfg.max_steps, 100);
        assert_eq!(cfg.reward.c3, 5.0);
        assert_eq!(cfg.reward.c4, 100.0);
        assert_eq!(cfg.obstacles.len(), 1);
        cfg.validate().unwrap();
        assert!(toml::from_str::<CraneConfig>("max_stepz = 1").is_err());
        let mut bad_cfg = CraneConfig::default();
        bad_cfg.luff.max = f64::NAN;
        assert!(bad_cfg.validate().is_err());
        bad_cfg = CraneConfig::default();
        bad_cfg.hoist.max_speed = 0.0;
        assert!(bad_cfg.validate().is_err());
        // Reward coefficients: up to ±1e6, not near f32's range.
        bad_cfg = CraneConfig::default();
        bad_cfg.reward.c5 = -1e6;
        bad_cfg.validate().unwrap();
        bad_cfg.reward.c3 = 1e308;
        let e = bad_cfg.validate().unwrap_err().to_string();
        assert!(e.contains("reward.c3") && e.contains("1e6"), "{e}");
    }
}
