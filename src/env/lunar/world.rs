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

/// The solver and contact settings of the rapier scene: what Box2D does not define and the
/// port chooses. `Default` is the port's; other values exist for the calibration example
/// (`tools/fit_lunar_contact.rs`), which replays Gymnasium's recorded episodes under them.
#[doc(hidden)]
#[derive(Clone, Debug, PartialEq)]
pub struct LunarPhysics {
    /// Solver iterations (rapier's substeps): one per 1/50 s step like Box2D.
    pub solver_iterations: usize,
    /// PGS iterations per substep: the multibody legs need ~20 (10 leave every heuristic
    /// landing rocking until truncation).
    pub pgs_iterations: usize,
    pub stabilization_iterations: usize,
    /// Softness of contacts with the (fixed) moon: natural frequency (Hz) and damping ratio.
    pub contact_hz: f32,
    pub contact_damping_ratio: f32,
    /// See [`LunarWorld::initial_push`].
    pub snap_turn_gain: f32,
    /// Softness of the legs' joint limits (rapier's default: 1e6 Hz, ratio 1, rigid).
    pub joint_hz: f32,
    pub joint_damping_ratio: f32,
    /// rapier's `warmstart_coefficient`, `normalized_allowed_linear_error` (m) and
    /// `normalized_max_corrective_velocity` (m/s).
    pub warmstart: f32,
    pub allowed_linear_error_m: f32,
    pub max_corrective_velocity_m_s: f32,
    /// The leg motors' velocity damping factor.
    pub leg_motor_factor: f32,
    /// How far out (m) rapier makes speculative contact points.
    pub prediction_m: f32,
    /// A speculative point the solver pushed on (the body reached the moon during the step)
    /// also counts as touching. Box2D's time-of-impact pass reports a contact in the step the
    /// body arrives (fast falls: the leg that lands, or the hull that crashes); rapier's
    /// narrow phase only sees it at the start of the next step.
    pub touch_by_impulse: bool,
    /// How far (rad) past Gymnasium's inner joint limit (±0.4) the legs rest.
    pub leg_slack_rad: f32,
    /// rapier's contact skin (m) on the hull and legs.
    pub skin_m: f32,
}

impl Default for LunarPhysics {
    fn default() -> Self {
        LunarPhysics {
            solver_iterations: 1,
            pgs_iterations: 20,
            stabilization_iterations: STABILIZATION_ITERATIONS,
            contact_hz: CONTACT_HZ,
            contact_damping_ratio: CONTACT_DAMPING_RATIO,
            snap_turn_gain: SNAP_TURN_GAIN,
            joint_hz: 1.0e6,
            joint_damping_ratio: 1.0,
            warmstart: 1.0,
            allowed_linear_error_m: 0.005,
            max_corrective_velocity_m_s: 3.0,
            leg_motor_factor: LEG_MOTOR_FACTOR,
            prediction_m: 2.0 * TOUCH_DISTANCE_M,
            touch_by_impulse: true,
            leg_slack_rad: 0.0,
            skin_m: CONTACT_SKIN_M,
        }
    }
}

/// Contact softness with the moon, the contact skin of the lander's shapes and the solver's
/// stabilisation passes, fitted by `cargo run --release --example fit_lunar_contact -- fit` on
/// the recorded Gymnasium episodes of seeds 100..=104 (tested on 105..=109;
/// `docs/lunar-lander.md` has the numbers). The skin stands for Box2D's polygon radius (Box2D
/// keeps resting polygons 0.01–0.015 m apart: two 0.01 m radii less up to 0.005 m of slop),
/// where rapier without a skin lets a soft contact sink into the ground. The stabilisation
/// passes stand for Box2D's position iterations (Gymnasium asks for 60; Box2D stops once every
/// contact and joint is within its slop): with rapier's 4 a landed lander kept settling 5 to 11
/// steps longer than Box2D's.
const CONTACT_HZ: f32 = 10.0;
const CONTACT_DAMPING_RATIO: f32 = 5.0;
const CONTACT_SKIN_M: f32 = 0.01;
const STABILIZATION_ITERATIONS: usize = 12;

/// What the calibration example looks at inside the world after a step.
#[doc(hidden)]
#[derive(Clone, Debug)]
pub struct LunarProbe {
    /// Speed (m/s) and angular speed (rad/s) of hull, leg 0, leg 1.
    pub speeds: [(f32, f32); 3],
    /// Joint angles (leg relative to hull), rad.
    pub leg_angles: [f32; 2],
    /// Time under Box2D's sleep thresholds, s.
    pub still_s: f32,
    /// Deepest penetration of each body into the moon (m, positive inside; 0 when apart).
    pub depth_m: [f32; 3],
}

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
    snap_turn_gain: f32,
    touch_by_impulse: bool,
    /// Gymnasium's `legs[i].ground_contact`: see [`LunarWorld::leg_touching`].
    leg_flags: [bool; 2],
    /// The terrain edges (collider, Gymnasium's edge index) each leg touched after the previous
    /// step.
    leg_touches: [Vec<(ColliderHandle, u32)>; 2],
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
fn leg_offset(i: usize, rest: &[f32; 2]) -> Vec2 {
    -Rot2::new(rest[i]).transform_vector(leg_anchor_on_leg(i))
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
    pub fn new(gravity_m_s2: f32, smooth_y: &[f64; CHUNKS], physics: &LunarPhysics) -> Self {
        let mut w = physics_world(gravity_m_s2, physics);
        add_moon(&mut w, smooth_y);
        // The legs rest `leg_slack_rad` past Gymnasium's inner limit.
        let rest: [f32; 2] =
            std::array::from_fn(|i| LEG_REST_ANGLE_RAD[i] + LEG_SIDE[i] * physics.leg_slack_rad);
        let hull_origin = hull_start() + snap_shift(&rest);
        let (lander, hull_collider) = add_hull(&mut w, hull_origin, physics);
        let mut legs = [lander; 2];
        let mut leg_colliders = [hull_collider; 2];
        let mut leg_joints = [MultibodyJointHandle::invalid(); 2];
        for i in 0..2 {
            (legs[i], leg_colliders[i], leg_joints[i]) =
                add_leg(&mut w, (lander, hull_origin), i, &rest, physics);
        }
        settle_legs(&mut w, &leg_joints, &rest);
        LunarWorld {
            w,
            lander,
            legs,
            leg_joints,
            hull_collider,
            leg_colliders,
            sleep_time_s: 0.0,
            snap_turn_gain: physics.snap_turn_gain,
            touch_by_impulse: physics.touch_by_impulse,
            leg_flags: [false; 2],
            leg_touches: [Vec::new(), Vec::new()],
        }
    }

    pub fn probe(&self) -> LunarProbe {
        let v = self.velocities();
        let depth = |c: ColliderHandle| {
            self.w
                .narrow_phase
                .contact_pairs_with(c)
                .flat_map(|pair| pair.manifolds().iter())
                .flat_map(|m| m.points.iter())
                .map(|p| -p.dist)
                .fold(0.0f32, f32::max)
        };
        LunarProbe {
            speeds: v.map(|b| (b.linear.length(), b.angular)),
            leg_angles: self.leg_angles(),
            still_s: self.sleep_time_s,
            depth_m: [
                depth(self.hull_collider),
                depth(self.leg_colliders[0]),
                depth(self.leg_colliders[1]),
            ],
        }
    }

    fn body(&self) -> &RigidBody {
        &self.w.bodies[self.lander]
    }

    /// The joint angles (leg relative to hull), rad.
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
        let at = com + self.snap_turn_gain * (hull_com - com);
        self.w.bodies[self.lander].add_force_at_point(force, at, true);
    }

    /// A torque on the hull for one step.
    pub fn hull_torque_for_one_step(&mut self, torque: f32) {
        self.w.bodies[self.lander].add_torque(torque, true);
    }

    /// One 1/50 s step (the one-step forces then cleared), then the legs' contact events
    /// (see [`LunarWorld::leg_touching`]) and Box2D's sleep bookkeeping: the island sleeps
    /// once every body (hull, both legs) has stayed under the thresholds for 0.5 s.
    pub fn step(&mut self) {
        self.w.step();
        let hull = &mut self.w.bodies[self.lander];
        hull.reset_forces(false);
        hull.reset_torques(false);
        for i in 0..2 {
            let now = self.touched_by(self.leg_colliders[i]);
            let before = &self.leg_touches[i];
            let began = now.iter().any(|c| !before.contains(c));
            let ended = before.iter().any(|c| !now.contains(c));
            // Box2D reports a step's events newest contact first, and a leg's contact with
            // the edge it moves onto is newer than the one with the edge it leaves: an
            // EndContact in the same step as a BeginContact has the last word.
            if ended {
                self.leg_flags[i] = false;
            } else if began {
                self.leg_flags[i] = true;
            }
            self.leg_touches[i] = now;
        }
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

    /// Gymnasium's leg flag (`legs[i].ground_contact`), which is what the observation, the
    /// +10 leg reward, the wind's "no leg touches" test and the heuristic read. Gymnasium's
    /// `ContactDetector` keeps one boolean per leg, not a count: any `BeginContact` of the leg
    /// sets it, any `EndContact` clears it. The terrain is 10 separate edges (and the pad
    /// two of them, meeting at x = 10 m), so a leg that slides or rocks from one edge onto the
    /// next while touching both reports no contact although it stands on the ground, until it
    /// next begins a contact. On the ground with the flags down, Gymnasium applies the wind
    /// again and its heuristic flies again: about 70 of 100 heuristic episodes with wind
    /// (2 of 100 calm) pass through that state.
    pub fn leg_touching(&self, i: usize) -> bool {
        self.leg_flags[i]
    }

    /// Whether leg `i` touches the moon now (some terrain edge), whatever its flag says.
    #[cfg(test)]
    pub fn leg_on_ground(&self, i: usize) -> bool {
        !self.leg_touches[i].is_empty()
    }

    fn touching(&self, c: ColliderHandle) -> bool {
        self.touch_points(c).next().is_some()
    }

    /// The moon's edges `c` touches, as Gymnasium has them: (collider, index of the 2 m terrain
    /// edge under the contact point), contacts as of the start of the last step.
    fn touched_by(&self, c: ColliderHandle) -> Vec<(ColliderHandle, u32)> {
        let mut out = Vec::new();
        for (other, x) in self.touch_points(c) {
            let edge = (other, gymnasium_edge(x));
            if !out.contains(&edge) {
                out.push(edge);
            }
        }
        out
    }

    /// The contact points of `c` that touch (within 0.02 m, or pushed on by the solver): the
    /// moon collider and the point's x (the moon is fixed at the origin, so its local points
    /// are world points).
    fn touch_points(&self, c: ColliderHandle) -> impl Iterator<Item = (ColliderHandle, f32)> + '_ {
        self.w
            .narrow_phase
            .contact_pairs_with(c)
            .flat_map(move |pair| {
                let mine = pair.collider1 == c;
                let other = if mine { pair.collider2 } else { pair.collider1 };
                pair.manifolds()
                    .iter()
                    .flat_map(|m| &m.points)
                    .filter_map(move |p| {
                        let touching = p.dist <= TOUCH_DISTANCE_M
                            || (self.touch_by_impulse && p.data.impulse > 0.0);
                        let x = if mine { p.local_p2.x } else { p.local_p1.x };
                        touching.then_some((other, x))
                    })
            })
    }
}

/// See [`LunarWorld::initial_push`].
const SNAP_TURN_GAIN: f32 = 1.8444;

/// The physics world with Box2D-like integration at 50 Hz, and the contact softness and skin
/// fitted on recorded Gymnasium episodes.
fn physics_world(gravity_m_s2: f32, physics: &LunarPhysics) -> PhysicsWorld {
    let mut w = PhysicsWorld::new();
    // The scene has 14 colliders, 3 of them moving: rapier's default broad phase rebuilt
    // its tree's subtrees on every step the lander moved (parry's `rebuild_range_binned`
    // and refits: 4.4% of a one-thread RL-zoo run in perf; without them the environment
    // ran 1.12-1.15x faster in paired runs). Tree quality cannot matter at this size: the
    // pairs found are the same, only the order of simultaneous new contacts can differ
    // (one random-action episode in 100 ends with a return 6.4 apart, at the same step).
    w.broad_phase = BroadPhaseBvh::with_optimization_strategy(BvhOptimizationStrategy::None);
    w.gravity = Vec2::new(0.0, gravity_m_s2);
    let p = &mut w.integration_parameters;
    p.dt = DT_S;
    p.num_solver_iterations = physics.solver_iterations;
    p.num_internal_pgs_iterations = physics.pgs_iterations;
    p.num_internal_stabilization_iterations = physics.stabilization_iterations;
    // rapier's default contact with a fixed body (60 Hz, damping ratio 10) is made for
    // 60 Hz games; at 50 Hz with the hull's load on the light legs it keeps a landed
    // lander rocking on its legs (measured: heuristic episodes 271 steps long against
    // Box2D's 207, the 5 cm set-down test asleep after 115 steps). The softness and skin
    // are fitted on recorded Gymnasium episodes (`CONTACT_HZ`).
    p.static_contact_softness =
        SpringCoefficients::new(physics.contact_hz, physics.contact_damping_ratio);
    p.warmstart_coefficient = physics.warmstart;
    p.normalized_allowed_linear_error = physics.allowed_linear_error_m;
    p.normalized_max_corrective_velocity = physics.max_corrective_velocity_m_s;
    // Touching points are read up to TOUCH_DISTANCE_M, so the narrow phase must make
    // them that far out.
    p.normalized_prediction_distance = physics.prediction_m;
    // Recycled manifolds keep stale distances; the touching test needs fresh ones.
    p.contact_recycling = false;
    w
}

/// The moon: Gymnasium's bottom edge, and its terrain as one polyline ([`surface`]).
fn add_moon(w: &mut PhysicsWorld, smooth_y: &[f64; CHUNKS]) {
    let moon = w.bodies.insert(RigidBodyBuilder::fixed());
    let moon_groups = InteractionGroups::new(MOON, LANDER, InteractionTestMode::And);
    let part = |shape: ColliderBuilder, friction: f32| {
        shape
            .friction(friction)
            .friction_combine_rule(CoefficientCombineRule::GeometricMean)
            .restitution(0.0)
            .collision_groups(moon_groups)
    };
    // Box2D's default fixture friction (0.2) on the bottom edge; Gymnasium's 0.1 on the terrain.
    let bottom = ColliderBuilder::segment(Vec2::ZERO, Vec2::new(W as f32, 0.0));
    let terrain = ColliderBuilder::oriented_polyline(surface(smooth_y), None);
    for shape in [part(bottom, 0.2), part(terrain, 0.1)] {
        w.colliders.insert_with_parent(shape, moon, &mut w.bodies);
    }
}

/// The moon's surface as one polyline. Gymnasium's is ten separate 2 m edges, and Box2D's
/// polygon-edge contact keeps to the edge's own normal, so a foot slides across their joints.
/// Separate segments in rapier stop a sliding foot at the next segment's end point (the
/// contact normal there points sideways: the foot sinks a few centimetres into the soft
/// contact, deeper than it overlaps the next segment), so the surface is one oriented
/// polyline: wound right to left, its outward side up, its vertex normals keep contact
/// normals on that side. Interior vertices of a flat run (the pad) are dropped, since the
/// foot would rock on them; [`LunarWorld::leg_touching`] still tells Gymnasium's edges
/// apart by where the contact is.
fn surface(smooth_y: &[f64; CHUNKS]) -> Vec<Vec2> {
    let chunk_x = |i: usize| (W / (CHUNKS - 1) as f64 * i as f64) as f32;
    let mut v: Vec<Vec2> = (0..CHUNKS)
        .rev()
        .map(|i| Vec2::new(chunk_x(i), smooth_y[i] as f32))
        .collect();
    let mut k = 1;
    while k + 1 < v.len() {
        if v[k - 1].y == v[k].y && v[k].y == v[k + 1].y {
            v.remove(k);
        } else {
            k += 1;
        }
    }
    v
}

/// The index of Gymnasium's terrain edge (0 to 9, each 2 m wide) that holds `x`.
fn gymnasium_edge(x: f32) -> u32 {
    let chunk_w = (W / (CHUNKS - 1) as f64) as f32;
    ((x / chunk_w).floor().max(0.0) as u32).min(CHUNKS as u32 - 2)
}

/// Collision groups of the hull and the legs: the moon only.
fn lander_groups() -> InteractionGroups {
    InteractionGroups::new(LANDER, MOON, InteractionTestMode::And)
}

/// The hull at `hull_origin` (Gymnasium's start, snapped for the legs' rest): its body and
/// collider.
fn add_hull(
    w: &mut PhysicsWorld,
    hull_origin: Vec2,
    physics: &LunarPhysics,
) -> (RigidBodyHandle, ColliderHandle) {
    let lander = w.bodies.insert(
        RigidBodyBuilder::dynamic()
            .translation(hull_origin)
            // Box2D's sleep rule is emulated in `step`; rapier's thresholds differ.
            .can_sleep(false),
    );
    let hull_collider = w.colliders.insert_with_parent(
        hull_shape()
            .density(5.0)
            .contact_skin(physics.skin_m)
            .friction(0.1)
            .friction_combine_rule(CoefficientCombineRule::GeometricMean)
            .restitution(0.0)
            .collision_groups(lander_groups()),
        lander,
        &mut w.bodies,
    );
    (lander, hull_collider)
}

/// Leg `i` at its rest angle, on a motored revolute joint with the hull (its body and
/// origin).
fn add_leg(
    w: &mut PhysicsWorld,
    (lander, hull_origin): (RigidBodyHandle, Vec2),
    i: usize,
    rest: &[f32; 2],
    physics: &LunarPhysics,
) -> (RigidBodyHandle, ColliderHandle, MultibodyJointHandle) {
    let leg = w.bodies.insert(
        RigidBodyBuilder::dynamic()
            .pose(Pose::new(hull_origin + leg_offset(i, rest), rest[i]))
            .can_sleep(false),
    );
    let collider = w.colliders.insert_with_parent(
        leg_shape()
            .density(1.0)
            .contact_skin(physics.skin_m)
            .friction(0.2)
            .friction_combine_rule(CoefficientCombineRule::GeometricMean)
            .restitution(0.0)
            .collision_groups(lander_groups()),
        leg,
        &mut w.bodies,
    );
    let joint = RevoluteJointBuilder::new()
        .local_anchor1(Vec2::ZERO)
        .local_anchor2(leg_anchor_on_leg(i))
        .limits(if i == 0 {
            [rest[0], LEG_LIMITS_RAD[0][1]]
        } else {
            [LEG_LIMITS_RAD[1][0], rest[1]]
        })
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(
            LEG_MOTOR_SPEED_RAD_S * LEG_SIDE[i],
            physics.leg_motor_factor,
        )
        .motor_max_force(LEG_SPRING_TORQUE_NM)
        .softness(SpringCoefficients::new(
            physics.joint_hz,
            physics.joint_damping_ratio,
        ))
        .contacts_enabled(false);
    let joint = match w.multibody_joints.insert(lander, leg, joint, true) {
        Some(h) => h,
        None => unreachable!("two legs on a fresh hull form no loop"),
    };
    (leg, collider, joint)
}

/// The legs' multibody as Box2D has it: no added damping, and the joints at the rest angle.
fn settle_legs(w: &mut PhysicsWorld, leg_joints: &[MultibodyJointHandle; 2], rest: &[f32; 2]) {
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
                l.joint.apply_displacement(&[rest[i]]);
            }
            mb.forward_kinematics(&w.bodies, true);
            mb.update_rigid_bodies(&mut w.bodies, true);
        }
    }
}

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
fn snap_shift(rest: &[f32; 2]) -> Vec2 {
    let leg_mass = (4.0 * LEG_W_PX * LEG_H_PX / (SCALE * SCALE)) as f32;
    let hull_mass = hull_area_m2() as f32 * 5.0;
    let moment: Vec2 = LEG_SIDE
        .iter()
        .enumerate()
        .map(|(i, side)| {
            let box2d_start = Vec2::new(-side * (LEG_AWAY_PX / SCALE) as f32, 0.0);
            leg_mass * (box2d_start - leg_offset(i, rest))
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
        let w = LunarWorld::new(-10.0, &flat(), &LunarPhysics::default());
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
        let mut w = LunarWorld::new(-10.0, &flat(), &LunarPhysics::default());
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
    fn lunar_leg_flag_drops_like_gymnasium_when_a_leg_crosses_a_terrain_joint() {
        // Gymnasium's ContactDetector: a leg's BeginContact sets its flag, any EndContact
        // clears it. The flat moon is 10 edges 2 m long and the feet span about 2 m (their
        // bottom faces reach 0.89 to 1.01 m either side of the hull origin). Set the lander
        // down at x = 8.7 m, leg 0's foot on the edge [8, 10], leg 1's on [6, 8], and slide
        // it right with 15 N (the legs' friction holds about 0.14 of 50 N). In Box2D
        // (Gymnasium 1.4's world, the same scene) leg 1's foot touches [8, 10], leaves
        // [6, 8] 23 steps in, and its flag stays down while it stands on [8, 10] (60 steps
        // to the next joint); leg 0's drops at each joint it crosses too.
        let mut w = LunarWorld::new(-10.0, &flat(), &LunarPhysics::default());
        let b = &mut w.w.bodies[w.lander];
        b.set_translation(Vec2::new(8.7, HELIPAD_Y as f32 + 0.615), true);
        for _ in 0..60 {
            w.step();
        }
        assert!(w.leg_touching(0) && w.leg_touching(1));
        let mut dropped_on_ground = None;
        for k in 0..100 {
            w.hull_force_for_one_step(Vec2::new(15.0, 0.0));
            w.step();
            assert!(!w.hull_touching(), "hull touched at step {k}");
            if let Some(i) = (0..2).find(|&i| !w.leg_touching(i) && w.leg_on_ground(i)) {
                dropped_on_ground = Some((i, k));
                break;
            }
        }
        let (i, k) = dropped_on_ground.expect("no leg's flag dropped while it stood on the moon");
        // Down it stays while the leg stands on the edge it moved onto.
        for j in 0..5 {
            w.hull_force_for_one_step(Vec2::new(15.0, 0.0));
            w.step();
            assert!(
                w.leg_on_ground(i),
                "leg {i} left the moon {j} steps after step {k}"
            );
            assert!(
                !w.leg_touching(i),
                "leg {i}'s flag came back {j} steps after step {k}"
            );
        }
    }

    #[test]
    fn lunar_hard_landing_folds_the_legs_and_the_hull_hits() {
        // A 3 m drop (7.7 m/s at touchdown, like a short zero-action fall): the motors
        // yield, the legs fold (measured: to ±0.575 rad when the hull first touches) and the
        // hull hits the pad. Rigid legs at ±0.4 would have held it.
        let mut w = LunarWorld::new(-10.0, &flat(), &LunarPhysics::default());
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
