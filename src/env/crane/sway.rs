//! Optional load sway (`sway = true`): the hook is a dynamic rapier3d body hanging from a
//! kinematic tip body on a rope joint whose length is q3, so slewing and luffing make it swing.
//!
//! The hook's speed relative to the tip is held to [`max_relative_speed`], so that the collision
//! checks a step needs stay bounded (see `Crane::new`).
//!
//! Only the hook's motion is simulated here. Collisions are still found by
//! [`super::World`]'s exact queries (now with a slanted rope), since any contact ends the
//! episode and no contact response is ever needed.

use rapier3d::parry::mass_properties::MassProperties;
use rapier3d::prelude::{
    ImpulseJointHandle, JointAxis, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle,
    RopeJointBuilder, Vector,
};

use super::kinematics::Point;

/// Gravity (m/s²), down.
pub const GRAVITY: f64 = 9.81;

/// The fastest the hook may move relative to the tip (m/s) on ropes up to `rope_max_m`: the
/// speed at the bottom of a swing that started level with the tip, √(2 g q3_max) (10.4 m/s for
/// the default 5.5 m). A swing the crane pumps beyond it is held to it; the collision checks
/// per step are sized for it.
pub fn max_relative_speed(rope_max_m: f64) -> f64 {
    (2.0 * GRAVITY * rope_max_m).sqrt()
}

fn sub(a: &Point, b: &Point) -> Point {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The load's mass (kg); with no other forces than gravity and the rope the swing does not
/// depend on it, but the solver needs one.
const HOOK_MASS_KG: f32 = 1.0;

fn vec(p: &Point) -> Vector {
    Vector::new(p[0] as f32, p[1] as f32, p[2] as f32)
}

fn point(v: Vector) -> Point {
    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
}

/// The swinging hook.
pub struct Sway {
    world: PhysicsWorld,
    tip: RigidBodyHandle,
    hook: RigidBodyHandle,
    rope: ImpulseJointHandle,
    hook_radius: f32,
    /// Where the tip was put last (the kinematic body holds it rounded to f32).
    tip_at: Point,
    /// [`max_relative_speed`] for this crane (m/s).
    max_speed: f64,
}

impl Sway {
    /// A hook at rest at `hook` under `tip`, on a rope of length `rope_m`, never faster than
    /// `max_speed` relative to the tip.
    pub fn new(tip: &Point, hook: &Point, rope_m: f64, hook_radius: f64, max_speed: f64) -> Self {
        Self::with_velocity(tip, hook, [0.0; 3], rope_m, hook_radius as f32, max_speed)
    }

    /// The same with the hook moving at `hook_velocity` (m/s).
    pub(super) fn with_velocity(
        tip: &Point,
        hook: &Point,
        hook_velocity: Point,
        rope_m: f64,
        hook_radius: f32,
        max_speed: f64,
    ) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -GRAVITY as f32);
        let tip_h =
            world.insert_body(RigidBodyBuilder::kinematic_position_based().translation(vec(tip)));
        let hook_h = world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(vec(hook))
                .linvel(vec(&hook_velocity))
                .additional_mass_properties(MassProperties::from_ball(
                    HOOK_MASS_KG / (4.0 / 3.0 * std::f32::consts::PI * hook_radius.powi(3)),
                    hook_radius,
                ))
                // A swinging load must keep swinging between control steps.
                .can_sleep(false),
        );
        let rope = world.insert_impulse_joint(tip_h, hook_h, RopeJointBuilder::new(rope_m as f32));
        Sway {
            world,
            tip: tip_h,
            hook: hook_h,
            rope,
            hook_radius,
            tip_at: *tip,
            max_speed,
        }
    }

    /// Moves the tip to `tip` over `dt_s` with rope length `rope_m`, and returns where the
    /// hook is then. If its offset from the tip moved faster than the speed limit, it is moved
    /// back along that motion to the limit, and its velocity with it.
    pub fn advance(&mut self, tip: &Point, rope_m: f64, dt_s: f64) -> Point {
        let before = sub(&self.hook(), &self.tip_at);
        if let Some(b) = self.world.bodies.get_mut(self.tip) {
            b.set_next_kinematic_translation(vec(tip));
        }
        if let Some(j) = self.world.impulse_joints.get_mut(self.rope, true) {
            j.data.set_limits(JointAxis::LinX, [0.0, rope_m as f32]);
        }
        self.world.integration_parameters.dt = dt_s as f32;
        self.world.step();
        let d = sub(&sub(&self.hook(), tip), &before);
        let moved = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let limit = self.max_speed * dt_s;
        if moved > limit {
            let s = limit / moved;
            let hook: Point = std::array::from_fn(|i| tip[i] + before[i] + d[i] * s);
            let velocity: Point =
                std::array::from_fn(|i| (tip[i] - self.tip_at[i] + d[i] * s) / dt_s);
            if let Some(b) = self.world.bodies.get_mut(self.hook) {
                b.set_translation(vec(&hook), true);
                b.set_linvel(vec(&velocity), true);
            }
        }
        self.tip_at = *tip;
        self.hook()
    }

    pub fn hook(&self) -> Point {
        self.world
            .bodies
            .get(self.hook)
            .map_or([f64::NAN; 3], |b| point(b.translation()))
    }

    pub fn hook_velocity(&self) -> Point {
        self.world
            .bodies
            .get(self.hook)
            .map_or([f64::NAN; 3], |b| point(b.linvel()))
    }

    fn rope_length(&self) -> f64 {
        self.world
            .impulse_joints
            .get(self.rope)
            .and_then(|j| j.data.limits(JointAxis::LinX))
            .map_or(0.0, |l| f64::from(l.max))
    }
}

/// rapier's world is not `Clone`; a clone restarts it from the same hook state (solver warm
/// starts are lost, so a clone's future may differ from the original's in the last bits).
impl Clone for Sway {
    fn clone(&self) -> Self {
        Self::with_velocity(
            &self.tip_at,
            &self.hook(),
            self.hook_velocity(),
            self.rope_length(),
            self.hook_radius,
            self.max_speed,
        )
    }
}
