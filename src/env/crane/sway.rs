//! Optional load sway (`sway = true`): the hook is a dynamic rapier3d body hanging from a
//! kinematic tip body on a rope joint whose length is q3, so slewing and luffing make it swing.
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
}

impl Sway {
    /// A hook at rest at `hook` under `tip`, on a rope of length `rope_m`.
    pub fn new(tip: &Point, hook: &Point, rope_m: f64, hook_radius: f64) -> Self {
        Self::with_velocity(tip, hook, [0.0; 3], rope_m, hook_radius as f32)
    }

    fn with_velocity(
        tip: &Point,
        hook: &Point,
        hook_velocity: Point,
        rope_m: f64,
        hook_radius: f32,
    ) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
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
        }
    }

    /// Moves the tip to `tip` over `dt_s` with rope length `rope_m`, and returns where the
    /// hook is then.
    pub fn advance(&mut self, tip: &Point, rope_m: f64, dt_s: f64) -> Point {
        if let Some(b) = self.world.bodies.get_mut(self.tip) {
            b.set_next_kinematic_translation(vec(tip));
        }
        if let Some(j) = self.world.impulse_joints.get_mut(self.rope, true) {
            j.data.set_limits(JointAxis::LinX, [0.0, rope_m as f32]);
        }
        self.world.integration_parameters.dt = dt_s as f32;
        self.world.step();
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

    fn tip(&self) -> Point {
        self.world
            .bodies
            .get(self.tip)
            .map_or([f64::NAN; 3], |b| point(b.translation()))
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
            &self.tip(),
            &self.hook(),
            self.hook_velocity(),
            self.rope_length(),
            self.hook_radius,
        )
    }
}
