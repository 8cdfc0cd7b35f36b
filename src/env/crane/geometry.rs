//! The crane's collision world: every collider (ground, turret, pen walls, divider, extra
//! obstacles, and the moving boom, rope and hook) lives in one rapier3d [`ColliderSet`].
//!
//! Why not rapier's `PhysicsPipeline`: in the default mode nothing is simulated, the crane is
//! kinematic, and all we need is "does a moving part touch an obstacle right now". A full
//! pipeline step (broad phase, narrow phase with speculative contacts, island management,
//! solver) costs far more than the ≤ 30 pair tests we need per check and its contacts include
//! speculative ones within the prediction distance, which the spec excludes. So the world is
//! queried directly: a per-pair AABB reject, then parry's exact `intersection_test`
//! (distance ≤ 0) on the colliders' shapes and poses as stored in the set.

use rapier3d::parry::bounding_volume::{Aabb, BoundingVolume};
use rapier3d::parry::query;
use rapier3d::parry::shape::Segment;
use rapier3d::prelude::{
    ColliderBuilder, ColliderHandle, ColliderSet, Pose, Rotation, SharedShape, Vector,
};

use super::config::CraneConfig;
use super::kinematics::{ChainPose, Point};
use crate::env::EnvError;

/// A moving part of the crane.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    Boom,
    Rope,
    Hook,
}

impl Part {
    pub const ALL: [Part; 3] = [Part::Boom, Part::Rope, Part::Hook];

    pub fn name(self) -> &'static str {
        match self {
            Part::Boom => "boom",
            Part::Rope => "rope",
            Part::Hook => "hook",
        }
    }
}

/// A fixed collider and which moving parts it counts against.
#[derive(Clone, Debug)]
struct Obstacle {
    handle: ColliderHandle,
    name: String,
    aabb: Aabb,
    /// Indexed like [`Part::ALL`]. The boom rests on its pivot on top of the turret, so the
    /// boom–turret pair is never tested.
    hits: [bool; 3],
    /// Smallest full extent (m), for the tunnelling bound.
    thickness: f64,
    /// A moving part counted as an obstacle for another one (the boom, for the hook): its
    /// box is recomputed at every check instead of kept from construction.
    moving: bool,
}

/// A moving part touching (distance ≤ 0) an obstacle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Contact {
    pub part: Part,
    /// Index into [`World::obstacle_name`].
    pub obstacle: usize,
}

/// The collision world of one crane.
#[derive(Clone)]
pub struct World {
    colliders: ColliderSet,
    parts: [ColliderHandle; 3],
    obstacles: Vec<Obstacle>,
}

fn v(p: &Point) -> Vector {
    Vector::new(p[0] as f32, p[1] as f32, p[2] as f32)
}

impl World {
    pub fn new(cfg: &CraneConfig) -> Result<Self, EnvError> {
        let mut w = World {
            colliders: ColliderSet::new(),
            parts: [ColliderHandle::invalid(); 3],
            obstacles: Vec::new(),
        };
        w.add_ground_and_turret(cfg);
        w.add_pen_and_divider(cfg);
        for (i, o) in cfg.obstacles.iter().enumerate() {
            w.add_box(&format!("obstacle_{i}"), o.centre, o.half_extents, o.yaw);
        }
        w.add_crane(cfg);
        w.check_supported()?;
        Ok(w)
    }

    /// The floor (a half-space) and the turret the boom stands on.
    fn add_ground_and_turret(&mut self, cfg: &CraneConfig) {
        let ground = self
            .colliders
            .insert(ColliderBuilder::new(SharedShape::halfspace(Vector::Z)));
        // The half-space's own AABB is all of space; the tight one (z ≤ 0) lets the reject
        // skip the ground whenever everything is off the floor.
        let far = f32::MAX * 0.25;
        self.obstacles.push(Obstacle {
            handle: ground,
            name: "ground".into(),
            aabb: Aabb::new(Vector::splat(-far), Vector::new(far, far, 0.0)),
            hits: [true; 3],
            thickness: f64::INFINITY,
            moving: false,
        });

        let th = cfg.turret_height;
        self.add(
            "turret",
            ColliderBuilder::cylinder((th / 2.0) as f32, cfg.turret_radius as f32).position(
                Pose::from_parts(
                    Vector::new(0.0, 0.0, (th / 2.0) as f32),
                    // parry's cylinders stand on y; ours on z.
                    Rotation::from_rotation_x(std::f32::consts::FRAC_PI_2),
                ),
            ),
            [false, true, true],
            (2.0 * cfg.turret_radius).min(th),
        );
    }

    /// The pen's four walls and, if enabled, the divider.
    fn add_pen_and_divider(&mut self, cfg: &CraneConfig) {
        let p = &cfg.pen;
        let (t, h) = (p.wall_thickness, p.wall_height);
        let (cx, cy) = ((p.x_min + p.x_max) / 2.0, (p.y_min + p.y_max) / 2.0);
        let (hx, hy) = ((p.x_max - p.x_min) / 2.0, (p.y_max - p.y_min) / 2.0);
        // North and south walls run past the corners so the pen has no gaps.
        for (name, centre, half) in [
            ("pen_wall_north", [cx, p.y_max + t / 2.0], [hx + t, t / 2.0]),
            ("pen_wall_south", [cx, p.y_min - t / 2.0], [hx + t, t / 2.0]),
            ("pen_wall_east", [p.x_max + t / 2.0, cy], [t / 2.0, hy]),
            ("pen_wall_west", [p.x_min - t / 2.0, cy], [t / 2.0, hy]),
        ] {
            self.add_box(
                name,
                [centre[0], centre[1], h / 2.0],
                [half[0], half[1], h / 2.0],
                0.0,
            );
        }

        let d = &cfg.divider;
        if d.enabled {
            let rc = (d.radius_min + d.radius_max) / 2.0;
            self.add_box(
                "divider",
                [rc * d.azimuth.cos(), rc * d.azimuth.sin(), d.height / 2.0],
                [
                    (d.radius_max - d.radius_min) / 2.0,
                    d.thickness / 2.0,
                    d.height / 2.0,
                ],
                d.azimuth,
            );
        }
    }

    /// The crane's moving parts (boom, rope, hook), placed at each pose, and the boom as an
    /// obstacle the hook can swing into.
    fn add_crane(&mut self, cfg: &CraneConfig) {
        let zero = Vector::ZERO;
        let one = Vector::Z;
        self.parts = [
            self.colliders
                .insert(ColliderBuilder::capsule_from_endpoints(
                    zero,
                    one,
                    cfg.boom_radius as f32,
                )),
            self.colliders
                .insert(ColliderBuilder::capsule_from_endpoints(
                    zero,
                    one,
                    cfg.rope_radius as f32,
                )),
            self.colliders
                .insert(ColliderBuilder::ball(cfg.hook_radius as f32)),
        ];
        // The hook can swing into the boom at high luff and short rope (spec: hook–boom
        // contact is a collision); the rope leaving the boom tip is not.
        self.obstacles.push(Obstacle {
            handle: self.parts[Part::Boom as usize],
            name: "boom".into(),
            aabb: Aabb::new_invalid(),
            hits: [false, false, true],
            thickness: 2.0 * cfg.boom_radius,
            moving: true,
        });
    }

    fn add(&mut self, name: &str, builder: ColliderBuilder, hits: [bool; 3], thickness: f64) {
        let collider = builder.build();
        let aabb = collider.compute_aabb();
        let handle = self.colliders.insert(collider);
        self.obstacles.push(Obstacle {
            handle,
            name: name.into(),
            aabb,
            hits,
            thickness,
            moving: false,
        });
    }

    fn add_box(&mut self, name: &str, centre: Point, half: Point, yaw: f64) {
        let builder =
            ColliderBuilder::cuboid(half[0] as f32, half[1] as f32, half[2] as f32).position(
                Pose::from_parts(v(&centre), Rotation::from_rotation_z(yaw as f32)),
            );
        let thickness = 2.0 * half[0].min(half[1]).min(half[2]);
        self.add(name, builder, [true; 3], thickness);
    }

    /// parry answers `Unsupported` for some shape pairs; ours are all supported, and checking
    /// once here lets the hot path treat an answer as a plain boolean.
    fn check_supported(&self) -> Result<(), EnvError> {
        for &ph in &self.parts {
            for o in &self.obstacles {
                let (a, b) = (&self.colliders[o.handle], &self.colliders[ph]);
                if query::intersection_test(a.position(), a.shape(), b.position(), b.shape())
                    .is_err()
                {
                    return Err(EnvError::Config(format!(
                        "crane: no intersection test between {} and a moving part",
                        o.name
                    )));
                }
            }
        }
        Ok(())
    }

    /// The rapier collider set holding every collider of the world.
    pub fn colliders(&self) -> &ColliderSet {
        &self.colliders
    }

    /// The collider of a moving part.
    pub fn part_handle(&self, part: Part) -> ColliderHandle {
        self.parts[part as usize]
    }

    pub fn obstacle_count(&self) -> usize {
        self.obstacles.len()
    }

    /// `ground`, `turret`, `pen_wall_north|south|east|west`, `divider`, `obstacle_<i>`, and
    /// `boom` (for the hook).
    pub fn obstacle_name(&self, index: usize) -> &str {
        self.obstacles.get(index).map_or("?", |o| o.name.as_str())
    }

    /// The collider of fixed obstacle `index` (its shape and pose), for drawing the scene;
    /// `None` for a moving part such as the boom.
    pub fn obstacle_collider(&self, index: usize) -> Option<&rapier3d::prelude::Collider> {
        self.obstacles
            .get(index)
            .filter(|o| !o.moving)
            .map(|o| &self.colliders[o.handle])
    }

    /// The world-frame bounding box of fixed obstacle `index` (the ground's reaches up to
    /// z = 0); `None` for a moving part such as the boom.
    pub fn obstacle_aabb(&self, index: usize) -> Option<Aabb> {
        self.obstacles
            .get(index)
            .filter(|o| !o.moving)
            .map(|o| o.aabb)
    }

    /// The smallest full extent (m) of any finite obstacle: a moving part that advances less
    /// than this (plus its own diameter) between two checks cannot pass through one unseen.
    pub fn thinnest_obstacle(&self) -> f64 {
        self.obstacles
            .iter()
            .map(|o| o.thickness)
            .fold(f64::INFINITY, f64::min)
    }

    /// Moves boom, rope and hook colliders to `pose`.
    pub fn set_pose(&mut self, pose: &ChainPose) {
        let (pivot, tip, hook) = (v(&pose.pivot), v(&pose.tip), v(&pose.hook));
        for (part, a, b) in [(Part::Boom, pivot, tip), (Part::Rope, tip, hook)] {
            if let Some(c) = self.colliders.get_mut(self.parts[part as usize]) {
                if let Some(capsule) = c.shape_mut().as_capsule_mut() {
                    capsule.segment = Segment::new(a, b);
                }
            }
        }
        if let Some(c) = self.colliders.get_mut(self.parts[Part::Hook as usize]) {
            c.set_translation(hook);
        }
    }

    /// Every (part, obstacle) pair in contact at the current pose, into `out` (cleared first).
    pub fn contacts(&self, out: &mut Vec<Contact>) {
        out.clear();
        for part in Part::ALL {
            let pc = &self.colliders[self.parts[part as usize]];
            let aabb = pc.compute_aabb();
            for (index, o) in self.obstacles.iter().enumerate() {
                if !o.hits[part as usize] {
                    continue;
                }
                let oc = &self.colliders[o.handle];
                let o_aabb = if o.moving { oc.compute_aabb() } else { o.aabb };
                if !o_aabb.intersects(&aabb) {
                    continue;
                }
                // `check_supported` made sure this pair has an answer.
                let touching =
                    query::intersection_test(oc.position(), oc.shape(), pc.position(), pc.shape())
                        .is_ok_and(|r| r.intersecting);
                if touching {
                    out.push(Contact {
                        part,
                        obstacle: index,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(tip: Point, hook: Point) -> ChainPose {
        ChainPose {
            pivot: [0.0, 0.0, 0.9],
            tip,
            hook,
        }
    }

    fn names(w: &World, pose: &ChainPose) -> Vec<String> {
        let mut w = w.clone();
        w.set_pose(pose);
        let mut out = Vec::new();
        w.contacts(&mut out);
        out.iter()
            .map(|c| format!("{}-{}", c.part.name(), w.obstacle_name(c.obstacle)))
            .collect()
    }

    #[test]
    fn crane_world_contacts_are_exact_and_named() {
        let w = World::new(&CraneConfig::default()).unwrap();
        // Hook in free space.
        assert!(names(&w, &pose([3.0, -1.0, 3.0], [3.0, -1.0, 1.0])).is_empty());
        // Hook ball 1 mm above the floor is clear; 1 mm into it is a contact.
        assert!(names(&w, &pose([3.0, -1.0, 3.0], [3.0, -1.0, 0.101])).is_empty());
        assert_eq!(
            names(&w, &pose([3.0, -1.0, 3.0], [3.0, -1.0, 0.099])),
            ["hook-ground"]
        );
        // Boom lying on the turret top is not a collision.
        assert!(names(&w, &pose([2.0, 0.0, 0.9], [2.0, 0.0, 0.7])).is_empty());
        // Hook centre 5 mm outside the north wall's inner face: touching.
        assert_eq!(
            names(&w, &pose([0.0, 3.705, 2.5], [0.0, 3.705, 0.5])),
            ["hook-pen_wall_north"]
        );
        // A slanted rope (as in sway mode) grazing the turret rim while the hook hangs clear.
        assert_eq!(
            names(&w, &pose([0.0, 0.2, 1.2], [0.0, 0.8, 0.6])),
            ["rope-turret"]
        );
    }

    #[test]
    fn crane_hook_touching_the_boom_is_a_collision() {
        let w = World::new(&CraneConfig::default()).unwrap();
        // q1 = 78°, L = 4.5 m, q3 = 0.2 m: the hook centre hangs 0.2 m below the tip, about
        // 0.042 m from the boom's axis (spec: a collision).
        let (l, q1): (f64, f64) = (4.5, 78f64.to_radians());
        let tip = [l * q1.cos(), 0.0, 0.9 + l * q1.sin()];
        let hook = [tip[0], 0.0, tip[2] - 0.2];
        assert_eq!(names(&w, &pose(tip, hook)), ["hook-boom"]);
        // The same boom with a 1 m rope: 0.208 m from the axis, clear of 0.08 + 0.1.
        let hook = [tip[0], 0.0, tip[2] - 1.0];
        assert!(names(&w, &pose(tip, hook)).is_empty());
        // Shortest rope: 0.2 cos q1 from the axis, a contact above q1 ≈ 25.8°, clear below.
        let q1: f64 = 30f64.to_radians();
        let tip = [l * q1.cos(), 0.0, 0.9 + l * q1.sin()];
        assert_eq!(
            names(&w, &pose(tip, [tip[0], 0.0, tip[2] - 0.2])),
            ["hook-boom"]
        );
        let q1: f64 = 20f64.to_radians();
        let tip = [l * q1.cos(), 0.0, 0.9 + l * q1.sin()];
        assert!(names(&w, &pose(tip, [tip[0], 0.0, tip[2] - 0.2])).is_empty());
    }

    #[test]
    fn crane_world_holds_every_collider() {
        let w = World::new(&CraneConfig::default()).unwrap();
        // ground, turret, 4 walls, divider, the boom (for the hook) + boom, rope, hook.
        assert_eq!(w.obstacle_count(), 8);
        assert_eq!(w.colliders().len(), 10);
        assert!((w.thinnest_obstacle() - 0.1).abs() < 1e-9);
    }
}
