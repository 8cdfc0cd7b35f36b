//! Gymnasium's scripted `heuristic` for the lander (the fidelity yardstick: it scores 280 on
//! Box2D).

/// Gymnasium's `heuristic(env, s)` for the continuous lander: steer the angle towards the
/// pad, hover at a height proportional to the horizontal offset, and once a leg touches only
/// brake the fall.
pub fn heuristic(s: &[f32]) -> [f32; 2] {
    let s: [f64; 8] = std::array::from_fn(|i| s.get(i).copied().unwrap_or(0.0) as f64);
    // Point towards the centre, but never more than 0.4 rad (22°).
    let angle_targ = (s[0] * 0.5 + s[2] * 1.0).clamp(-0.4, 0.4);
    let hover_targ = 0.55 * s[0].abs();
    let mut angle_todo = (angle_targ - s[4]) * 0.5 - s[5] * 1.0;
    let mut hover_todo = (hover_targ - s[1]) * 0.5 - s[3] * 0.5;
    if s[6] != 0.0 || s[7] != 0.0 {
        angle_todo = 0.0;
        hover_todo = -s[3] * 0.5;
    }
    [
        (hover_todo * 20.0 - 1.0).clamp(-1.0, 1.0) as f32,
        (-angle_todo * 20.0).clamp(-1.0, 1.0) as f32,
    ]
}
