//! The options of Gymnasium's `LunarLander(continuous=True, ...)` constructor.

use serde::Deserialize;

use super::consts::MAX_EPISODE_STEPS;
use crate::env::EnvError;

/// Settings of one lunar environment; `Default` is Gymnasium's `LunarLanderContinuous-v3`.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct LunarConfig {
    /// Vertical gravity, m/s²; Gymnasium asserts -12 < g < 0.
    pub gravity: f64,
    /// Gymnasium's wind: a non-periodic horizontal force on the hull while no leg touches.
    pub enable_wind: bool,
    /// Peak wind force, N (Gymnasium recommends 0..=20).
    pub wind_power: f64,
    /// Peak turbulence torque, N·m (Gymnasium recommends 0..=2).
    pub turbulence_power: f64,
    /// Steps after which an episode is truncated (Gymnasium's TimeLimit: 1000).
    pub max_episode_steps: u32,
}

impl Default for LunarConfig {
    fn default() -> Self {
        LunarConfig {
            gravity: -10.0,
            enable_wind: false,
            wind_power: 15.0,
            turbulence_power: 1.5,
            max_episode_steps: MAX_EPISODE_STEPS,
        }
    }
}

impl LunarConfig {
    /// Refuses settings Gymnasium asserts against. Gymnasium only warns outside the
    /// recommended wind and turbulence ranges; here those are errors too, because an
    /// experiment silently run at wind 200 costs more than a rejected config.
    pub fn validate(&self) -> Result<(), EnvError> {
        let bad = |msg: String| Err(EnvError::Config(msg));
        if !(self.gravity > -12.0 && self.gravity < 0.0) {
            return bad(format!(
                "gravity = {} must lie strictly between -12 and 0",
                self.gravity
            ));
        }
        if !(0.0..=20.0).contains(&self.wind_power) {
            return bad(format!(
                "wind_power = {} must lie in [0, 20]",
                self.wind_power
            ));
        }
        if !(0.0..=2.0).contains(&self.turbulence_power) {
            return bad(format!(
                "turbulence_power = {} must lie in [0, 2]",
                self.turbulence_power
            ));
        }
        if self.max_episode_steps == 0 {
            return bad("max_episode_steps must be at least 1".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_gymnasium_and_valid() {
        let c = LunarConfig::default();
        assert_eq!(c.gravity, -10.0);
        assert_eq!(c.max_episode_steps, 1000);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn lunar_config_refuses_out_of_range_and_unknown_fields() {
        for g in [0.0, -12.0, 1.0, f64::NAN] {
            let c = LunarConfig {
                gravity: g,
                ..Default::default()
            };
            assert!(c.validate().is_err(), "gravity {g}");
        }
        let c = LunarConfig {
            wind_power: 25.0,
            ..Default::default()
        };
        assert!(c.validate().is_err());
        let c: LunarConfig = toml::from_str("enable_wind = true\nwind_power = 5.0").unwrap();
        assert!(c.enable_wind && c.wind_power == 5.0 && c.gravity == -10.0);
        assert!(toml::from_str::<LunarConfig>("wind = 3.0").is_err());
    }
}
