//! The journal's side of the state log: each axis' state and mode changes (`state_log::Transition`) and
//! telemetry the loop had to drop, written by a thread of its own. The fan-out only queues (bounded, never
//! waits: a journal that does not keep up, journald stalled or a full pipe, costs the control plane
//! nothing; what does not fit is dropped and counted). Faults are always written; other changes at most
//! `CHANGES_PER_S` a second per axis, the rest summed up once the second is over, so a client flapping
//! the mode cannot flood journald into dropping sead's next fault.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, TrySendError, bounded};

use crate::io::actuator::MAX_AXES;
use crate::service::state_log::Transition;

/// Changes other than faults written per axis and second; more are counted and summed up.
pub const CHANGES_PER_S: u32 = 10;
/// Lines queued for the journal's thread before new ones are dropped (counted).
const QUEUE: usize = 1024;
const WINDOW: Duration = Duration::from_secs(1);

/// What the journal's thread is told.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Line {
    Change(Transition),
    /// The loop's telemetry queue was full this many times so far (`status.telemetry_dropped`): changes in
    /// the dropped samples are not in the journal.
    TelemetryDropped(u64),
}

/// The fan-out's handle on the journal's thread.
pub struct Journal {
    tx: Option<Sender<Line>>,
    dropped: Arc<AtomicU64>,
    telemetry_dropped: u64,
    /// Closed by the thread once it wrote everything it was given.
    done: Receiver<()>,
}

/// How long `finish` waits for the thread to write what is queued.
const FINISH_WAIT: Duration = Duration::from_millis(500);

impl Journal {
    /// Start the `sead-journal` thread; `names` are the axes' names in configuration order.
    pub fn start(names: Vec<String>) -> std::io::Result<Self> {
        let (tx, rx) = bounded(QUEUE);
        let (done_tx, done) = bounded::<()>(0);
        let dropped = Arc::new(AtomicU64::new(0));
        let lost = dropped.clone();
        std::thread::Builder::new()
            .name("sead-journal".into())
            .spawn(move || {
                run(&rx, Limiter::new(names), &lost);
                drop(done_tx);
            })?;
        Ok(Self {
            tx: Some(tx),
            dropped,
            telemetry_dropped: 0,
            done,
        })
    }

    /// Queue a line; never waits.
    pub fn send(&self, line: Line) {
        if let Some(Err(TrySendError::Full(_))) = self.tx.as_ref().map(|tx| tx.try_send(line)) {
            self.dropped.fetch_add(1, Relaxed);
        }
    }

    /// Let the thread write what is queued (at shut-down, before the process exits), waiting
    /// `FINISH_WAIT` at most; later lines are not written.
    pub fn finish(&mut self) {
        self.tx = None;
        let _ = self.done.recv_timeout(FINISH_WAIT);
    }

    /// The loop's telemetry drop count now: a line when it grew.
    pub fn telemetry_dropped(&mut self, total: u64) {
        if total > self.telemetry_dropped {
            self.telemetry_dropped = total;
            self.send(Line::TelemetryDropped(total));
        }
    }
}

/// One axis' lines in the current second.
#[derive(Clone, Copy, Default)]
struct Window {
    start: Option<Instant>,
    written: u32,
    held_back: u32,
    latest: Option<Transition>,
}

/// What the journal's thread keeps: the axes' names, per axis its second; the telemetry drops last
/// written.
pub struct Limiter {
    names: Vec<String>,
    axes: [Window; MAX_AXES],
    telemetry_written: Option<Instant>,
    telemetry_pending: Option<u64>,
}

/// A line to write and its level.
#[derive(Clone, Debug, PartialEq)]
pub enum Out {
    Warn(String),
    Info(String),
}

impl Limiter {
    /// `names`: the axes' names in configuration order (`axis<N>` beyond them).
    pub fn new(names: Vec<String>) -> Self {
        Self {
            names,
            axes: [Window::default(); MAX_AXES],
            telemetry_written: None,
            telemetry_pending: None,
        }
    }

    /// The lines `line` gives at `now` (none while held back).
    pub fn take(&mut self, line: Line, now: Instant) -> Vec<Out> {
        let mut out = Vec::new();
        match line {
            Line::Change(t) => {
                let name = axis_name(&self.names, t.axis);
                let Some(w) = self.axes.get_mut(t.axis) else {
                    return out;
                };
                if w.start.is_none_or(|s| now.duration_since(s) >= WINDOW) {
                    out.extend(summary(w, &name));
                    *w = Window {
                        start: Some(now),
                        ..Window::default()
                    };
                }
                let text = format!("axis {name}: {} (cycle {})", t.describe(), t.cycle);
                if t.is_fault() {
                    out.push(Out::Warn(text));
                } else if w.written < CHANGES_PER_S {
                    w.written += 1;
                    out.push(Out::Info(text));
                } else {
                    w.held_back += 1;
                    w.latest = Some(t);
                }
            }
            Line::TelemetryDropped(total) => {
                if self
                    .telemetry_written
                    .is_none_or(|s| now.duration_since(s) >= WINDOW)
                {
                    self.telemetry_written = Some(now);
                    self.telemetry_pending = None;
                    out.push(Out::Warn(telemetry_text(total)));
                } else {
                    self.telemetry_pending = Some(total);
                }
            }
        }
        out
    }

    /// The summaries of seconds that are over at `now`.
    pub fn tick(&mut self, now: Instant) -> Vec<Out> {
        let mut out = Vec::new();
        for (i, w) in self.axes.iter_mut().enumerate() {
            if w.start.is_some_and(|s| now.duration_since(s) >= WINDOW) {
                out.extend(summary(w, &axis_name(&self.names, i)));
                *w = Window::default();
            }
        }
        if let Some(total) = self.telemetry_pending
            && self
                .telemetry_written
                .is_some_and(|s| now.duration_since(s) >= WINDOW)
        {
            self.telemetry_written = Some(now);
            self.telemetry_pending = None;
            out.push(Out::Warn(telemetry_text(total)));
        }
        out
    }
}

fn summary(w: &Window, name: &str) -> Option<Out> {
    let latest = w.latest?;
    Some(Out::Info(format!(
        "axis {name}: {} more state / mode changes in that second not written; the latest: {} (cycle {})",
        w.held_back,
        latest.describe(),
        latest.cycle
    )))
}

fn telemetry_text(total: u64) -> String {
    format!(
        "telemetry: {total} samples dropped so far (the loop's queue was full); state changes in them are \
         not in the journal"
    )
}

fn axis_name(names: &[String], i: usize) -> String {
    names.get(i).cloned().unwrap_or_else(|| format!("axis{i}"))
}

fn write(out: Vec<Out>) {
    for o in out {
        match o {
            Out::Warn(s) => tracing::warn!("{s}"),
            Out::Info(s) => tracing::info!("{s}"),
        }
    }
}

fn run(rx: &Receiver<Line>, mut limiter: Limiter, lost: &AtomicU64) {
    let mut lost_written = 0;
    loop {
        match rx.recv_timeout(WINDOW) {
            Ok(line) => write(limiter.take(line, Instant::now())),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                // Shut-down: what is still held back, summed up now.
                write(limiter.tick(Instant::now() + WINDOW));
                break;
            }
        }
        write(limiter.tick(Instant::now()));
        let n = lost.load(Relaxed);
        if n > lost_written {
            lost_written = n;
            tracing::warn!("journal: {n} lines dropped so far (its queue was full)");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ModeKind;
    use crate::rt::supervisor::{Fault, State};

    fn change(cycle: u64, state: State, mode: ModeKind) -> Line {
        Line::Change(Transition {
            axis: 0,
            cycle,
            state,
            mode,
            first: false,
        })
    }

    #[test]
    fn a_flapping_mode_is_held_back_and_summed_up_but_a_fault_is_always_written() {
        let mut l = Limiter::new(vec!["sea".to_string()]);
        let t0 = Instant::now();
        let mut infos = 0;
        for k in 0..50u64 {
            let mode = if k % 2 == 0 {
                ModeKind::ZeroForce
            } else {
                ModeKind::Tracking
            };
            let out = l.take(change(k, State::Enabled, mode), t0);
            infos += out.len();
        }
        assert_eq!(infos, CHANGES_PER_S as usize, "the first ten of the second");
        let fault = State::Fault {
            cause: Fault::SensorStale,
            drive_off: false,
        };
        assert_eq!(
            l.take(change(60, fault, ModeKind::Tracking), t0),
            vec![Out::Warn(
                "axis sea: fault sensor-stale: zero torque, mode tracking (cycle 60)".into()
            )],
            "a fault beyond the limit is written"
        );
        assert!(l.tick(t0 + Duration::from_millis(500)).is_empty());
        assert_eq!(
            l.tick(t0 + WINDOW),
            vec![Out::Info(
                "axis sea: 40 more state / mode changes in that second not written; the latest: \
                 enabled, mode tracking (cycle 49)"
                    .into()
            )]
        );
        // A new second writes again.
        assert_eq!(
            l.take(
                change(2000, State::Disabled, ModeKind::Tracking),
                t0 + 2 * WINDOW
            )
            .len(),
            1
        );
    }

    #[test]
    fn telemetry_drops_are_written_at_most_once_a_second_with_the_latest_total() {
        let mut l = Limiter::new(Vec::new());
        let t0 = Instant::now();
        let first = l.take(Line::TelemetryDropped(1), t0);
        assert!(
            matches!(&first[..], [Out::Warn(s)] if s.starts_with("telemetry: 1 samples dropped"))
        );
        assert!(l.take(Line::TelemetryDropped(5), t0).is_empty());
        assert!(l.take(Line::TelemetryDropped(9), t0).is_empty());
        let later = l.tick(t0 + WINDOW);
        assert!(
            matches!(&later[..], [Out::Warn(s)] if s.starts_with("telemetry: 9 samples dropped"))
        );
        assert!(l.tick(t0 + 3 * WINDOW).is_empty(), "nothing new");
    }
}
