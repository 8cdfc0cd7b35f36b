//! A reset that fails ends the previous episode in both environments (play relies on it: a
//! refused --goal must not let the last episode run on).

use crane_rl::env::crane::{Crane, CraneConfig};
use crane_rl::env::lunar::{LunarConfig, LunarLander};
use crane_rl::env::{Env, EnvError, ResetOptions};

fn option(name: &str, values: &[f64]) -> ResetOptions {
    let mut o = ResetOptions::default();
    o.values.insert(name.into(), values.to_vec());
    o
}

#[test]
fn a_refused_reset_leaves_no_episode_running() {
    let mut crane = Crane::new(CraneConfig::default()).unwrap();
    for bad in [option("goal", &[9.0, 0.0, 0.5]), option("wind", &[1.0])] {
        crane.reset(Some(0), &ResetOptions::default()).unwrap();
        crane.step(&[0.0; 4]).unwrap();
        assert!(crane.reset(Some(1), &bad).is_err());
        assert_eq!(crane.step(&[0.0; 4]).unwrap_err(), EnvError::NotReset);
    }
    let mut lunar = LunarLander::new(LunarConfig::default()).unwrap();
    lunar.reset(Some(0), &ResetOptions::default()).unwrap();
    lunar.step(&[0.0; 2]).unwrap();
    assert!(lunar.reset(Some(1), &option("start", &[0.0])).is_err());
    assert_eq!(lunar.step(&[0.0; 2]).unwrap_err(), EnvError::NotReset);
}
