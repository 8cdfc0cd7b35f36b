//! The crane as two orthographic views side by side: from above (x–y) and from the side
//! (horizontal distance from the slew axis against height, seen across the boom's vertical
//! plane), with a caption. Obstacles come from the environment's own collision world; the
//! side view shades what the boom's plane cuts through darker than what lies behind it.

use std::fmt::Write as _;

use rapier3d::prelude::{Collider, Vector};

use super::scene::{Rgb, Scene};
use crate::env::crane::{Crane, Joints, Point};

pub const WIDTH: u32 = 1000;
pub const HEIGHT: u32 = 590;
/// Both views are `VIEW_PX` squares, their top edge at `VIEW_TOP`.
const VIEW_PX: f32 = 480.0;
const VIEW_TOP: f32 = 30.0;
const TOP_LEFT: f32 = 10.0;
const SIDE_LEFT: f32 = 510.0;
/// The top view spans x, y ∈ [-5.2, 5.2] m (the observation's ±5 m and a margin).
const TOP_HALF_SPAN_M: f64 = 5.2;
/// The side view spans r ∈ [-1.3, 5.5] m, z ∈ [-0.4, 6.4] m.
const SIDE_R_MIN_M: f64 = -1.3;
const SIDE_Z_MAX_M: f64 = 6.4;
const SIDE_SPAN_M: f64 = 6.8;

pub const BACKGROUND: Rgb = Rgb(252, 252, 248);
pub const GROUND: Rgb = Rgb(200, 176, 140);
pub const TURRET: Rgb = Rgb(120, 120, 132);
pub const WALL: Rgb = Rgb(60, 84, 120);
pub const WALL_BEHIND: Rgb = Rgb(196, 206, 222);
pub const BOOM: Rgb = Rgb(236, 168, 16);
pub const ROPE: Rgb = Rgb(40, 40, 40);
pub const HOOK: Rgb = Rgb(24, 72, 204);
pub const TIP: Rgb = Rgb(120, 52, 0);
pub const GOAL: Rgb = Rgb(0, 150, 64);
pub const START: Rgb = Rgb(128, 128, 128);
pub const PATH: Rgb = Rgb(120, 164, 232);
/// What collided, in the frame of the collision.
pub const COLLISION: Rgb = Rgb(224, 0, 0);
const TEXT: Rgb = Rgb(20, 20, 20);
const FRAME: Rgb = Rgb(170, 170, 170);

/// Every colour a crane frame paints in flat areas (the GIF palette keeps them exact).
pub const COLOURS: [Rgb; 15] = [
    BACKGROUND,
    GROUND,
    TURRET,
    WALL,
    WALL_BEHIND,
    BOOM,
    ROPE,
    HOOK,
    TIP,
    GOAL,
    START,
    PATH,
    COLLISION,
    TEXT,
    FRAME,
];

/// The state of one step, as the environment reports it (the numbers `--trace` writes).
#[derive(Clone, Debug, PartialEq)]
pub struct CraneFrame {
    pub step: u32,
    pub q: Joints,
    pub v: Joints,
    pub pivot: Point,
    pub tip: Point,
    pub hook: Point,
    pub distance: f64,
    pub reward: f64,
    /// Sum of rewards up to and including this step.
    pub ret: f64,
    pub events: Vec<String>,
}

impl CraneFrame {
    /// The environment's state after `step` steps (0 right after reset).
    pub fn capture(env: &Crane, step: u32, reward: f64, ret: f64, events: &[String]) -> Self {
        CraneFrame {
            step,
            q: env.joints(),
            v: env.joint_velocities(),
            pivot: [0.0, 0.0, env.config().pivot_height],
            tip: env.tip(),
            hook: env.hook(),
            distance: env.distance(),
            reward,
            ret,
            events: events.to_vec(),
        }
    }
}

/// A fixed obstacle as drawn.
#[derive(Clone, Debug, PartialEq)]
enum Solid {
    Ground,
    /// A vertical cylinder on the slew axis.
    Turret {
        radius: f64,
        height: f64,
    },
    /// A box turned about z: its corners in x–y (counter-clockwise) and its z range.
    Block {
        corners: [[f64; 2]; 4],
        z: [f64; 2],
    },
}

#[derive(Clone, Debug, PartialEq)]
struct Obstacle {
    name: String,
    solid: Solid,
}

/// One recorded crane episode: the scene and every step.
#[derive(Clone, Debug, PartialEq)]
pub struct CraneRecording {
    obstacles: Vec<Obstacle>,
    goal: Point,
    success_distance: f64,
    boom_radius: f64,
    hook_radius: f64,
    max_steps: u32,
    pub dt_s: f64,
    pub frames: Vec<CraneFrame>,
}

fn solid(c: &Collider) -> Option<Solid> {
    let shape = c.shape();
    let pose = c.position();
    if shape.as_halfspace().is_some() {
        return Some(Solid::Ground);
    }
    if let Some(cyl) = shape.as_cylinder() {
        return Some(Solid::Turret {
            radius: f64::from(cyl.radius),
            height: f64::from(pose.translation.z + cyl.half_height),
        });
    }
    let cub = shape.as_cuboid()?;
    let h = cub.half_extents;
    let corner = |sx: f32, sy: f32| {
        let p = pose.transform_point(Vector::new(sx * h.x, sy * h.y, 0.0));
        [f64::from(p.x), f64::from(p.y)]
    };
    let z = pose.translation.z;
    Some(Solid::Block {
        corners: [
            corner(-1.0, -1.0),
            corner(1.0, -1.0),
            corner(1.0, 1.0),
            corner(-1.0, 1.0),
        ],
        z: [f64::from(z - h.z), f64::from(z + h.z)],
    })
}

impl CraneRecording {
    /// Starts a recording right after `reset`: the scene and the step-0 frame.
    pub fn new(env: &Crane) -> Self {
        let w = env.world();
        let obstacles = (0..w.obstacle_count())
            .filter_map(|i| {
                let s = solid(w.obstacle_collider(i)?)?;
                Some(Obstacle {
                    name: w.obstacle_name(i).to_string(),
                    solid: s,
                })
            })
            .collect();
        let cfg = env.config();
        CraneRecording {
            obstacles,
            goal: env.goal(),
            success_distance: cfg.reward.success_distance,
            boom_radius: cfg.boom_radius,
            hook_radius: cfg.hook_radius,
            max_steps: cfg.max_steps,
            dt_s: cfg.dt_s,
            frames: vec![CraneFrame::capture(env, 0, 0.0, 0.0, &[])],
        }
    }

    /// Adds the frame of the step just taken.
    pub fn record(&mut self, env: &Crane, reward: f64, events: &[String]) {
        let (step, ret) = self
            .frames
            .last()
            .map_or((1, reward), |f| (f.step + 1, f.ret + reward));
        self.frames
            .push(CraneFrame::capture(env, step, reward, ret, events));
    }

    /// The frame of recorded step `k` (clamped to the last), with the hook's path so far.
    pub fn scene(&self, k: usize) -> Scene {
        let k = k.min(self.frames.len().saturating_sub(1));
        let mut s = Scene::new(WIDTH, HEIGHT, BACKGROUND);
        let Some(f) = self.frames.get(k) else {
            return s;
        };
        let hit = Collided::from_events(&f.events);
        self.draw_top(&mut s, f, &hit, k);
        self.draw_side(&mut s, f, &hit, k);
        self.caption(&mut s, f);
        s
    }
}

/// Which parts and obstacles touched in a frame (`collision:<part>-<obstacle>` events).
struct Collided {
    parts: Vec<String>,
    obstacles: Vec<String>,
}

impl Collided {
    fn from_events(events: &[String]) -> Self {
        let mut c = Collided {
            parts: Vec::new(),
            obstacles: Vec::new(),
        };
        for e in events {
            if let Some((part, obstacle)) =
                e.strip_prefix("collision:").and_then(|x| x.split_once('-'))
            {
                c.parts.push(part.to_string());
                c.obstacles.push(obstacle.to_string());
            }
        }
        c
    }

    /// A moving part is red when it touched, or was touched (the hook hits the boom).
    fn colour(&self, part: &str, normal: Rgb) -> Rgb {
        if self.parts.iter().chain(&self.obstacles).any(|p| p == part) {
            COLLISION
        } else {
            normal
        }
    }

    fn obstacle(&self, name: &str) -> bool {
        self.obstacles.iter().any(|o| o == name)
    }
}

/// Pixel of world point `(x, y)` in the top view.
pub fn top_px(x: f64, y: f64) -> (f32, f32) {
    let s = f64::from(VIEW_PX) / (2.0 * TOP_HALF_SPAN_M);
    (
        TOP_LEFT + ((x + TOP_HALF_SPAN_M) * s) as f32,
        VIEW_TOP + ((TOP_HALF_SPAN_M - y) * s) as f32,
    )
}

/// Pixel of `(r, z)` in the side view, r the horizontal distance along the boom's azimuth.
pub fn side_px(r: f64, z: f64) -> (f32, f32) {
    let s = f64::from(VIEW_PX) / SIDE_SPAN_M;
    (
        SIDE_LEFT + ((r - SIDE_R_MIN_M) * s) as f32,
        VIEW_TOP + ((SIDE_Z_MAX_M - z) * s) as f32,
    )
}

fn top_scale() -> f32 {
    VIEW_PX / (2.0 * TOP_HALF_SPAN_M) as f32
}

fn side_scale() -> f32 {
    VIEW_PX / SIDE_SPAN_M as f32
}

/// Horizontal distance of `p` along the unit azimuth `u`.
fn along(p: &Point, u: [f64; 2]) -> f64 {
    p[0] * u[0] + p[1] * u[1]
}

/// Where the vertical plane through the slew axis along `u` cuts a convex polygon: the
/// interval of r (Liang–Barsky against each edge's half-plane), if any.
fn cut(corners: &[[f64; 2]; 4], u: [f64; 2]) -> Option<[f64; 2]> {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for i in 0..4 {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        // Inside is left of a→b (counter-clockwise corners): n·(p - a) ≥ 0 with n = perp(b - a).
        let n = [-(b[1] - a[1]), b[0] - a[0]];
        let at0 = -(n[0] * a[0] + n[1] * a[1]);
        let rate = n[0] * u[0] + n[1] * u[1];
        if rate.abs() < 1e-12 {
            if at0 < 0.0 {
                return None;
            }
        } else if rate > 0.0 {
            lo = lo.max(-at0 / rate);
        } else {
            hi = hi.min(-at0 / rate);
        }
    }
    (lo < hi).then_some([lo, hi])
}

impl CraneRecording {
    fn draw_top(&self, s: &mut Scene, f: &CraneFrame, hit: &Collided, k: usize) {
        // A 1 px line on pixel centres covers whole pixels: no blended edge.
        s.rect(
            TOP_LEFT - 0.5,
            VIEW_TOP - 0.5,
            VIEW_PX,
            VIEW_PX,
            None,
            Some((FRAME, 1.0)),
        );
        s.text((TOP_LEFT, 20.0), 14.0, TEXT, "top view (x right, y up)");
        for o in &self.obstacles {
            let red = hit.obstacle(&o.name);
            match &o.solid {
                Solid::Ground if red => s.rect(
                    TOP_LEFT,
                    VIEW_TOP,
                    VIEW_PX,
                    VIEW_PX,
                    None,
                    Some((COLLISION, 4.0)),
                ),
                Solid::Ground => {}
                Solid::Turret { radius, .. } => s.circle(
                    top_px(0.0, 0.0),
                    (*radius as f32) * top_scale(),
                    Some(if red { COLLISION } else { TURRET }),
                    None,
                ),
                Solid::Block { corners, .. } => {
                    let pts: Vec<_> = corners.iter().map(|c| top_px(c[0], c[1])).collect();
                    s.polygon(&pts, Some(if red { COLLISION } else { WALL }), None);
                }
            }
        }
        let path: Vec<_> = self.frames[..=k]
            .iter()
            .map(|g| top_px(g.hook[0], g.hook[1]))
            .collect();
        s.polyline(&path, PATH, 1.5);
        let start = self.frames[0].hook;
        let (sx, sy) = top_px(start[0], start[1]);
        s.rect(sx - 4.0, sy - 4.0, 8.0, 8.0, None, Some((START, 1.5)));
        let g = top_px(self.goal[0], self.goal[1]);
        s.circle(
            g,
            (self.success_distance as f32) * top_scale(),
            None,
            Some((GOAL, 1.5)),
        );
        s.circle(g, 2.0, Some(GOAL), None);
        let (pivot, tip, hook) = (
            top_px(f.pivot[0], f.pivot[1]),
            top_px(f.tip[0], f.tip[1]),
            top_px(f.hook[0], f.hook[1]),
        );
        let boom_w = (2.0 * self.boom_radius) as f32 * top_scale();
        s.line(pivot, tip, hit.colour("boom", BOOM), boom_w);
        s.line(tip, hook, hit.colour("rope", ROPE), 1.5);
        s.circle(
            hook,
            (self.hook_radius as f32) * top_scale(),
            Some(hit.colour("hook", HOOK)),
            None,
        );
        s.circle(tip, 2.0, Some(TIP), None);
    }

    fn draw_side(&self, s: &mut Scene, f: &CraneFrame, hit: &Collided, k: usize) {
        // A 1 px line on pixel centres covers whole pixels: no blended edge.
        s.rect(
            SIDE_LEFT - 0.5,
            VIEW_TOP - 0.5,
            VIEW_PX,
            VIEW_PX,
            None,
            Some((FRAME, 1.0)),
        );
        s.text(
            (SIDE_LEFT, 20.0),
            14.0,
            TEXT,
            "side view (distance from slew axis, z up)",
        );
        let u = [f.q[0].cos(), f.q[0].sin()];
        let (x0, _) = side_px(SIDE_R_MIN_M, 0.0);
        let (_, z0) = side_px(0.0, 0.0);
        let ground_red = hit.obstacle("ground");
        self.draw_side_obstacles(s, u, hit);
        s.rect(
            x0,
            z0,
            VIEW_PX,
            VIEW_TOP + VIEW_PX - z0,
            Some(if ground_red { COLLISION } else { GROUND }),
            None,
        );
        self.draw_side_motion(s, f, hit, k, u);
    }

    /// The obstacles in the side view: what lies behind the boom's plane first, then the cuts
    /// through it, so that what the plane meets is on top.
    fn draw_side_obstacles(&self, s: &mut Scene, u: [f64; 2], hit: &Collided) {
        for pass in [false, true] {
            for o in &self.obstacles {
                let red = hit.obstacle(&o.name);
                match &o.solid {
                    Solid::Ground => {}
                    Solid::Turret { radius, height } => {
                        if pass {
                            let (a, b) = (side_px(-radius, *height), side_px(*radius, 0.0));
                            let colour = if red { COLLISION } else { TURRET };
                            s.rect(a.0, a.1, b.0 - a.0, b.1 - a.1, Some(colour), None);
                        }
                    }
                    Solid::Block { corners, z } => {
                        let span = if pass {
                            cut(corners, u)
                        } else {
                            let r: Vec<f64> =
                                corners.iter().map(|c| c[0] * u[0] + c[1] * u[1]).collect();
                            Some([
                                r.iter().copied().fold(f64::INFINITY, f64::min),
                                r.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                            ])
                        };
                        // Only what falls inside the view's r range is drawn.
                        let Some([r0, r1]) = span
                            .map(|[a, b]| [a.max(SIDE_R_MIN_M), b.min(SIDE_R_MIN_M + SIDE_SPAN_M)])
                            .filter(|[a, b]| a < b)
                        else {
                            continue;
                        };
                        let colour = match (red, pass) {
                            (true, _) => COLLISION,
                            (false, true) => WALL,
                            (false, false) => WALL_BEHIND,
                        };
                        let (a, b) = (side_px(r0, z[1]), side_px(r1, z[0]));
                        s.rect(a.0, a.1, b.0 - a.0, b.1 - a.1, Some(colour), None);
                    }
                }
            }
        }
    }

    /// The hook's path so far, the start, the goal and the crane, in the side view.
    fn draw_side_motion(
        &self,
        s: &mut Scene,
        f: &CraneFrame,
        hit: &Collided,
        k: usize,
        u: [f64; 2],
    ) {
        let radial = |p: &Point| side_px(p[0].hypot(p[1]), p[2]);
        let path: Vec<_> = self.frames[..=k].iter().map(|g| radial(&g.hook)).collect();
        s.polyline(&path, PATH, 1.5);
        let (sx, sy) = radial(&self.frames[0].hook);
        s.rect(sx - 4.0, sy - 4.0, 8.0, 8.0, None, Some((START, 1.5)));
        let g = radial(&self.goal);
        s.circle(
            g,
            (self.success_distance as f32) * side_scale(),
            None,
            Some((GOAL, 1.5)),
        );
        s.circle(g, 2.0, Some(GOAL), None);
        let onto = |p: &Point| side_px(along(p, u), p[2]);
        let (pivot, tip, hook) = (onto(&f.pivot), onto(&f.tip), onto(&f.hook));
        let boom_w = (2.0 * self.boom_radius) as f32 * side_scale();
        s.line(pivot, tip, hit.colour("boom", BOOM), boom_w);
        s.line(tip, hook, hit.colour("rope", ROPE), 1.5);
        s.circle(
            hook,
            (self.hook_radius as f32) * side_scale(),
            Some(hit.colour("hook", HOOK)),
            None,
        );
        s.circle(tip, 2.5, Some(TIP), None);
    }

    fn caption(&self, s: &mut Scene, f: &CraneFrame) {
        let y = VIEW_TOP + VIEW_PX + 24.0;
        let mut line = format!(
            "step {:>4}/{}  t {:6.2} s  reward {:+8.3}  return {:+9.2}",
            f.step,
            self.max_steps,
            f64::from(f.step) * self.dt_s,
            f.reward,
            f.ret
        );
        let _ = write!(line, "  distance to goal {:.3} m", f.distance);
        s.text((TOP_LEFT, y), 15.0, TEXT, &line);
        let q = f.q;
        let joints = format!(
            "slew {:+7.1}°  luff {:5.1}°  telescope {:.3} m  hoist {:.3} m",
            q[0].to_degrees(),
            q[1].to_degrees(),
            q[2],
            q[3]
        );
        s.text((TOP_LEFT, y + 21.0), 15.0, TEXT, &joints);
        if !f.events.is_empty() {
            let colour = if f.events.iter().any(|e| e.starts_with("collision:")) {
                COLLISION
            } else if f.events.iter().any(|e| e == "success") {
                GOAL
            } else {
                TEXT
            };
            s.text((TOP_LEFT, y + 42.0), 15.0, colour, &f.events.join("  "));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, ResetOptions};
    use crate::render::raster::{pixel, rasterise};

    /// Centre of the pixels painted exactly `colour` inside the rectangle `[x0, x1) × [y0, y1)`.
    fn centroid(s: &Scene, colour: Rgb, x0: f32, x1: f32) -> (f32, f32) {
        let pm = rasterise(s).unwrap();
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
        for y in 0..pm.height() {
            for x in x0 as u32..x1 as u32 {
                if pixel(&pm, x, y) == Some(colour) {
                    sx += x as f32 + 0.5;
                    sy += y as f32 + 0.5;
                    n += 1.0;
                }
            }
        }
        assert!(n > 0.0, "no pixel of {colour:?}");
        (sx / n, sy / n)
    }

    fn near(got: (f32, f32), want: (f32, f32), what: &str) {
        let d = (got.0 - want.0).hypot(got.1 - want.1);
        assert!(
            d <= 1.5,
            "{what}: drawn at {got:?}, projects to {want:?} ({d:.2} px off)"
        );
    }

    fn pinned(start: [f64; 4], goal: [f64; 3]) -> Crane {
        let mut env = Crane::new(crate::env::crane::CraneConfig::default()).unwrap();
        let mut o = ResetOptions::default();
        o.values.insert("start".into(), start.to_vec());
        o.values.insert("goal".into(), goal.to_vec());
        env.reset(Some(1), &o).unwrap();
        env
    }

    #[test]
    fn hook_tip_and_goal_are_drawn_where_their_coordinates_project() {
        let mut env = pinned([-0.6, 0.4, 1.0, 1.2], [0.3, 3.2, 0.5]);
        let mut rec = CraneRecording::new(&env);
        for _ in 0..5 {
            let step = env.step(&[0.5, 0.2, 0.3, -0.4]).unwrap();
            rec.record(&env, step.reward, &step.info.events);
        }
        let f = rec.frames.last().unwrap().clone();
        let s = rec.scene(5);
        let top = (TOP_LEFT, TOP_LEFT + VIEW_PX);
        let side = (SIDE_LEFT, SIDE_LEFT + VIEW_PX);
        near(
            centroid(&s, HOOK, top.0, top.1),
            top_px(f.hook[0], f.hook[1]),
            "hook, top",
        );
        near(
            centroid(&s, TIP, top.0, top.1),
            top_px(f.tip[0], f.tip[1]),
            "tip, top",
        );
        let g = env.goal();
        near(
            centroid(&s, GOAL, top.0, top.1),
            top_px(g[0], g[1]),
            "goal, top",
        );
        let u = [f.q[0].cos(), f.q[0].sin()];
        // The tip's horizontal distance is (L0 + q2) cos q1, straight from the spec's formula.
        let radius = (2.0 + f.q[2]) * f.q[1].cos();
        assert!((along(&f.tip, u) - radius).abs() < 1e-9);
        near(
            centroid(&s, TIP, side.0, side.1),
            side_px(radius, f.tip[2]),
            "tip, side",
        );
        near(
            centroid(&s, HOOK, side.0, side.1),
            side_px(radius, f.tip[2] - f.q[3]),
            "hook, side",
        );
        near(
            centroid(&s, GOAL, side.0, side.1),
            side_px(g[0].hypot(g[1]), g[2]),
            "goal, side",
        );
    }

    #[test]
    fn a_collision_frame_shows_the_collision_colour() {
        // Hoisting down at full speed from 0.5 m above the floor puts the hook on the ground.
        let mut env = pinned([-0.6, 0.3, 1.0, 1.5], [0.0, 3.0, 0.5]);
        let mut rec = CraneRecording::new(&env);
        loop {
            let step = env.step(&[0.0, 0.0, 0.0, 1.0]).unwrap();
            rec.record(&env, step.reward, &step.info.events);
            if step.done() {
                assert_eq!(step.info.events, ["collision:hook-ground"]);
                break;
            }
        }
        let red = |k: usize| {
            let pm = rasterise(&rec.scene(k)).unwrap();
            pm.pixels()
                .iter()
                .filter(|p| Rgb(p.red(), p.green(), p.blue()) == COLLISION)
                .count()
        };
        assert_eq!(red(0), 0, "no red before the collision");
        assert!(
            red(rec.frames.len() - 1) > 1000,
            "the ground and the hook turn red"
        );
    }

    #[test]
    fn the_boom_plane_cuts_a_box_where_it_crosses_it() {
        // A 2 × 1 box centred on the x axis from x = 2 to 4.
        let b = [[2.0, -0.5], [4.0, -0.5], [4.0, 0.5], [2.0, 0.5]];
        let [lo, hi] = cut(&b, [1.0, 0.0]).unwrap();
        assert!((lo - 2.0).abs() < 1e-12 && (hi - 4.0).abs() < 1e-12);
        // Along y the plane passes beside it: the line x = 0 misses x ∈ [2, 4].
        assert_eq!(cut(&b, [0.0, 1.0]), None);
        // At 45° the line y = x stays below y = 0.5 only up to x = 0.5, before the box: a miss.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        assert_eq!(cut(&b, [s, s]), None);
        // Behind the axis (r < 0) the line along -x meets the box at r ∈ [-4, -2].
        let [lo, hi] = cut(&b, [-1.0, 0.0]).unwrap();
        assert!((lo + 4.0).abs() < 1e-12 && (hi + 2.0).abs() < 1e-12);
    }
}
