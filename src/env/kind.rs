//! The environments by id, and what the rest of the program asks of one without naming it:
//! its action components, whether its episodes end in success or collision, its built-in
//! controller, whether a reset can pin the start and the goal. Configs resolve `[env] id`
//! against [`KINDS`]; the report, the tuner and `play` look kinds up here.

/// One environment kind.
#[derive(Debug, PartialEq, Eq)]
pub struct Kind {
    /// The config's `[env] id`.
    pub id: &'static str,
    /// Its action components, in order (action files, traces, the report's histograms).
    pub action_names: &'static [&'static str],
    /// Whether its episodes end in success or collision, which it reports as rates (the
    /// crane); otherwise they are scored by their return alone (the lander).
    pub reports_success: bool,
    /// The built-in controller `play --policy NAME` runs on it.
    pub controller: &'static str,
    /// Whether its reset takes `start` and `goal` options (`play --start`, `--goal`).
    pub pins_start_and_goal: bool,
}

/// LunarLanderContinuous.
pub const LUNAR: Kind = Kind {
    id: "lunar",
    action_names: &super::lunar::ACTION_NAMES,
    reports_success: false,
    controller: "heuristic",
    pins_start_and_goal: false,
};

/// The mini-crane.
pub const CRANE: Kind = Kind {
    id: "crane",
    action_names: &super::crane::ACTION_NAMES,
    reports_success: true,
    controller: "scripted",
    pins_start_and_goal: true,
};

/// Every environment a config may name.
pub const KINDS: &[Kind] = &[LUNAR, CRANE];

/// The kind with that id.
pub fn kind(id: &str) -> Option<&'static Kind> {
    KINDS.iter().find(|k| k.id == id)
}

/// Whether the environment of that id reports success and collision rates (the crane's
/// Table 6) rather than a return alone (the lander's Table 5); an unknown id does not.
pub fn reports_success(id: &str) -> bool {
    kind(id).is_some_and(|k| k.reports_success)
}

/// The ids, for messages: "lunar, crane".
pub fn ids() -> String {
    KINDS.iter().map(|k| k.id).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each kind's id is the one its environment answers to, and its action names are as many
    /// as its actions.
    #[test]
    fn kinds_match_their_environments() {
        use crate::env::Env;
        let lunar = crate::env::lunar::LunarLander::new(Default::default()).unwrap();
        let crane = crate::env::crane::Crane::new(Default::default()).unwrap();
        for (k, env) in [(&LUNAR, &lunar as &dyn Env), (&CRANE, &crane as &dyn Env)] {
            assert_eq!(env.id(), k.id);
            assert_eq!(env.action_space().dim(), k.action_names.len());
            assert_eq!(kind(k.id), Some(k));
        }
        assert_eq!(kind("pendulum"), None);
        assert_eq!(ids(), "lunar, crane");
    }
}
