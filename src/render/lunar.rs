//! LunarLander as Gymnasium's `render()` draws it: the 600 × 400 viewport at 30 px/m, black
//! sky over the white moon, the helipad's flags, the hull and legs in Gymnasium's colours, and
//! the engines' exhaust particles (Gymnasium's `_create_particle`, flown ballistically here
//! and stopped by the terrain). Legs touching the moon are drawn green, and a small caption
//! gives the step and return; neither is in Gymnasium.

use super::scene::{Rgb, Scene};
use crate::env::lunar::consts::{
    CHUNKS, H, HELIPAD_Y, LANDER_POLY_PX, LEG_H_PX, LEG_W_PX, MAIN_ENGINE_POWER,
    MAIN_ENGINE_Y_LOCATION_PX, SCALE, SIDE_ENGINE_AWAY_PX, SIDE_ENGINE_HEIGHT_PX,
    SIDE_ENGINE_POWER, SIDE_ENGINE_X_PX, VIEWPORT_H_PX, VIEWPORT_W_PX, W,
};
use crate::env::lunar::{LanderView, LunarLander};

pub const WIDTH: u32 = VIEWPORT_W_PX as u32;
pub const HEIGHT: u32 = VIEWPORT_H_PX as u32;

pub const MOON: Rgb = Rgb(255, 255, 255);
pub const SKY: Rgb = Rgb(0, 0, 0);
/// Gymnasium's `color1` and `color2` of the lander and its legs.
pub const HULL: Rgb = Rgb(128, 102, 230);
pub const HULL_EDGE: Rgb = Rgb(77, 77, 128);
pub const LEG_TOUCHING: Rgb = Rgb(90, 200, 110);
pub const FLAG: Rgb = Rgb(204, 204, 0);
const PATH: Rgb = Rgb(120, 164, 232);
const CAPTION: Rgb = Rgb(220, 220, 220);

pub const COLOURS: [Rgb; 8] = [
    MOON,
    SKY,
    HULL,
    HULL_EDGE,
    LEG_TOUCHING,
    FLAG,
    PATH,
    CAPTION,
];

/// Gymnasium's particles: circles of radius 2 px, density 3.5 (main) or 0.7 (side).
const PARTICLE_RADIUS_M: f64 = 2.0 / SCALE;
const MAIN_PARTICLE_DENSITY: f64 = 3.5;
const SIDE_PARTICLE_DENSITY: f64 = 0.7;
/// Gymnasium's `render` takes 0.15 off each particle's time to live per frame.
const TTL_PER_FRAME: f64 = 0.15;
const DT_S: f64 = 1.0 / 50.0;
const GRAVITY_M_S2: f64 = -10.0;

/// One step as the environment reports it (the numbers `--trace` writes) and as it looks.
#[derive(Clone, Debug, PartialEq)]
pub struct LunarFrame {
    pub step: u32,
    pub action: [f32; 2],
    pub obs: Vec<f32>,
    pub reward: f64,
    /// Sum of rewards up to and including this step.
    pub ret: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub view: LanderView,
    /// `landed`, `crashed`, ... on the last step.
    pub outcome: Option<&'static str>,
}

/// One recorded LunarLander episode.
#[derive(Clone, Debug, PartialEq)]
pub struct LunarRecording {
    pub frames: Vec<LunarFrame>,
}

impl LunarRecording {
    /// Starts a recording right after `reset` with its observation.
    pub fn new(env: &LunarLander, obs: &[f32]) -> Option<Self> {
        Some(LunarRecording {
            frames: vec![LunarFrame {
                step: 0,
                action: [0.0; 2],
                obs: obs.to_vec(),
                reward: 0.0,
                ret: 0.0,
                terminated: false,
                truncated: false,
                view: env.view()?,
                outcome: None,
            }],
        })
    }

    /// Adds the step just taken.
    pub fn record(&mut self, env: &LunarLander, action: [f32; 2], step: &crate::env::Step) {
        let Some(view) = env.view() else { return };
        let (n, ret) = self
            .frames
            .last()
            .map_or((1, step.reward), |f| (f.step + 1, f.ret + step.reward));
        self.frames.push(LunarFrame {
            step: n,
            action,
            obs: step.obs.clone(),
            reward: step.reward,
            ret,
            terminated: step.terminated,
            truncated: step.truncated,
            view,
            outcome: env.outcome().filter(|_| step.done()).map(|o| o.name()),
        });
    }

    /// The scenes of steps `keep` (ascending), particles flown through every step between.
    pub fn scenes(&self, keep: &[usize]) -> Vec<Scene> {
        let mut particles: Vec<Particle> = Vec::new();
        let mut out = Vec::with_capacity(keep.len());
        let mut next = keep.iter().peekable();
        for (k, f) in self.frames.iter().enumerate() {
            if k > 0 {
                spawn(&mut particles, &self.frames[k - 1].view, &f.view);
                fly(&mut particles, &f.view.terrain_y);
            }
            if next.peek() == Some(&&k) {
                next.next();
                let mut s = background(&f.view);
                for p in &particles {
                    s.circle(
                        px(p.pos),
                        (PARTICLE_RADIUS_M * SCALE) as f32,
                        Some(p.colour()),
                        None,
                    );
                }
                lander(&mut s, &f.view);
                flags(&mut s);
                caption(&mut s, f);
                out.push(s);
            }
        }
        out
    }

    /// The whole episode in one picture: the last frame, the hull's path and a faint
    /// outline of the hull every `every` steps (at most about a dozen outlines).
    pub fn still(&self, every: usize) -> Scene {
        let every = every.max(self.frames.len().div_ceil(12));
        let Some(last) = self.frames.last() else {
            return Scene::new(WIDTH, HEIGHT, SKY);
        };
        let mut s = background(&last.view);
        let path: Vec<_> = self.frames.iter().map(|f| px(f.view.hull.0)).collect();
        s.polyline(&path, PATH, 1.0);
        for f in self.frames.iter().step_by(every) {
            let pts = hull_points(&f.view);
            s.polygon(&pts, None, Some((PATH, 1.0)));
        }
        lander(&mut s, &last.view);
        flags(&mut s);
        caption(&mut s, last);
        s
    }
}

/// Gymnasium's screen: x right, y up from the bottom edge.
pub fn px(p: [f64; 2]) -> (f32, f32) {
    ((p[0] * SCALE) as f32, (VIEWPORT_H_PX - p[1] * SCALE) as f32)
}

fn rotate(p: [f64; 2], angle: f64) -> [f64; 2] {
    let (s, c) = angle.sin_cos();
    [c * p[0] - s * p[1], s * p[0] + c * p[1]]
}

fn chunk_x(i: usize) -> f64 {
    W / (CHUNKS - 1) as f64 * i as f64
}

fn background(v: &LanderView) -> Scene {
    let mut s = Scene::new(WIDTH, HEIGHT, MOON);
    for i in 0..v.terrain_y.len().saturating_sub(1) {
        let (x0, x1) = (chunk_x(i), chunk_x(i + 1));
        let poly = [
            px([x0, v.terrain_y[i]]),
            px([x1, v.terrain_y[i + 1]]),
            px([x1, H]),
            px([x0, H]),
        ];
        s.polygon(&poly, Some(SKY), Some((SKY, 1.0)));
    }
    s
}

fn hull_points(v: &LanderView) -> Vec<(f32, f32)> {
    let ([x, y], angle) = v.hull;
    LANDER_POLY_PX
        .iter()
        .map(|&(a, b)| {
            let r = rotate([a / SCALE, b / SCALE], angle);
            px([x + r[0], y + r[1]])
        })
        .collect()
}

fn lander(s: &mut Scene, v: &LanderView) {
    for (i, ([x, y], angle)) in v.legs.iter().enumerate() {
        let (w, h) = (LEG_W_PX / SCALE, LEG_H_PX / SCALE);
        let pts: Vec<_> = [[-w, -h], [w, -h], [w, h], [-w, h]]
            .iter()
            .map(|&c| {
                let r = rotate(c, *angle);
                px([x + r[0], y + r[1]])
            })
            .collect();
        let fill = if v.leg_contact[i] { LEG_TOUCHING } else { HULL };
        s.polygon(&pts, Some(fill), Some((HULL_EDGE, 1.0)));
    }
    s.polygon(&hull_points(v), Some(HULL), Some((HULL_EDGE, 1.0)));
}

fn flags(s: &mut Scene) {
    let half = CHUNKS / 2;
    for x in [chunk_x(half - 1), chunk_x(half + 1)] {
        let (fx, y1) = px([x, HELIPAD_Y]);
        let y2 = y1 - 50.0;
        s.line((fx, y1), (fx, y2), MOON, 1.0);
        s.polygon(
            &[(fx, y2), (fx, y2 + 10.0), (fx + 25.0, y2 + 5.0)],
            Some(FLAG),
            None,
        );
    }
}

fn caption(s: &mut Scene, f: &LunarFrame) {
    let mut text = format!("step {:>4}  return {:+8.2}", f.step, f.ret);
    if let Some(o) = f.outcome {
        text.push_str("  ");
        text.push_str(o);
    }
    s.text((8.0, 16.0), 12.0, CAPTION, &text);
}

#[derive(Clone, Debug)]
struct Particle {
    pos: [f64; 2],
    vel: [f64; 2],
    ttl: f64,
}

impl Particle {
    /// Gymnasium's fading: `(max(0.2, 0.15 + ttl), max(0.2, 0.5 ttl), max(0.2, 0.5 ttl))`.
    fn colour(&self) -> Rgb {
        let c = |x: f64| (x.clamp(0.2, 1.0) * 255.0) as u8;
        Rgb(c(0.15 + self.ttl), c(0.5 * self.ttl), c(0.5 * self.ttl))
    }
}

/// The particles Gymnasium's `step` creates for the engines that fired, at the impulse points
/// without the dispersion (which the view does not carry), pushed by the engines' impulses.
fn spawn(particles: &mut Vec<Particle>, before: &LanderView, after: &LanderView) {
    let ([x, y], angle) = before.hull;
    let tip = [angle.sin(), angle.cos()];
    let side = [-tip[1], tip[0]];
    let area = std::f64::consts::PI * PARTICLE_RADIUS_M * PARTICLE_RADIUS_M;
    let [m_power, s_signed] = after.engines;
    if m_power > 0.0 {
        let reach = MAIN_ENGINE_Y_LOCATION_PX / SCALE;
        let o = [tip[0] * reach, -tip[1] * reach];
        let k = MAIN_ENGINE_POWER * m_power / (MAIN_PARTICLE_DENSITY * area);
        particles.push(Particle {
            pos: [x + o[0], y + o[1]],
            vel: [o[0] * k, o[1] * k],
            ttl: m_power,
        });
    }
    if s_signed != 0.0 {
        let lever = s_signed.signum() * SIDE_ENGINE_AWAY_PX / SCALE;
        let o = [side[0] * lever, -side[1] * lever];
        let k = SIDE_ENGINE_POWER * s_signed.abs() / (SIDE_PARTICLE_DENSITY * area);
        particles.push(Particle {
            pos: [
                x + o[0] - tip[0] * SIDE_ENGINE_X_PX / SCALE,
                y + o[1] + tip[1] * SIDE_ENGINE_HEIGHT_PX / SCALE,
            ],
            vel: [o[0] * k, o[1] * k],
            ttl: s_signed.abs(),
        });
    }
}

/// One step of flight under gravity, then Gymnasium's per-frame fading.
fn fly(particles: &mut Vec<Particle>, terrain_y: &[f64]) {
    for p in particles.iter_mut() {
        p.vel[1] += GRAVITY_M_S2 * DT_S;
        p.pos = [p.pos[0] + p.vel[0] * DT_S, p.pos[1] + p.vel[1] * DT_S];
        let ground = ground_y(terrain_y, p.pos[0]) + PARTICLE_RADIUS_M;
        if p.pos[1] < ground {
            p.pos[1] = ground;
            p.vel = [0.0, 0.0];
        }
        p.ttl -= TTL_PER_FRAME;
    }
    particles.retain(|p| p.ttl >= 0.0);
}

/// Terrain height (m) under x, linear between chunks.
fn ground_y(terrain_y: &[f64], x: f64) -> f64 {
    let step = chunk_x(1);
    let i = ((x / step).floor().max(0.0) as usize).min(terrain_y.len().saturating_sub(2));
    let (Some(a), Some(b)) = (terrain_y.get(i), terrain_y.get(i + 1)) else {
        return 0.0;
    };
    let t = ((x - chunk_x(i)) / step).clamp(0.0, 1.0);
    a + t * (b - a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::lunar::{heuristic, LunarConfig};
    use crate::env::{Env, ResetOptions};
    use crate::render::raster::{pixel, rasterise};

    #[test]
    fn the_lander_flags_and_sky_are_where_gymnasium_draws_them() {
        let mut env = LunarLander::new(LunarConfig::default()).unwrap();
        let mut obs = env.reset(Some(4), &ResetOptions::default()).unwrap();
        let mut rec = LunarRecording::new(&env, &obs).unwrap();
        for _ in 0..30 {
            let a = heuristic(&obs);
            let step = env.step(&a).unwrap();
            rec.record(&env, a, &step);
            obs = step.obs;
        }
        let last = rec.frames.len() - 1;
        let scene = rec.scenes(&[last]).remove(0);
        let pm = rasterise(&scene).unwrap();
        let at = |p: (f32, f32)| pixel(&pm, p.0 as u32, p.1 as u32);
        // The hull origin lies inside the hull polygon.
        let v = &rec.frames[last].view;
        assert_eq!(at(px(v.hull.0)), Some(HULL));
        // Flags: poles at x = 8 m and 12 m (240 and 360 px), pennants 10 px below their tops.
        assert_eq!(at((250.0, 400.0 - 100.0 - 45.0)), Some(FLAG));
        assert_eq!(at((370.0, 400.0 - 100.0 - 45.0)), Some(FLAG));
        // The helipad is at H/4 = 3.33 m: moon just below it, sky high above.
        assert_eq!(at((300.0, 400.0 - 95.0)), Some(MOON));
        assert_eq!(at((590.0, 150.0)), Some(SKY));
    }
}
