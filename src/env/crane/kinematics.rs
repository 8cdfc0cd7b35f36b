//! The crane's joint-space actuators and forward kinematics (spec: "Kinematic chain").
//!
//! Each joint's velocity follows its command under the acceleration limit; the position is
//! integrated exactly over the step (piecewise constant acceleration), then clamped at the hard
//! limits.

use super::config::{CraneConfig, JointLimits};

/// Joint positions or velocities in chain order: slew q0 (rad), luff q1 (rad), telescope q2 (m),
/// hoist q3 (m).
pub type Joints = [f64; 4];

/// A point in the world frame (m, z up).
pub type Point = [f64; 3];

/// Where the chain is: luff pivot, boom tip and hook centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChainPose {
    pub pivot: Point,
    pub tip: Point,
    pub hook: Point,
}

/// Forward kinematics of the spec: `p_tip = (L cos q1 cos q0, L cos q1 sin q0, h0 + L sin q1)`
/// with `L = L0 + q2`, and the hook `q3` straight below the tip.
pub fn forward(cfg: &CraneConfig, q: &Joints) -> ChainPose {
    let boom = cfg.boom_base_length + q[2];
    let (s0, c0) = q[0].sin_cos();
    let (s1, c1) = q[1].sin_cos();
    let radius = boom * c1;
    let tip = [radius * c0, radius * s0, cfg.pivot_height + boom * s1];
    ChainPose {
        pivot: [0.0, 0.0, cfg.pivot_height],
        tip,
        hook: [tip[0], tip[1], tip[2] - q[3]],
    }
}

pub fn distance(a: &Point, b: &Point) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Displacement and velocity after `t` seconds of a joint moving at `v` whose velocity follows
/// `v_cmd` with |acceleration| ≤ `a_max`: constant acceleration until the command is reached,
/// then constant velocity.
pub fn follow(v: f64, v_cmd: f64, a_max: f64, t: f64) -> (f64, f64) {
    let dv = v_cmd - v;
    let a = a_max.copysign(dv);
    let t_reach = dv.abs() / a_max;
    if t >= t_reach {
        (
            v * t_reach + 0.5 * a * t_reach * t_reach + v_cmd * (t - t_reach),
            v_cmd,
        )
    } else {
        (v * t + 0.5 * a * t * t, v + a * t)
    }
}

/// One joint's motion over a control step, before and after the limit clamp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointMotion {
    pub q_old: f64,
    pub v_old: f64,
    pub v_cmd: f64,
    /// Position at the end of the step, clamped.
    pub q_new: f64,
    /// Velocity at the end of the step; zero after a clamp.
    pub v_new: f64,
    pub clamped: bool,
}

impl JointMotion {
    /// Advances one joint by `dt` under command `a ∈ [-1, 1]`.
    pub fn step(limits: &JointLimits, q: f64, v: f64, a: f64, dt: f64) -> Self {
        let v_cmd = a.clamp(-1.0, 1.0) * limits.max_speed;
        let (dx, v_end) = follow(v, v_cmd, limits.max_accel, dt);
        let q_free = q + dx;
        let q_new = q_free.clamp(limits.min, limits.max);
        let clamped = q_new != q_free;
        JointMotion {
            q_old: q,
            v_old: v,
            v_cmd,
            q_new,
            v_new: if clamped { 0.0 } else { v_end },
            clamped,
        }
    }

    /// Position `t` seconds into the step (clamped like the end point), for swept collision
    /// checks.
    pub fn at(&self, limits: &JointLimits, t: f64) -> f64 {
        (self.q_old + follow(self.v_old, self.v_cmd, limits.max_accel, t).0)
            .clamp(limits.min, limits.max)
    }

    /// A bound on |velocity| during the step: velocity moves monotonically from `v_old`
    /// towards `v_cmd`, so this bounds the distance covered in any part of the step.
    pub fn max_speed(&self) -> f64 {
        self.v_old.abs().max(self.v_cmd.abs())
    }
}

/// An upper bound (m) on how far any point of boom, rope or hook moves during `t` seconds when
/// the joints move at most `speed` (rad/s, m/s) and the boom is at most `boom_max` long: slew
/// moves a point at horizontal radius ≤ L by L·Δq0, luff by L·Δq1, telescope by Δq2 and hoist
/// by Δq3; their sum bounds the norm.
pub fn max_point_travel(speed: &Joints, boom_max: f64, t: f64) -> f64 {
    (boom_max * (speed[0] + speed[1]) + speed[2] + speed[3]) * t
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn close(a: &Point, b: &Point) -> bool {
        distance(a, b) < 1e-12
    }

    #[test]
    fn crane_forward_kinematics_hand_computed_poses() {
        let cfg = CraneConfig::default();
        // Boom horizontal along +x, retracted: tip at (2, 0, 0.9), hook 1 m below.
        let p = forward(&cfg, &[0.0, 0.0, 0.0, 1.0]);
        assert!(close(&p.tip, &[2.0, 0.0, 0.9]));
        assert!(close(&p.hook, &[2.0, 0.0, -0.1]));
        // Slewed to +y, luffed 30°, extended 1 m: L = 3, radius 3 cos 30° = 2.598, height
        // 0.9 + 1.5.
        let p = forward(&cfg, &[PI / 2.0, PI / 6.0, 1.0, 0.5]);
        let r = 3.0 * (3.0f64).sqrt() / 2.0;
        assert!(close(&p.tip, &[0.0, r, 2.4]), "{:?}", p.tip);
        assert!(close(&p.hook, &[0.0, r, 1.9]));
        // Slew -45°, luff 60°, fully extended: L = 4.5, radius 2.25.
        let p = forward(&cfg, &[-PI / 4.0, PI / 3.0, 2.5, 2.0]);
        let h = 2.25 / 2.0f64.sqrt();
        let z = 0.9 + 4.5 * (3.0f64).sqrt() / 2.0;
        assert!(close(&p.tip, &[h, -h, z]), "{:?}", p.tip);
        assert!(close(&p.hook, &[h, -h, z - 2.0]));
        assert_eq!(p.pivot, [0.0, 0.0, 0.9]);
    }

    #[test]
    fn crane_actuator_follows_command_under_acceleration_limit() {
        let cfg = CraneConfig::default();
        let slew = &cfg.slew;
        // From rest, full command: a_max·dt = 0.25 rad/s per step, so 0.25 then 0.5.
        let m = JointMotion::step(slew, 0.0, 0.0, 1.0, 0.05);
        assert!((m.v_new - 0.25).abs() < 1e-12);
        assert!((m.q_new - 0.5 * 5.0 * 0.05 * 0.05).abs() < 1e-12);
        let m2 = JointMotion::step(slew, m.q_new, m.v_new, 1.0, 0.05);
        assert!((m2.v_new - 0.5).abs() < 1e-12);
        // Reaches 0.5 exactly at the end of the second step: trapezoid 0.25→0.5 over 0.05 s.
        assert!((m2.q_new - m.q_new - 0.375 * 0.05).abs() < 1e-12);
        assert!(!m.clamped && !m2.clamped);
        // A small change is reached mid-step and held.
        let m3 = JointMotion::step(slew, 0.0, 0.5, 0.9, 0.05);
        assert!((m3.v_new - 0.45).abs() < 1e-12);
        let t_reach = 0.05 / 5.0;
        let x = 0.5 * t_reach - 0.5 * 5.0 * t_reach * t_reach + 0.45 * (0.05 - t_reach);
        assert!((m3.q_new - x).abs() < 1e-12);
        assert!((m3.at(slew, 0.05) - m3.q_new).abs() < 1e-12);
    }

    #[test]
    fn crane_clamp_at_hard_limit_zeroes_velocity() {
        let cfg = CraneConfig::default();
        let hoist = &cfg.hoist;
        let m = JointMotion::step(hoist, 5.49, 0.8, 1.0, 0.05);
        assert!(m.clamped);
        assert_eq!(m.q_new, 5.5);
        assert_eq!(m.v_new, 0.0);
        let m = JointMotion::step(hoist, 5.5, 0.0, 0.0, 0.05);
        assert!(!m.clamped, "resting at the limit with no push is not a hit");
    }
}
