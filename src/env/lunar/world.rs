//! The rapier2d scene: moon (ground edges) and the lander (hull and two legs, see
//! `LEG_REST_ANGLE_RAD` for why the legs are rigid), stepped with Box2D's semantics where
//! rapier's differ (see the spec's porting pitfalls).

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

/// Joint angle (leg relative to hull) each leg rests at: its motor (0.3 rad/s, 40 N·m) drives
/// it into this limit, and Box2D holds it there while the load stays under 40 N·m.
///
/// Why the legs are rigid parts of the lander body here and not jointed bodies: with rapier's
/// impulse joints the 0.07 kg leg between the 4.8 kg hull and the ground does not carry the
/// hull's weight (measured: on touchdown the hull kept falling at ~9 m/s² and the legs
/// splayed to their outer limit, with 12 or 180 solver iterations, 1 to 20 substeps, joint
/// warm-starting, and even a 40 000 N·m motor), so every landing became a crash. The rigid leg
/// is Box2D's behaviour below the motor's torque limit, which covers the heuristic's landings
/// (a hull half-weight of 24 N at a 0.9 m lever is 22 N·m); above it Box2D's legs yield,
/// ours do not. Box2D builds the legs outside their joint and snaps them in on the first
/// step; here they start in place, with the hull shifted so the lander's centre of mass is
/// where the snap leaves it (a snap moves no mass centre).
const LEG_REST_ANGLE_RAD: [f32; 2] = [0.4, -0.4];
/// Leg side, Gymnasium's `i`: `legs[0]` is i = -1.
const LEG_SIDE: [f32; 2] = [-1.0, 1.0];

/// Collision groups: hull and legs collide with the moon only.
const MOON: Group = Group::GROUP_1;
const LANDER: Group = Group::GROUP_2;

/// Solver settings: one substep per 1/50 s step like Box2D; the lander is one body, so a few
/// iterations settle its contacts.
const SOLVER_ITERATIONS: usize = 1;
const PGS_ITERATIONS: usize = 4;

pub(crate) struct LunarWorld {
    w: PhysicsWorld,
    lander: RigidBodyHandle,
    hull_collider: ColliderHandle,
    leg_colliders: [ColliderHandle; 2],
    /// The hull's own centre of mass and the legs' centres, in the lander frame (m): the
    /// points whose velocities Box2D reports and tests for sleep.
    hull_com: Vec2,
    leg_centres: [Vec2; 2],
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
        let lander = w.bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(hull_start() + snap_shift())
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
        let hull_com = w.colliders[hull_collider].mass_properties().local_com;
        let mut leg_colliders = [hull_collider; 2];
        for (i, c) in leg_colliders.iter_mut().enumerate() {
            *c = w.colliders.insert_with_parent(
                leg_shape()
                    .position(Pose::new(leg_offset(i), LEG_REST_ANGLE_RAD[i]))
                    .density(1.0)
                    .friction(0.2)
                    .friction_combine_rule(CoefficientCombineRule::GeometricMean)
                    .restitution(0.0)
                    .collision_groups(lander_groups),
                lander,
                &mut w.bodies,
            );
        }
        LunarWorld {
            w,
            lander,
            hull_collider,
            leg_colliders,
            hull_com,
            leg_centres: [leg_offset(0), leg_offset(1)],
            sleep_time_s: 0.0,
        }
    }

    fn body(&self) -> &RigidBody {
        &self.w.bodies[self.lander]
    }

    pub fn hull_state(&self) -> HullState {
        let b = self.body();
        let pose = b.position();
        HullState {
            position: b.translation(),
            velocity: b.velocity_at_point(pose.transform_point(self.hull_com)),
            angular_velocity_rad_s: b.angvel(),
            wrapped_angle_rad: b.rotation().angle(),
        }
    }

    /// Masses (kg) of the hull and of one leg, and the hull's centre of mass in its frame.
    pub fn part_masses(&self) -> (f32, f32, Vec2) {
        let hull = self.w.colliders[self.hull_collider].mass_properties();
        let leg = self.w.colliders[self.leg_colliders[0]].mass_properties();
        (hull.mass(), leg.mass(), hull.local_com)
    }

    /// A linear impulse (N·s) on the hull at a world point, as Box2D's `ApplyLinearImpulse`.
    pub fn hull_impulse_at(&mut self, impulse: Vec2, point: Vec2) {
        self.w.bodies[self.lander].apply_impulse_at_point(impulse, point, true);
    }

    /// A force on the hull's centre of mass for one step (Box2D's `ApplyForceToCenter` is
    /// cleared after the step; rapier's forces persist, so it is given as `F·dt`).
    pub fn hull_force_for_one_step(&mut self, force: Vec2) {
        let at = self.body().position().transform_point(self.hull_com);
        self.hull_impulse_at(force * DT_S, at);
    }

    /// Reset's random push: a force on the hull's centre for the first step. Box2D applies
    /// it while snapping the legs into their joints, which turns the lander 1.844 times as
    /// much as the same force on the assembled lander does (the replay of Gymnasium's
    /// episodes gives angular velocity / Fx = -1.8315e-4 obs units per N on Box2D against
    /// -0.9930e-4 here, linear in Fx). The push is therefore applied that much further from
    /// the lander's centre of mass, which keeps its linear effect exact.
    pub fn initial_push(&mut self, force: Vec2) {
        const SNAP_TURN_GAIN: f32 = 1.8444;
        let b = self.body();
        let com = b.center_of_mass();
        let hull_com = b.position().transform_point(self.hull_com);
        let at = com + SNAP_TURN_GAIN * (hull_com - com);
        self.hull_impulse_at(force * DT_S, at);
    }

    /// A torque on the hull for one step, as an angular impulse.
    pub fn hull_torque_for_one_step(&mut self, torque: f32) {
        self.w.bodies[self.lander].apply_torque_impulse(torque * DT_S, true);
    }

    /// One 1/50 s step, then Box2D's sleep bookkeeping: the island sleeps once every body
    /// (hull, both legs) has stayed under the thresholds for 0.5 s.
    pub fn step(&mut self) {
        self.w.step();
        let b = self.body();
        let pose = *b.position();
        let still_at = |p: Vec2| {
            b.velocity_at_point(pose.transform_point(p))
                .length_squared()
                <= SLEEP_LINEAR_M_S * SLEEP_LINEAR_M_S
        };
        let still = b.angvel() * b.angvel() <= SLEEP_ANGULAR_RAD_S * SLEEP_ANGULAR_RAD_S
            && still_at(self.hull_com)
            && self.leg_centres.iter().all(|&c| still_at(c));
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
        // Box2D needs 0.5 s of stillness (25 steps) after the drop settles.
        let k = slept_at.expect("the lander never fell asleep");
        assert!((25..60).contains(&k), "asleep after {k} steps");
    }
}
