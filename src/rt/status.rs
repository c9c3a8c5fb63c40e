//! 1 kHz path (written), service side (read). The status block: counters and each axis' latest values as
//! atomics the loop alone writes and `status` reads at any time; the running gains and a cycle boundary's
//! changes behind sequence counters (`rt::seqlock`), so a reader never sees half of one.

use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering::Relaxed};

use crate::control::gains::{GainKeys, keys_of};
use crate::control::{ControllerKind, Gains, ModeKind};
use crate::io::actuator::{Axis, MAX_AXES};
use crate::rt::histogram::Histogram;
use crate::rt::sample::Sample;
use crate::rt::seqlock::SeqCount;
use crate::rt::smoothness::{Smoothness, SmoothnessSummary};
use crate::rt::supervisor::{Fault, State};

fn mode_code(m: ModeKind) -> u8 {
    m as u8
}

fn mode_from_code(c: u8) -> ModeKind {
    match c {
        1 => ModeKind::ZeroForce,
        2 => ModeKind::Impedance,
        _ => ModeKind::Tracking,
    }
}

/// Counters and latest values the loop publishes; read by `status` at any time.
#[derive(Debug, Default)]
pub struct LoopStatus {
    pub cycles: AtomicU64,
    /// Cycles that started late (a period or more missed).
    pub overruns: AtomicU64,
    /// Periods skipped to stay on the grid.
    pub missed_periods: AtomicU64,
    pub telemetry_dropped: AtomicU64,
    state: AtomicU8,
    fault: AtomicU8,
    mode: AtomicU8,
    force_bits: AtomicU64,
    ref_bits: AtomicU64,
    cmd_bits: AtomicU64,
    time_bits: AtomicU64,
    pub wake_latency: Histogram,
    pub compute: Histogram,
    pub frame_to_command: Histogram,
    /// The drive's "voltage enabled" (statusword bit 4) in the latest cycle: false under STO.
    voltage_enabled: AtomicBool,
    /// Set once the loop has run its first cycle.
    pub running: AtomicBool,
    /// Set when the loop thread got all of its real-time settings.
    pub realtime: AtomicBool,
    /// Set by the loop when it has stopped the actuator and left.
    pub finished: AtomicBool,
    /// Each axis' latest values (the top-level fields above are axis 0's).
    axes: [AxisStatus; MAX_AXES],
    /// Axes the loop has published (the configured ones).
    axis_count: AtomicU8,
    /// Odd while a cycle boundary publishes what it changed (`Channels::publish_boundary`).
    pub(crate) boundary: SeqCount,
}

/// One axis' latest values in the status block.
#[derive(Debug, Default)]
struct AxisStatus {
    state: AtomicU8,
    fault: AtomicU8,
    mode: AtomicU8,
    force_bits: AtomicU64,
    ref_bits: AtomicU64,
    cmd_bits: AtomicU64,
    voltage_enabled: AtomicBool,
    /// Its command's total variation and cycles at the torque limit since the latest enable.
    smoothness: Smoothness,
    /// The gains its law runs.
    gains: GainsCell,
}

/// The gain keys of the running law, written by the loop when they change (its first boundary, a restore, an
/// applied `Gains` / `Retune` before its ack), read by `status`: a sequence lock, so a reader never sees half
/// of a retune. The writer (the loop, the only one) never waits and allocates nothing; a reader retries
/// while a write is under way. Kept here rather than on the service side from the acks: the loop is the one
/// writer of the gains and sees every way they change (socket, SIGHUP, a replay's `retune_axis`, a restored
/// snapshot), and the start-up values need no second copy of the settings in the socket's state.
#[derive(Debug, Default)]
struct GainsCell {
    seq: SeqCount,
    /// The law (its index in `ControllerKind::ALL`), written with its gains.
    law: AtomicU8,
    /// `wc, wo, alpha0, kp, ki, kd` as f64 bits, `ABSENT` for a key the law does not have.
    keys: [AtomicU64; 6],
}

/// A NaN pattern: never a valid gain (gains are finite).
const ABSENT: u64 = u64::MAX;

impl GainsCell {
    fn publish(&self, g: &Gains) {
        self.seq.write(|| {
            let law = ControllerKind::ALL.iter().position(|&k| k == g.kind());
            self.law.store(law.map_or(u8::MAX, |i| i as u8), Relaxed);
            for (slot, (_, v)) in self.keys.iter().zip(keys_of(g).entries()) {
                slot.store(v.map_or(ABSENT, f64::to_bits), Relaxed);
            }
        });
    }

    fn read(&self) -> Option<(ControllerKind, GainKeys)> {
        if !self.seq.written() {
            return None;
        }
        let (law, bits) = self.seq.read(|| {
            let bits: [u64; 6] = std::array::from_fn(|i| self.keys[i].load(Relaxed));
            (self.law.load(Relaxed), bits)
        });
        let v = |i: usize| (bits[i] != ABSENT).then(|| f64::from_bits(bits[i]));
        let keys = GainKeys {
            wc: v(0),
            wo: v(1),
            alpha0: v(2),
            kp: v(3),
            ki: v(4),
            kd: v(5),
        };
        ControllerKind::ALL
            .get(usize::from(law))
            .map(|&k| (k, keys))
    }
}

/// One axis as `status` shows it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisSnapshot {
    pub state: &'static str,
    pub fault: Option<Fault>,
    pub mode: ModeKind,
    pub force_n: f64,
    pub reference_n: f64,
    pub command_nm: f64,
    pub voltage_enabled: bool,
    pub smoothness: SmoothnessSummary,
    /// The law it runs and its gains (`None` before the loop's first cycle).
    pub gains: Option<(ControllerKind, GainKeys)>,
}

fn fault_code(s: State) -> u8 {
    s.fault()
        .and_then(|f| Fault::ALL.iter().position(|&x| x == f))
        .map_or(0, |i| i as u8 + 1)
}

fn fault_from_code(c: u8) -> Option<Fault> {
    match c {
        0 => None,
        i => Fault::ALL.get(usize::from(i) - 1).copied(),
    }
}

fn state_name(c: u8) -> &'static str {
    match c {
        1 => "enabled",
        2 => "fault",
        _ => "disabled",
    }
}

fn state_code(s: State) -> u8 {
    match s {
        State::Disabled => 0,
        State::Enabled => 1,
        State::Fault { .. } => 2,
    }
}

/// A consistent-enough copy of the status block (each field read once).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StatusSnapshot {
    pub state: &'static str,
    pub fault: Option<Fault>,
    pub mode: ModeKind,
    pub cycles: u64,
    pub overruns: u64,
    pub missed_periods: u64,
    pub telemetry_dropped: u64,
    pub force_n: f64,
    pub reference_n: f64,
    pub command_nm: f64,
    /// Loop time of the latest cycle (s since the loop started, on its grid).
    pub time_s: f64,
    pub smoothness: SmoothnessSummary,
    pub voltage_enabled: bool,
}

impl LoopStatus {
    /// Publish one axis' values of one cycle (plain atomic stores, no read-modify-write beyond the single
    /// writer's), its smoothness included; axis 0's also fill the top-level fields.
    pub fn publish(&self, s: &Sample) {
        let a = &self.axes[s.axis.index()];
        a.state.store(state_code(s.state), Relaxed);
        a.fault.store(fault_code(s.state), Relaxed);
        a.mode.store(mode_code(s.mode), Relaxed);
        a.force_bits.store(s.force_n.to_bits(), Relaxed);
        a.ref_bits.store(s.ref_n.to_bits(), Relaxed);
        a.cmd_bits.store(s.cmd_nm.to_bits(), Relaxed);
        a.voltage_enabled.store(s.voltage_enabled, Relaxed);
        a.smoothness
            .record(s.t_s, s.cmd_nm, s.state == State::Enabled, s.at_limit);
        let count = s.axis.index() as u8 + 1;
        if self.axis_count.load(Relaxed) < count {
            self.axis_count.store(count, Relaxed);
        }
        if s.axis != Axis::FIRST {
            return;
        }
        self.cycles.store(s.cycle + 1, Relaxed);
        self.state.store(state_code(s.state), Relaxed);
        self.fault.store(fault_code(s.state), Relaxed);
        self.mode.store(mode_code(s.mode), Relaxed);
        self.force_bits.store(s.force_n.to_bits(), Relaxed);
        self.ref_bits.store(s.ref_n.to_bits(), Relaxed);
        self.cmd_bits.store(s.cmd_nm.to_bits(), Relaxed);
        self.time_bits.store(s.t_s.to_bits(), Relaxed);
        self.voltage_enabled.store(s.voltage_enabled, Relaxed);
    }

    /// `axis`' state and mode as a cycle boundary left them (`Channels::publish_boundary`).
    pub(crate) fn publish_state_mode(&self, axis: Axis, state: State, mode: ModeKind) {
        let a = &self.axes[axis.index()];
        a.state.store(state_code(state), Relaxed);
        a.fault.store(fault_code(state), Relaxed);
        a.mode.store(mode_code(mode), Relaxed);
        if axis == Axis::FIRST {
            self.state.store(state_code(state), Relaxed);
            self.fault.store(fault_code(state), Relaxed);
            self.mode.store(mode_code(mode), Relaxed);
        }
    }

    /// The law `axis` runs now and its gains (the loop, at start-up and before it acknowledges a gains
    /// change). No allocation: the keys are copied into atomics.
    pub fn publish_gains(&self, axis: Axis, gains: &Gains) {
        self.axes[axis.index()].gains.publish(gains);
    }

    /// Add one to a counter the loop alone writes.
    pub fn bump(counter: &AtomicU64, by: u64) {
        counter.store(counter.load(Relaxed) + by, Relaxed);
    }

    /// Axes published so far (the configured ones once the loop ran a cycle).
    pub fn axis_count(&self) -> usize {
        usize::from(self.axis_count.load(Relaxed))
    }

    pub fn axis_snapshot(&self, axis: Axis) -> AxisSnapshot {
        let a = &self.axes[axis.index()];
        AxisSnapshot {
            state: state_name(a.state.load(Relaxed)),
            fault: fault_from_code(a.fault.load(Relaxed)),
            mode: mode_from_code(a.mode.load(Relaxed)),
            force_n: f64::from_bits(a.force_bits.load(Relaxed)),
            reference_n: f64::from_bits(a.ref_bits.load(Relaxed)),
            command_nm: f64::from_bits(a.cmd_bits.load(Relaxed)),
            voltage_enabled: a.voltage_enabled.load(Relaxed),
            smoothness: a.smoothness.summary(),
            gains: a.gains.read(),
        }
    }

    pub fn snapshot(&self) -> StatusSnapshot {
        let fault = fault_from_code(self.fault.load(Relaxed));
        StatusSnapshot {
            state: state_name(self.state.load(Relaxed)),
            fault,
            mode: mode_from_code(self.mode.load(Relaxed)),
            cycles: self.cycles.load(Relaxed),
            overruns: self.overruns.load(Relaxed),
            missed_periods: self.missed_periods.load(Relaxed),
            telemetry_dropped: self.telemetry_dropped.load(Relaxed),
            force_n: f64::from_bits(self.force_bits.load(Relaxed)),
            reference_n: f64::from_bits(self.ref_bits.load(Relaxed)),
            command_nm: f64::from_bits(self.cmd_bits.load(Relaxed)),
            time_s: f64::from_bits(self.time_bits.load(Relaxed)),
            // Axis 0's, as every top-level per-axis field.
            smoothness: self.axes[0].smoothness.summary(),
            voltage_enabled: self.voltage_enabled.load(Relaxed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_round_trips_every_fault_and_mode() {
        let st = LoopStatus::default();
        for (i, &f) in Fault::ALL.iter().enumerate() {
            let mode = [ModeKind::Tracking, ModeKind::ZeroForce, ModeKind::Impedance][i % 3];
            let s = Sample {
                cycle: i as u64,
                ref_n: 1.5,
                force_n: -2.5,
                cmd_nm: 0.01,
                state: State::Fault {
                    cause: f,
                    drive_off: true,
                },
                mode,
                sensor_fresh: true,
                voltage_enabled: true,
                ..Sample::IDLE
            };
            st.publish(&s);
            let snap = st.snapshot();
            assert_eq!(
                (snap.state, snap.fault, snap.mode),
                ("fault", Some(f), mode)
            );
            assert_eq!(
                (snap.cycles, snap.force_n, snap.reference_n),
                (i as u64 + 1, -2.5, 1.5)
            );
        }
    }

    #[test]
    fn gains_read_back_as_published_and_never_half_of_a_retune() {
        use crate::control::{EesoParams, PidFcParams};
        let st = LoopStatus::default();
        assert_eq!(
            st.axis_snapshot(Axis::FIRST).gains,
            None,
            "before the loop ran"
        );
        let eeso = |wc: f64| {
            Gains::Eeso(EesoParams {
                wc,
                wo: 20.0 * wc,
                ..EesoParams::default()
            })
        };
        let pid = Gains::PidFc(PidFcParams::default());
        let shown = |g: &Gains| Some((g.kind(), keys_of(g)));
        st.publish_gains(Axis::FIRST, &eeso(10.0));
        let read = st.axis_snapshot(Axis::FIRST).gains;
        assert_eq!(read, shown(&eeso(10.0)));
        assert_eq!(
            read.map(|(law, k)| (law.name(), k.wc)),
            Some(("eeso-mffc", Some(10.0)))
        );
        st.publish_gains(Axis::FIRST, &pid);
        let read = st.axis_snapshot(Axis::FIRST).gains;
        assert_eq!(read, shown(&pid), "another law, its keys only");
        assert_eq!(
            read.map(|(law, k)| (law.name(), k.wc.is_none())),
            Some(("pid-fc", true))
        );
        let second = Axis::new(1).expect("axis 1");
        assert_eq!(st.axis_snapshot(second).gains, None, "per axis");
        // One writer flipping between two laws: every read is one of them, whole (law and keys).
        let st = std::sync::Arc::new(st);
        let writer = {
            let st = st.clone();
            std::thread::spawn(move || {
                for k in 0..20_000 {
                    let g = if k % 2 == 0 { eeso(10.0) } else { pid };
                    st.publish_gains(Axis::FIRST, &g);
                }
            })
        };
        for _ in 0..20_000 {
            let g = st.axis_snapshot(Axis::FIRST).gains;
            assert!(g == shown(&eeso(10.0)) || g == shown(&pid), "{g:?}");
        }
        writer.join().expect("writer");
    }
}
