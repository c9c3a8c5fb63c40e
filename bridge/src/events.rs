//! Not real-time. What the bridge reports as events (faults, state and mode changes, its link to sead),
//! derived from the samples it sees: [`StateTracker`] is pure, one per axis.

use crate::wire::Telemetry;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Info,
    Warning,
    Error,
}

/// One event for every face (Foxglove shows it as a `foxglove.Log`).
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    pub level: Level,
    /// The axis it concerns; `None` for the bridge itself.
    pub axis: Option<usize>,
    pub message: String,
}

impl Event {
    pub fn bridge(level: Level, message: impl Into<String>) -> Self {
        Self {
            level,
            axis: None,
            message: message.into(),
        }
    }

    /// The event in the bridge's own log.
    pub fn trace(&self) {
        match self.level {
            Level::Error => tracing::error!("{}", self.message),
            Level::Warning => tracing::warn!("{}", self.message),
            Level::Info => tracing::info!("{}", self.message),
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
struct Seen {
    state: String,
    fault: Option<String>,
    mode: String,
}

/// The last state, fault and mode of one axis; a change is an event.
#[derive(Clone, Debug, Default)]
pub struct StateTracker {
    last: Option<Seen>,
}

impl StateTracker {
    /// The events this sample makes (none while nothing changes; the first sample reports where it is).
    pub fn observe(&mut self, line: &Telemetry) -> Vec<Event> {
        let axis = line.axis;
        let now = Seen {
            state: line.state.clone(),
            fault: line.fault.clone(),
            mode: line.mode.clone(),
        };
        let mut out = Vec::new();
        let event = |level, message: String| Event {
            level,
            axis: Some(axis),
            message,
        };
        match &self.last {
            None => out.push(event(
                Level::Info,
                format!(
                    "axis {axis}: {}{}, mode {}",
                    now.state,
                    now.fault
                        .as_ref()
                        .map(|f| format!(" ({f})"))
                        .unwrap_or_default(),
                    now.mode
                ),
            )),
            Some(last) if *last != now => {
                if now.fault != last.fault
                    && let Some(f) = &now.fault
                {
                    out.push(event(
                        Level::Error,
                        format!("axis {axis}: fault {f} at t = {:.3} s", line.t_s),
                    ));
                } else if now.state != last.state {
                    out.push(event(
                        Level::Info,
                        format!(
                            "axis {axis}: {} → {} at t = {:.3} s",
                            last.state, now.state, line.t_s
                        ),
                    ));
                }
                if now.mode != last.mode {
                    out.push(event(
                        Level::Info,
                        format!(
                            "axis {axis}: mode {} → {} at t = {:.3} s",
                            last.mode, now.mode, line.t_s
                        ),
                    ));
                }
            }
            Some(_) => {}
        }
        self.last = Some(now);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(t_s: f64, state: &str, fault: Option<&str>, mode: &str) -> Telemetry {
        Telemetry {
            axis: 0,
            name: None,
            line_cycle: None,
            t_s,
            values: Default::default(),
            state: state.into(),
            fault: fault.map(Into::into),
            mode: mode.into(),
        }
    }

    #[test]
    fn reports_the_start_then_only_changes() {
        let mut t = StateTracker::default();
        let first = t.observe(&line(0.0, "disabled", None, "tracking"));
        assert_eq!(first.len(), 1);
        assert!(first[0].message.contains("disabled"), "{first:?}");
        assert!(
            t.observe(&line(0.001, "disabled", None, "tracking"))
                .is_empty()
        );

        let e = t.observe(&line(1.0, "enabled", None, "tracking"));
        assert_eq!(e.len(), 1);
        assert_eq!(e[0].level, Level::Info);
        assert!(e[0].message.contains("disabled → enabled"), "{e:?}");

        let e = t.observe(&line(2.0, "fault", Some("sensor-stale"), "tracking"));
        assert_eq!(e.len(), 1, "{e:?}");
        assert_eq!(e[0].level, Level::Error);
        assert!(e[0].message.contains("fault sensor-stale"), "{e:?}");

        let e = t.observe(&line(3.0, "disabled", None, "zero-force"));
        let text: Vec<&str> = e.iter().map(|e| e.message.as_str()).collect();
        assert_eq!(e.len(), 2, "{text:?}");
        assert!(text[0].contains("fault → disabled"), "{text:?}");
        assert!(text[1].contains("mode tracking → zero-force"), "{text:?}");
        assert!(e.iter().all(|e| e.axis == Some(0)));
    }
}
