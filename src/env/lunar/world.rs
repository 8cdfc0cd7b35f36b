//! The rapier2d scene: moon (ground edges) and the lander, stepped with Box2D's semantics where
//! rapier's differ (`docs/lunar-lander.md` lists where and what the port does about it).
//!
//! # The legs: a multibody (reduced-coordinate) articulation
//!
//! Box2D's lander is a 4.82 kg hull with two 0.071 kg legs on revolute joints (limits
//! [0.4, 0.9] and [-0.9, -0.4], motors at 0.3·i rad/s with at most 40 N·m). The motors hold a
//! landed lander (about 22 N·m per leg) but yield on hard impacts, so the legs fold and the
//! hull hits the ground: every zero-action free fall crashes.
//!
//! Here the hull is the root of a rapier multibody and each leg a link on a revolute
//! multibody joint with the same limits and a rigid velocity motor (target 0.3·i rad/s, max
//! 40 N·m). Why not the alternatives:
//! - Impulse joints (the same joint in maximal coordinates): PGS cannot carry the hull's
//!   load through the 0.071 kg leg. A landed leg's motor delivers only part of its torque
//!   and the leg keeps yielding, so every heuristic landing crashed, whatever the iteration
//!   count, substeps, warm-starting, extra leg mass or motor strength tried; enough
//!   iterations to hold the lander make it jitter and run far too slowly.
//! - Rigid legs (an earlier version of this port) land the heuristic but also most
//!   zero-action falls, which Box2D crashes.
//! - Multibody: the joint is exact, so a leg's contact impulse reaches the hull in one solve,
//!   and the motor saturates at 40 N·m and yields as Box2D's does.
//!
//! How close the result comes to Gymnasium, with the commands that measure it, is in
//! `docs/lunar-lander.md`.
//!
//! rapier multibody pitfalls met on the way:
//! - a link's `RigidBody` velocity is overwritten from the generalized velocities at the
//!   start of each step and not refreshed at its end, so velocities are read from the
//!   multibody's generalized velocities, and `apply_impulse` on the hull would be lost: the
//!   engines' one-step impulses are applied as forces `J / dt` for one step (the same
//!   velocity change under rapier's symplectic Euler);
//! - a new multibody joint starts at coordinate 0 whatever the bodies' poses (the legs
//!   straight down, outside their limits, kicked in at ~15 rad/s): the coordinates are set
//!   to the rest angle;
//! - rapier gives every angular coordinate, the hull's free rotation included, a default
//!   damping of 0.1 N·m·s/rad: zeroed.
//!
//! Not modelled: Box2D's first-step snap leaves the legs at ±0.54 rad, closing to ±0.4 over
//! ~24 steps (measured in Gymnasium); here they start at ±0.4, and the snap's extra turn of
//! the reset push is the calibrated `SNAP_TURN_GAIN`.

use rapier2d::prelude::*;

use super::consts::*;

/// A contact counts as touching (Box2D's `BeginContact`) when a manifold point lies within
/// this distance: Box2D's polygon-vs-edge collision makes points up to the sum of the two
/// shapes' skins (2 × b2_polygonRadius = 0.02 m). rapier also reports speculative points
/// further out; those must not count, or good landings end one step early as crashes.
pub(crate) const TOUCH_DISTANCE_M: f32 = 0.02;

/// Box2D's sleep rule (b2_linearSleepTolerance, b2_angularSleepTolerance, b2_timeToSleep).
const SLEEP_LINEAR_M_S: f32 = 0.01;
const SLEEP_ANGULAR_RAD_S: f32 = 2.0 / 180.0 * std::f32::consts::PI;
const TIME_TO_SLEEP_S: f32 = 0.5;

/// Joint angle (leg relative to hull) each leg starts at: its motor drives it into this
/// limit. Box2D builds the legs outside their joint and snaps them in on the first step;
/// here they start in place, with the hull shifted so the lander's centre of mass is where
/// the snap leaves it (a snap moves no mass centre).
const LEG_REST_ANGLE_RAD: [f32; 2] = [0.4, -0.4];
/// Joint limits, Gymnasium's `lowerAngle`/`upperAngle`.
const LEG_LIMITS_RAD: [[f32; 2]; 2] = [[0.4, 0.9], [-0.9, -0.4]];
/// Leg side, Gymnasium's `i`: `legs[0]` is i = -1.
const LEG_SIDE: [f32; 2] = [-1.0, 1.0];
/// Gymnasium's `motorSpeed = 0.3·i` and `maxMotorTorque = LEG_SPRING_TORQUE`.
const LEG_MOTOR_SPEED_RAD_S: f32 = 0.3;
const LEG_SPRING_TORQUE_NM: f32 = 40.0;
/// The velocity motor's damping factor (rapier's `set_motor_velocity`): large, so the motor
/// is rigid up to its torque limit like Box2D's.
const LEG_MOTOR_FACTOR: f32 = 1.0e6;

/// Collision groups: hull and legs collide with the moon only.
const MOON: Group = Group::GROUP_1;
const LANDER: Group = Group::GROUP_2;

/// Solver settings: one substep per 1/50 s step like Box2D; the multibody legs need ~20 PGS
/// iterations (10 leave every heuristic landing rocking until truncation).
const SOLVER_ITERATIONS: usize = 1;
const PGS_ITERATIONS: usize = 20;
const STABILIZATION_ITERATIONS: usize = 4;

pub(crate) struct LunarWorld {
    w: PhysicsWorld,
    /// The hull, root link of the lander multibody.
    lander: RigidBodyHandle,
    legs: [RigidBodyHandle; 2],
    /// Each leg's joint, for the generalized velocities.
    leg_joints: [MultibodyJointHandle; 2],
    hull_collider: ColliderHandle,
    leg_colliders: [ColliderHandle; 2],
    /// Time below the sleep thresholds (Box2D's island timer), s.
    sleep_time_s: f32,
}

/// Where Box2D starts the hull origin (before the snap).
pub(crate) fn hull_start() -> Vec2 {
    Vec2::new((W / 2.0) as f32, H as f32)
}

fn leg_anchor_on_leg(i: usize) -> Vec2 {
    Vec2::new(
        LEG_SIDE[i] * (LEG_AWAY_PX / SCALE) as f32,
        (LEG_DOWN_PX / SCALE) as f32,
    )
}

/// A leg's centre relative to the hull origin when its joint sits at `LEG_REST_ANGLE_RAD`
/// and the hull is upright.
fn leg_offset(i: usize) -> Vec2 {
    -Rot2::new(LEG_REST_ANGLE_RAD[i]).transform_vector(leg_anchor_on_leg(i))
}

/// The state Box2D reports for the hull body.
pub(crate) struct HullState {
    /// Body origin (not the centre of mass), m.
    pub position: Vec2,
    /// Velocity of the hull's own centre of mass, m/s.
    pub velocity: Vec2,
    pub angular_velocity_rad_s: f32,
    /// In (-π, π]; the caller unwraps it.
    pub wrapped_angle_rad: f32,
}

/// Linear (of the centre of mass) and angular velocity of one body.
#[derive(Clone, Copy)]
struct BodyVelocity {
    linear: Vec2,
    angular: f32,
}

impl LunarWorld {
    /// Builds the scene for one episode; `smooth_y` are the terrain heights at the 11 chunk
    /// x positions (m).
    pub fn new(gravity_m_s2: f32, smooth_y: &[f64; CHUNKS]) -> Self {
        let mut w = PhysicsWorld::new();
        w.gravity = Vec2::new(0.0, gravity_m_s2);
        let p = &mut w.integration_parameters;
        p.dt = DT_S;
        p.num_solver_iterations = SOLVER_ITERATIONS;
        p.num_internal_pgs_iterations = PGS_ITERATIONS;
        p.num_internal_stabilization_iterations = STABILIZATION_ITERATIONS;
        // rapier's default contact with a fixed body (60 Hz, damping ratio 10) is made for
        // 60 Hz games; at 50 Hz with the hull's load on the light legs it keeps a landed
        // lander rocking on its legs (measured: heuristic episodes 271 steps long against
        // Box2D's 207, the 5 cm set-down test asleep after 115 steps). 30 Hz, ratio 5 and
        // four stabilisation passes settle it like Box2D (207 steps).
        p.static_contact_softness = SpringCoefficients::new(30.0, 5.0);
        // Touching points are read up to TOUCH_DISTANCE_M, so the narrow phase must make
        // them that far out.
        p.normalized_prediction_distance = 2.0 * TOUCH_DISTANCE_M;
        // Recycled manifolds keep stale distances; the touching test needs fresh ones.
        p.contact_recycling = false;

        let moon = w.bodies.insert(RigidBodyBuilder::fixed());
        let moon_groups = InteractionGroups::new(MOON, LANDER, InteractionTestMode::And);
        let edge = |a: Vec2, b: Vec2, friction: f32| {
            ColliderBuilder::segment(a, b)
                .friction(friction)
                .friction_combine_rule(CoefficientCombineRule::GeometricMean)
                .restitution(0.0)
                .collision_groups(moon_groups)
        };
        // Box2D's default fixture friction (0.2) on the bottom edge.
        w.colliders.insert_with_parent(
            edge(Vec2::ZERO, Vec2::new(W as f32, 0.0), 0.2),
            moon,
            &mut w.bodies,
        );
        let chunk_x = |i: usize| (W / (CHUNKS - 1) as f64 * i as f64) as f32;
        for i in 0..CHUNKS - 1 {
            let a = Vec2::new(chunk_x(i), smooth_y[i] as f32);
            let b = Vec2::new(chunk_x(i + 1), smooth_y[i + 1] as f32);
            w.colliders
                .insert_with_parent(edge(a, b, 0.1), moon, &mut w.bodies);
        }

        let lander_groups = InteractionGroups::new(LANDER, MOON, InteractionTestMode::And);
        let hull_origin = hull_start() + snap_shift();
        let lander = w.bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(hull_origin)
                // Box2D's sleep rule is emulated in `step`; rapier's thresholds differ.
                .can_sleep(false),
        );
        let hull_collider = w.colliders.insert_with_parent(
            hull_shape()
                .density(5.0)
                .friction(0.1)
                .friction_combine_rule(CoefficientCombineRule::GeometricMean)
                .restitution(0.0)
                .collision_groups(lander_groups),
            lander,
            &mut w.bodies,
        );
        let mut legs = [lander; 2];
        let mut leg_colliders = [hull_collider; 2];
        let mut leg_joints = [MultibodyJointHandle::invalid(); 2];
        for i in 0..2 {
            legs[i] = w.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::new(
                        hull_origin + leg_offset(i),
                        LEG_REST_ANGLE_RAD[i],
                    ))
                    .can_sleep(false),
            );
            leg_colliders[i] = w.colliders.insert_with_parent(
                leg_shape()
                    .density(1.0)
                    .friction(0.2)
                    .friction_combine_rule(CoefficientCombineRule::GeometricMean)
                    .restitution(0.0)
                    .collision_groups(lander_groups),
                legs[i],
                &mut w.bodies,
            );
            let joint = RevoluteJointBuilder::new()
                .local_anchor1(Vec2::ZERO)
                .local_anchor2(leg_anchor_on_leg(i))
                .limits(LEG_LIMITS_RAD[i])
                .motor_model(MotorModel::ForceBased)
                .motor_velocity(LEG_MOTOR_SPEED_RAD_S * LEG_SIDE[i], LEG_MOTOR_FACTOR)
                .motor_max_force(LEG_SPRING_TORQUE_NM)
                .contacts_enabled(false);
            leg_joints[i] = match w.multibody_joints.insert(lander, legs[i], joint, true) {
                Some(h) => h,
                None => unreachable!("two legs on a fresh hull form no loop"),
            };
        }
        // rapier adds a stabilising damping of 0.1 N·m·s/rad to every angular coordinate,
        // the hull's free rotation included; Box2D has none.
        if let Some((mb, _)) = w.multibody_joints.get_mut(leg_joints[0]) {
            mb.damping_mut().fill(0.0);
        }
        // A new multibody joint starts at coordinate 0 (legs straight down, outside the
        // limits, which then kick them in at ~15 rad/s); start them at the rest angle.
        for (i, &h) in leg_joints.iter().enumerate() {
            if let Some((mb, link)) = w.multibody_joints.get_mut(h) {
                if let Some(l) = mb.link_mut(link) {
                    l.joint.apply_displacement(&[LEG_REST_ANGLE_RAD[i]]);
                }
                mb.forward_kinematics(&w.bodies, true);
                mb.update_rigid_bodies(&mut w.bodies, true);
            }
        }
        LunarWorld {
            w,
            lander,
            legs,
            leg_joints,
            hull_collider,
            leg_colliders,
            sleep_time_s: 0.0,
        }
    }

    fn body(&self) -> &RigidBody {
        &self.w.bodies[self.lander]
    }

    /// The joint angles (leg relative to hull), rad.
    #[cfg(test)]
    fn leg_angles(&self) -> [f32; 2] {
        let hull = self.body().rotation();
        std::array::from_fn(|i| {
            let leg = self.w.bodies[self.legs[i]].rotation();
            (hull.inverse() * *leg).angle()
        })
    }

    /// Current velocities of hull, leg 0 and leg 1, from the multibody's generalized
    /// velocities (the links' `RigidBody` velocities lag one step).
    fn velocities(&self) -> [BodyVelocity; 3] {
        let Some((mb, _)) = self.w.multibody_joints.get(self.leg_joints[0]) else {
            unreachable!("the legs' joints live as long as the world")
        };
        let q = mb.generalized_velocity();
        // The root is a free joint: its coordinates are the hull's centre-of-mass velocity.
        let hull = BodyVelocity {
            linear: Vec2::new(q[0], q[1]),
            angular: q[2],
        };
        let hull_com = self.body().center_of_mass();
        let anchor = self.body().translation();
        let v_anchor = hull.linear + hull.angular * (anchor - hull_com).perp();
        let leg = |i: usize| {
            let rate = match self.w.multibody_joints.get(self.leg_joints[i]) {
                Some((mb, link)) => mb
                    .link(link)
                    .map_or(0.0, |l| mb.generalized_velocity()[l.assembly_id()]),
                None => 0.0,
            };
            let angular = hull.angular + rate;
            let com = self.w.bodies[self.legs[i]].center_of_mass();
            BodyVelocity {
                linear: v_anchor + angular * (com - anchor).perp(),
                angular,
            }
        };
        [hull, leg(0), leg(1)]
    }

    pub fn hull_state(&self) -> HullState {
        let b = self.body();
        let [hull, ..] = self.velocities();
        HullState {
            position: b.translation(),
            velocity: hull.linear,
            angular_velocity_rad_s: hull.angular,
            wrapped_angle_rad: b.rotation().angle(),
        }
    }

    /// Origin (m) and angle (rad, in (-π, π]) of the hull, leg 0 and leg 1: what is drawn.
    pub fn body_poses(&self) -> [(Vec2, f32); 3] {
        let pose = |h: RigidBodyHandle| {
            let b = &self.w.bodies[h];
            (b.translation(), b.rotation().angle())
        };
        [pose(self.lander), pose(self.legs[0]), pose(self.legs[1])]
    }

    /// Masses (kg) of the hull and of one leg, and the hull's centre of mass in its frame.
    pub fn part_masses(&self) -> (f32, f32, Vec2) {
        let hull = self.w.colliders[self.hull_collider].mass_properties();
        let leg = self.w.colliders[self.leg_colliders[0]].mass_properties();
        (hull.mass(), leg.mass(), hull.local_com)
    }

    /// A linear impulse (N·s) on the hull at a world point, as Box2D's `ApplyLinearImpulse`:
    /// given to the multibody as the force `J / dt` for the next step.
    pub fn hull_impulse_at(&mut self, impulse: Vec2, point: Vec2) {
        self.w.bodies[self.lander].add_force_at_point(impulse / DT_S, point, true);
    }

    /// A force on the hull's centre of mass for one step (Box2D's `ApplyForceToCenter`).
    pub fn hull_force_for_one_step(&mut self, force: Vec2) {
        self.w.bodies[self.lander].add_force(force, true);
    }

    /// Reset's random push: a force on the hull's centre for the first step. Box2D applies
    /// it while snapping the legs into their joints, which turns the lander more than the
    /// same force on the assembled lander does; the push is therefore applied
    /// `SNAP_TURN_GAIN` times as far from the lander's centre of mass as the hull's centre,
    /// which keeps its linear effect exact (calibrated on Gymnasium's recorded episodes).
    pub fn initial_push(&mut self, force: Vec2) {
        let hull_com = self.body().center_of_mass();
        let total: f32 = std::iter::once(self.lander)
            .chain(self.legs)
            .map(|h| self.w.bodies[h].mass())
            .sum();
        let com = std::iter::once(self.lander)
            .chain(self.legs)
            .map(|h| self.w.bodies[h].center_of_mass() * self.w.bodies[h].mass())
            .sum::<Vec2>()
            / total;
        let at = com + SNAP_TURN_GAIN * (hull_com - com);
        self.w.bodies[self.lander].add_force_at_point(force, at, true);
    }

    /// A torque on the hull for one step.
    pub fn hull_torque_for_one_step(&mut self, torque: f32) {
        self.w.bodies[self.lander].add_torque(torque, true);
    }

    /// One 1/50 s step (the one-step forces then cleared), then Box2D's sleep bookkeeping:
    /// the island sleeps once every body (hull, both legs) has stayed under the thresholds
    /// for 0.5 s.
    pub fn step(&mut self) {
        self.w.step();
        let hull = &mut self.w.bodies[self.lander];
        hull.reset_forces(false);
        hull.reset_torques(false);
        let lin = SLEEP_LINEAR_M_S * SLEEP_LINEAR_M_S;
        let ang = SLEEP_ANGULAR_RAD_S * SLEEP_ANGULAR_RAD_S;
        let still = self
            .velocities()
            .iter()
            .all(|v| v.linear.length_squared() <= lin && v.angular * v.angular <= ang);
        self.sleep_time_s = if still { self.sleep_time_s + DT_S } else { 0.0 };
    }

    /// Box2D would have put the lander's island to sleep.
    pub fn asleep(&self) -> bool {
        self.sleep_time_s >= TIME_TO_SLEEP_S
    }

    /// Whether the hull touches the moon (contacts as of the start of the last step, like
    /// Box2D's, which collides before it solves).
    pub fn hull_touching(&self) -> bool {
        self.touching(self.hull_collider)
    }

    pub fn leg_touching(&self, i: usize) -> bool {
        self.touching(self.leg_colliders[i])
    }

    fn touching(&self, c: ColliderHandle) -> bool {
        self.w.narrow_phase.contact_pairs_with(c).any(|pair| {
            pair.manifolds()
                .iter()
                .any(|m| m.points.iter().any(|p| p.dist <= TOUCH_DISTANCE_M))
        })
    }
}

/// See [`LunarWorld::initial_push`].
const SNAP_TURN_GAIN: f32 = 1.8444;

fn hull_shape() -> ColliderBuilder {
    let poly: Vec<Vec2> = LANDER_POLY_PX
        .iter()
        .map(|&(x, y)| Vec2::new((x / SCALE) as f32, (y / SCALE) as f32))
        .collect();
    match ColliderBuilder::convex_polyline(poly) {
        Some(b) => b,
        None => unreachable!("the lander polygon is a convex constant"),
    }
}

fn leg_shape() -> ColliderBuilder {
    ColliderBuilder::cuboid((LEG_W_PX / SCALE) as f32, (LEG_H_PX / SCALE) as f32)
}

/// How far Box2D's first-step snap moves the hull origin: the legs start at
/// `(x - i·LEG_AWAY, y)` and end at the rest pose, and the lander's centre of mass does not
/// move. Only y is non-zero (the legs are mirror images).
fn snap_shift() -> Vec2 {
    let leg_mass = (4.0 * LEG_W_PX * LEG_H_PX / (SCALE * SCALE)) as f32;
    let hull_mass = hull_area_m2() as f32 * 5.0;
    let moment: Vec2 = LEG_SIDE
        .iter()
        .enumerate()
        .map(|(i, side)| {
            let box2d_start = Vec2::new(-side * (LEG_AWAY_PX / SCALE) as f32, 0.0);
            leg_mass * (box2d_start - leg_offset(i))
        })
        .sum();
    moment / (hull_mass + 2.0 * leg_mass)
}

/// The hull polygon's area (shoelace), m².
pub(crate) fn hull_area_m2() -> f64 {
    let n = LANDER_POLY_PX.len();
    let twice: f64 = (0..n)
        .map(|k| {
            let (x0, y0) = LANDER_POLY_PX[k];
            let (x1, y1) = LANDER_POLY_PX[(k + 1) % n];
            x0 * y1 - x1 * y0
        })
        .sum();
    twice.abs() / 2.0 / (SCALE * SCALE)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat() -> [f64; CHUNKS] {
        [HELIPAD_Y; CHUNKS]
    }

    #[test]
    fn lunar_masses_and_centre_of_mass_match_box2d() {
        let w = LunarWorld::new(-10.0, &flat());
        let (hull, leg, com) = w.part_masses();
        assert!((hull - 4.8167).abs() < 1e-3, "hull mass {hull}");
        assert!((leg - 0.0711).abs() < 1e-3, "leg mass {leg}");
        assert!(
            com.x.abs() < 1e-5 && (com.y - 0.1013).abs() < 1e-3,
            "hull com {com:?}"
        );
        assert!((hull_area_m2() * 5.0 - 4.8167).abs() < 1e-3);
    }

    #[test]
    fn lunar_lander_set_down_gently_comes_to_rest_on_its_legs() {
        let mut w = LunarWorld::new(-10.0, &flat());
        // The legs' lowest corners sit 0.565 m below the hull origin: drop from 5 cm.
        let b = &mut w.w.bodies[w.lander];
        b.set_translation(Vec2::new(10.0, HELIPAD_Y as f32 + 0.615), true);
        let mut slept_at = None;
        for k in 0..200 {
            w.step();
            assert!(!w.hull_touching(), "hull touched at step {k}");
            if w.asleep() && slept_at.is_none() {
                slept_at = Some(k);
            }
        }
        assert!(w.leg_touching(0) && w.leg_touching(1));
        // The motors (22 N·m of load against 40) hold the legs at their limits.
        let [a0, a1] = w.leg_angles();
        assert!(
            (0.39..0.45).contains(&a0) && (-0.45..-0.39).contains(&a1),
            "{a0} {a1}"
        );
        // Box2D needs 0.5 s of stillness (25 steps) after the drop settles.
        let k = slept_at.expect("the lander never fell asleep");
        assert!((25..60).contains(&k), "asleep after {k} steps");
    }

    #[test]
    fn lunar_hard_landing_folds_the_legs_and_the_hull_hits() {
        // A 3 m drop (7.7 m/s at touchdown, like a short zero-action fall): the motors
        // yield, the legs fold (measured: to ±0.575 rad when the hull first touches) and the
        // hull hits the pad. Rigid legs at ±0.4 would have held it.
        let mut w = LunarWorld::new(-10.0, &flat());
        let b = &mut w.w.bodies[w.lander];
        b.set_translation(Vec2::new(10.0, HELIPAD_Y as f32 + 3.6), true);
        let mut widest = [0.0f32; 2];
        let mut hit = false;
        for _ in 0..100 {
            w.step();
            let a = w.leg_angles();
            widest = [widest[0].max(a[0]), widest[1].min(a[1])];
            if w.hull_touching() {
                hit = true;
                break;
            }
        }
        assert!(hit, "the hull never touched; legs reached {widest:?}");
        assert!(
            widest[0] > 0.5 && widest[1] < -0.5,
            "legs reached {widest:?}"
        );
        assert!(
            widest[0] <= 0.92 && widest[1] >= -0.92,
            "past the limits: {widest:?}"
        );
    }
}
