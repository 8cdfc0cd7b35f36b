//! Episode-level tests of the crane environment.

use super::*;

#[test]
fn crane_reset_is_reproducible() {
    let mut a = Crane::new(CraneConfig::default()).unwrap();
    let mut b = Crane::new(CraneConfig::default()).unwrap();
    let none = ResetOptions::default();
    assert_eq!(
        a.reset(Some(3), &none).unwrap(),
        b.reset(Some(3), &none).unwrap()
    );
}
