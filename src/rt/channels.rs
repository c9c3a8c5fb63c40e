//! 1 kHz path. What crosses between the real-time loop and the rest of the daemon: bounded lock-free queues (commands in,
//! acknowledgements and telemetry out) and a status block of atomics. All storage is sized before the loop
//! starts; the loop never blocks on any of it.

use std::sync::Arc;
use std::sync::atomic::{
    AtomicBool, AtomicU8, AtomicU64,
    Ordering::{AcqRel, Acquire, Relaxed, Release},
    fence,
};

use crossbeam::queue::ArrayQueue;

use crate::control::{ControlConfigError, ControllerKind, Gains, ModeKind};
use crate::io::actuator::{ActuatorFault, Axis, MAX_AXES};
use crate::io::frame_tap::FrameTap;
use crate::rt::command::Command;
use crate::rt::histogram::Histogram;
use crate::rt::lease::{ClientId, Expiry, LeaseRefusal, LeaseState};
use crate::rt::smoothness::{Smoothness, SmoothnessSummary};
use crate::rt::snapshot::{CycleInputs, SnapshotSlot};
use crate::rt::supervisor::{Fault, Refusal, State};
use crate::service::config::{GainError, GainKeys, keys_of};

/// Commands waiting for the next cycle boundary.
pub const COMMAND_QUEUE: usize = 64;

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

/// One axis' telemetry for one cycle, the one sample type every consumer (status block, socket, recorder)
/// reads. `Copy`, fixed size; loop-wide fields (state, latencies) are repeated in each axis' sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub axis: Axis,
    pub cycle: u64,
    pub t_s: f64,
    pub ref_n: f64,
    pub force_n: f64,
    pub cmd_nm: f64,
    pub d_hat: f64,
    pub alpha_hat: f64,
    /// The law's force-rate estimate F̂' (N/s; `control::Estimates::force_rate`).
    pub force_rate_hat: f64,
    pub state: State,
    pub mode: ModeKind,
    pub wake_latency_ns: u64,
    pub compute_ns: u64,
    /// A valid sensor frame arrived this cycle.
    pub sensor_fresh: bool,
    /// The command sat at the torque limit.
    pub at_limit: bool,
    /// The drive reports its power stage supplied (CiA 402 statusword bit 4); false under STO.
    pub voltage_enabled: bool,
    /// What the cycle read (for exact replay): this axis' feedback and the loop-wide inputs.
    pub inputs: CycleInputs,
}

impl Sample {
    /// Axis 0 before anything ran: disabled, zero force, every value 0, no sensor frame; a cycle fills
    /// in the rest over it.
    pub const IDLE: Sample = Sample {
        axis: Axis::FIRST,
        cycle: 0,
        t_s: 0.0,
        ref_n: 0.0,
        force_n: 0.0,
        cmd_nm: 0.0,
        d_hat: 0.0,
        alpha_hat: 0.0,
        force_rate_hat: 0.0,
        state: State::Disabled,
        mode: ModeKind::ZeroForce,
        wake_latency_ns: 0,
        compute_ns: 0,
        sensor_fresh: false,
        at_limit: false,
        voltage_enabled: false,
        inputs: CycleInputs::NONE,
    };
}

/// A command with the id its acknowledgement will carry.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Envelope {
    pub id: u64,
    /// Who sent it (the lease decides whether it may); `lease::LOCAL` for the daemon itself.
    pub client: ClientId,
    /// The client's process (0 when unknown), for the lease's messages and status.
    pub pid: u32,
    /// `DisableLine::requested` when it was queued: an `Enable` queued before a disable that overtook it
    /// on the disable line is refused, never applied after it.
    pub disable_seq: u64,
    /// The axis a per-axis command (mode, setpoint, gains, tare) addresses; group commands ignore it.
    pub axis: Axis,
    pub command: Command,
}

/// Why the loop did not apply a command.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum CommandError {
    #[error(transparent)]
    Refused(#[from] Refusal),
    #[error("refused: {0}")]
    Invalid(#[from] ControlConfigError),
    #[error("the drive is not running: {0}")]
    Drive(ActuatorFault),
    #[error("axis {axis}: the drive is not running: {fault}")]
    DriveOf {
        axis: &'static str,
        fault: ActuatorFault,
    },
    #[error("axis {axis}: {refusal}")]
    RefusedOn {
        axis: &'static str,
        refusal: Refusal,
    },
    #[error("no axis number {0} in this loop")]
    NoSuchAxis(u8),
    #[error("the drive is still starting up")]
    DriveStarting,
    #[error(transparent)]
    Lease(#[from] LeaseRefusal),
    #[error("refused: {0}")]
    Gain(#[from] GainError),
    #[error("refused: a disable was requested after this enable was sent; send enable again")]
    SupersededByDisable,
    #[error("tare refused: {0}")]
    Tare(#[from] TareRefusal),
}

/// Why a force tare was refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum TareRefusal {
    #[error("the drive must be disabled (and the joint still)")]
    DriveEnabled,
    #[error("a tare is already running")]
    Busy,
    #[error("the drive was enabled during the tare")]
    EnabledDuring,
    #[error("too few sensor frames ({got} of {wanted} within {cycles} cycles)")]
    NoSensor { got: u32, wanted: u32, cycles: u32 },
    #[error("the force reading is moving (standard deviation {std_n:.3} N > {max_n} N)")]
    ForceMoving { std_n: f64, max_n: f64 },
    #[error("the joint is moving ({moved_rad:.4} rad during the tare > {max_rad} rad)")]
    JointMoving { moved_rad: f64, max_rad: f64 },
    #[error(
        "implausible zero: the spring reads {offset_n:.2} N at rest, more than {max_n:.1} N (10 % of limits.force_n) off the configured zero"
    )]
    Implausible { offset_n: f64, max_n: f64 },
}

/// The spring force zero each axis uses (published by the loop, read by `status`).
#[derive(Debug, Default)]
pub struct ForceZero {
    /// Offset taken by the latest tare (N), subtracted from every spring force reading.
    offset_bits: [AtomicU64; MAX_AXES],
    /// The spring potentiometer reading that means 0 N now (LSB).
    zero_lsb_bits: [AtomicU64; MAX_AXES],
}

impl ForceZero {
    /// Axis 0's.
    pub fn publish(&self, offset_n: f64, zero_lsb: f64) {
        self.publish_axis(Axis::FIRST, offset_n, zero_lsb);
    }

    pub fn publish_axis(&self, axis: Axis, offset_n: f64, zero_lsb: f64) {
        self.offset_bits[axis.index()].store(offset_n.to_bits(), Relaxed);
        self.zero_lsb_bits[axis.index()].store(zero_lsb.to_bits(), Relaxed);
    }

    /// Axis 0's (tare offset N, zero in LSB).
    pub fn get(&self) -> (f64, f64) {
        self.get_axis(Axis::FIRST)
    }

    pub fn get_axis(&self, axis: Axis) -> (f64, f64) {
        (
            f64::from_bits(self.offset_bits[axis.index()].load(Relaxed)),
            f64::from_bits(self.zero_lsb_bits[axis.index()].load(Relaxed)),
        )
    }
}

/// What the loop did with a command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Applied {
    Done,
    /// The gains the loop now runs.
    Gains(Gains),
}

/// Where the loop applied a command: the cycle whose boundary took it from the queue, and its place among
/// the commands that boundary took (a replay applies them again there, in that order).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AppliedAt {
    pub cycle: u64,
    pub order: u8,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ack {
    pub id: u64,
    pub result: Result<Applied, CommandError>,
    /// Where it was applied (a reset or a tare answers later: still the cycle that took it).
    pub at: AppliedAt,
    /// The command as the loop took it.
    pub envelope: Envelope,
}

/// The way in for `disable` that no other request can block: a sequence the service side bumps and the
/// loop reads at every cycle boundary before anything else, acknowledged by storing what it applied.
#[derive(Debug, Default)]
pub struct DisableLine {
    /// Disables asked for so far.
    pub requested: AtomicU64,
    /// The highest `requested` value the loop has applied.
    pub applied: AtomicU64,
}

impl DisableLine {
    /// Ask for a disable; returns the sequence number to wait for in `applied`.
    pub fn request(&self) -> u64 {
        self.requested.fetch_add(1, AcqRel) + 1
    }

    /// Loop side: `Some(seq)` when a disable was asked for since the last call's answer.
    pub fn take(&self, seen: u64) -> Option<u64> {
        let r = self.requested.load(Acquire);
        (r != seen).then_some(r)
    }

    /// Loop side: every disable up to `seq` is in effect.
    pub fn applied(&self, seq: u64) {
        self.applied.store(seq, Release);
    }
}

/// The command lease as the loop publishes it, and the two things the service side forwards to it
/// (renewals and disconnects of the holder; a client id each, 0 = none).
#[derive(Debug, Default)]
pub struct LeaseBlock {
    /// 0 none, 1 held, 2 expired.
    state: AtomicU8,
    holder: AtomicU64,
    pid: AtomicU64,
    deadline_ns: AtomicU64,
    /// 0 timeout, 1 disconnected.
    why: AtomicU8,
    /// A request of this client arrived: renew its lease if it holds it.
    pub renew: AtomicU64,
    /// This client's connection closed: its lease (if any) expires now.
    pub gone: AtomicU64,
}

/// The lease as `status` shows it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeaseSnapshot {
    pub state: LeaseState,
    /// Loop time at which a held lease expires (ns).
    pub deadline_ns: u64,
}

impl LeaseBlock {
    pub fn publish(&self, s: LeaseState) {
        match s {
            LeaseState::Free => self.state.store(0, Release),
            LeaseState::Held {
                holder,
                pid,
                deadline_ns,
                ..
            } => {
                self.holder.store(holder, Relaxed);
                self.pid.store(u64::from(pid), Relaxed);
                self.deadline_ns.store(deadline_ns, Relaxed);
                self.state.store(1, Release);
            }
            LeaseState::Expired { holder, pid, why } => {
                self.holder.store(holder, Relaxed);
                self.pid.store(u64::from(pid), Relaxed);
                self.why.store(
                    match why {
                        Expiry::Timeout => 0,
                        Expiry::Disconnected => 1,
                    },
                    Relaxed,
                );
                self.state.store(2, Release);
            }
        }
    }

    /// The client holding the lease now, if any.
    pub fn holder(&self) -> Option<ClientId> {
        (self.state.load(Acquire) == 1).then(|| self.holder.load(Relaxed))
    }

    pub fn snapshot(&self) -> LeaseSnapshot {
        let code = self.state.load(Acquire);
        let holder = self.holder.load(Relaxed);
        let pid = self.pid.load(Relaxed) as u32;
        let state = match code {
            1 => LeaseState::Held {
                holder,
                pid,
                ms: 0,
                deadline_ns: self.deadline_ns.load(Relaxed),
            },
            2 => LeaseState::Expired {
                holder,
                pid,
                why: if self.why.load(Relaxed) == 1 {
                    Expiry::Disconnected
                } else {
                    Expiry::Timeout
                },
            },
            _ => LeaseState::Free,
        };
        LeaseSnapshot {
            state,
            deadline_ns: self.deadline_ns.load(Relaxed),
        }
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
    boundary: AtomicU64,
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
    /// Odd while a write is under way; 0: never written.
    seq: AtomicU64,
    /// The law (its index in `ControllerKind::ALL`), written with its gains.
    law: AtomicU8,
    /// `wc, wo, alpha0, kp, ki, kd` as f64 bits, `ABSENT` for a key the law does not have.
    keys: [AtomicU64; 6],
}

/// A NaN pattern: never a valid gain (gains are finite).
const ABSENT: u64 = u64::MAX;

impl GainsCell {
    fn publish(&self, g: &Gains) {
        let s = self.seq.load(Relaxed);
        self.seq.store(s | 1, Relaxed);
        fence(Release);
        let law = ControllerKind::ALL.iter().position(|&k| k == g.kind());
        self.law.store(law.map_or(u8::MAX, |i| i as u8), Relaxed);
        for (slot, (_, v)) in self.keys.iter().zip(keys_of(g).entries()) {
            slot.store(v.map_or(ABSENT, f64::to_bits), Relaxed);
        }
        self.seq.store((s | 1) + 1, Release);
    }

    fn read(&self) -> Option<(ControllerKind, GainKeys)> {
        loop {
            let before = self.seq.load(Acquire);
            if before == 0 {
                return None;
            }
            let law = self.law.load(Relaxed);
            let bits: [u64; 6] = std::array::from_fn(|i| self.keys[i].load(Relaxed));
            fence(Acquire);
            if before & 1 == 0 && self.seq.load(Relaxed) == before {
                let v = |i: usize| (bits[i] != ABSENT).then(|| f64::from_bits(bits[i]));
                let keys = GainKeys {
                    wc: v(0),
                    wo: v(1),
                    alpha0: v(2),
                    kp: v(3),
                    ki: v(4),
                    kd: v(5),
                };
                return ControllerKind::ALL
                    .get(usize::from(law))
                    .map(|&k| (k, keys));
            }
            std::hint::spin_loop();
        }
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
    fn publish_state_mode(&self, axis: Axis, state: State, mode: ModeKind) {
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

/// The command queue was full (nobody drains it, or a flood): nothing was queued.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the command queue is full")]
pub struct QueueFull;

/// Reads of a `status` before it takes a torn one (`Channels::boundary_consistent`).
const BOUNDARY_READS: usize = 1000;

/// The queues between the loop and the rest, allocated once.
pub struct Channels {
    pub commands: ArrayQueue<Envelope>,
    pub acks: ArrayQueue<Ack>,
    pub telemetry: ArrayQueue<Sample>,
    pub status: LoopStatus,
    /// Asks the loop to stop safely (zero torque, drive disabled) and return.
    pub stop: AtomicBool,
    pub disable: DisableLine,
    pub lease: LeaseBlock,
    pub force_zero: ForceZero,
    /// A state snapshot for a recording that starts mid-run (exact replay).
    pub snapshot: SnapshotSlot,
    /// The transports' frames for a recording (the loop stamps them with its cycle).
    pub frames: Arc<FrameTap>,
}

impl Channels {
    pub fn new(telemetry_len: usize) -> Self {
        Self {
            commands: ArrayQueue::new(COMMAND_QUEUE),
            acks: ArrayQueue::new(COMMAND_QUEUE),
            telemetry: ArrayQueue::new(telemetry_len.max(1)),
            status: LoopStatus::default(),
            stop: AtomicBool::new(false),
            disable: DisableLine::default(),
            lease: LeaseBlock::default(),
            force_zero: ForceZero::default(),
            snapshot: SnapshotSlot::default(),
            frames: Arc::new(FrameTap::default()),
        }
    }

    /// What a cycle boundary changed, as one: every axis' state and mode (a lease's fallback, a mode
    /// request, a disable), then the lease, inside a sequence lock; `boundary_consistent` sees all of it
    /// or none. Atomics only: no lock, no allocation, never waits.
    pub fn publish_boundary(
        &self,
        axes: impl IntoIterator<Item = (Axis, State, ModeKind)>,
        lease: LeaseState,
    ) {
        let seq = &self.status.boundary;
        let s = seq.load(Relaxed);
        seq.store(s | 1, Relaxed);
        fence(Release);
        for (axis, state, mode) in axes {
            self.status.publish_state_mode(axis, state, mode);
        }
        self.lease.publish(lease);
        seq.store((s | 1) + 1, Release);
    }

    /// `read` (of the lease and the status block) again until no boundary published during it, so a
    /// `status` never shows half of one: an expired lease with the mode from before its fallback, or a
    /// held one with the fallback's mode. Bounded: after `BOUNDARY_READS` tries the last read is taken
    /// (a loop stalled inside its publish must not hang the socket).
    pub fn boundary_consistent<T>(&self, mut read: impl FnMut() -> T) -> T {
        let seq = &self.status.boundary;
        let mut last = None;
        for _ in 0..BOUNDARY_READS {
            let before = seq.load(Acquire);
            let v = read();
            fence(Acquire);
            if before & 1 == 0 && seq.load(Relaxed) == before {
                return v;
            }
            last = Some(v);
            std::hint::spin_loop();
        }
        last.unwrap_or_else(read)
    }

    /// Queue `command` for the next cycle boundary, from `client` (its process `pid`, 0 when unknown),
    /// stamped with the disable line's sequence now; per-axis commands address axis 0.
    pub fn queue(
        &self,
        id: u64,
        client: ClientId,
        pid: u32,
        command: Command,
    ) -> Result<(), QueueFull> {
        self.queue_to(id, client, pid, Axis::FIRST, command)
    }

    /// `queue`, a per-axis command addressing `axis`.
    pub fn queue_to(
        &self,
        id: u64,
        client: ClientId,
        pid: u32,
        axis: Axis,
        command: Command,
    ) -> Result<(), QueueFull> {
        self.commands
            .push(Envelope {
                id,
                client,
                pid,
                disable_seq: self.disable.requested.load(Acquire),
                axis,
                command,
            })
            .map_err(|_| QueueFull)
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
