//! What the replay tests check a recording holds: the commands the loop applied, and axis 0's state in
//! every recorded cycle.

use sead::rt::supervisor::State;
use sead::service::replay::Recorded;

/// Every command kind in `wanted` (`Retune`, `Mode`, ...) was applied during the recording.
pub fn assert_applied(rec: &Recorded, wanted: &[&str]) {
    let kinds: Vec<String> = rec
        .applied
        .values()
        .map(|a| format!("{:?}", a.envelope.command))
        .collect();
    for want in wanted {
        assert!(
            kinds.iter().any(|k| k.starts_with(want)),
            "{want} in {kinds:?}"
        );
    }
}

/// Axis 0's state in every recorded cycle, in order.
pub fn axis0_states(rec: &Recorded) -> Vec<State> {
    rec.cycles
        .values()
        .filter_map(|c| c[0])
        .map(|r| r.state)
        .collect()
}
