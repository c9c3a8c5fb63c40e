//! Each axis' state and mode changes, as the journal and a recording's `/sead/log` tell them: seen in the
//! telemetry (every sample the fan-out gets, however briefly a change lasted; a change inside samples the
//! loop had to drop, its queue full, is not seen, and the journal says when it dropped), one `Transition`
//! per change. Not on the 1 kHz path.

use crate::control::ModeKind;
use crate::io::actuator::MAX_AXES;
use crate::rt::channels::Sample;
use crate::rt::supervisor::State;

/// One axis' state or mode as it changed in `cycle`; `first` for the first sample seen of the axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition {
    pub axis: usize,
    pub cycle: u64,
    pub state: State,
    pub mode: ModeKind,
    pub first: bool,
}

impl Transition {
    /// A fault: zero torque, the drive off from the cycle after.
    pub fn is_fault(&self) -> bool {
        self.state.fault().is_some()
    }

    /// "fault sensor-stale (drive off), mode tracking", "enabled, mode zero-force".
    pub fn describe(&self) -> String {
        let what = match self.state {
            State::Fault {
                cause,
                drive_off: true,
            } => format!("fault {} (drive off)", cause.name()),
            State::Fault { cause, .. } => format!("fault {}: zero torque", cause.name()),
            s => s.name().to_string(),
        };
        format!("{what}, mode {}", self.mode.name())
    }
}

/// The last state and mode of every axis.
#[derive(Debug, Default)]
pub struct StateLog {
    seen: [Option<(State, ModeKind)>; MAX_AXES],
}

impl StateLog {
    /// The change `s` makes to its axis, if any.
    pub fn observe(&mut self, s: &Sample) -> Option<Transition> {
        let axis = s.axis.index();
        let slot = self.seen.get_mut(axis)?;
        let now = (s.state, s.mode);
        if *slot == Some(now) {
            return None;
        }
        let first = slot.is_none();
        *slot = Some(now);
        Some(Transition {
            axis,
            cycle: s.cycle,
            state: s.state,
            mode: s.mode,
            first,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::actuator::Axis;
    use crate::rt::supervisor::Fault;

    fn sample(axis: usize, cycle: u64, state: State, mode: ModeKind) -> Sample {
        Sample {
            axis: Axis::new(axis).expect("axis"),
            cycle,
            state,
            mode,
            ..Sample::IDLE
        }
    }

    #[test]
    fn the_first_sample_and_then_only_changes_are_transitions_per_axis() {
        let mut log = StateLog::default();
        let t = ModeKind::Tracking;
        let first = log
            .observe(&sample(0, 1, State::Enabled, t))
            .expect("first");
        assert!(first.first && !first.is_fault());
        assert_eq!(first.describe(), "enabled, mode tracking");
        assert_eq!(log.observe(&sample(0, 2, State::Enabled, t)), None);
        // Another axis has its own history.
        assert!(
            log.observe(&sample(1, 2, State::Enabled, t))
                .is_some_and(|x| x.first)
        );
        let trip = State::Fault {
            cause: Fault::SensorStale,
            drive_off: false,
        };
        let f = log.observe(&sample(0, 3, trip, t)).expect("fault");
        assert!(f.is_fault() && !f.first);
        assert_eq!(f.cycle, 3);
        assert_eq!(
            f.describe(),
            "fault sensor-stale: zero torque, mode tracking"
        );
        let off = State::Fault {
            cause: Fault::SensorStale,
            drive_off: true,
        };
        assert_eq!(
            log.observe(&sample(0, 4, off, t)).map(|x| x.describe()),
            Some("fault sensor-stale (drive off), mode tracking".into())
        );
        let zf = log
            .observe(&sample(0, 9, off, ModeKind::ZeroForce))
            .expect("a mode change alone");
        assert_eq!(
            zf.describe(),
            "fault sensor-stale (drive off), mode zero-force"
        );
    }
}
