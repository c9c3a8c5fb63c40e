//! 1 kHz path. The queues between the real-time loop and the rest of the daemon, bounded and lock-free
//! (commands in, acknowledgements and telemetry out), the disable line, the lease block, the force zero and
//! the status block (`rt::status`). All storage is sized before the loop starts; the loop never blocks on
//! any of it.

use std::sync::Arc;
use std::sync::atomic::{
    AtomicBool, AtomicU8, AtomicU64,
    Ordering::{AcqRel, Acquire, Relaxed, Release},
};

use crossbeam::queue::ArrayQueue;

use crate::control::ModeKind;
use crate::io::actuator::{Axis, MAX_AXES};
use crate::io::frame_tap::FrameTap;
use crate::rt::command::Command;
use crate::rt::lease::{ClientId, Expiry, LeaseState};
use crate::rt::snapshot::SnapshotSlot;
use crate::rt::supervisor::State;

// What goes through the queues and the status block, at the paths every client has used.
pub use crate::rt::messages::{Ack, Applied, AppliedAt, CommandError, Envelope, TareRefusal};
pub use crate::rt::sample::Sample;
pub use crate::rt::status::{AxisSnapshot, LoopStatus, StatusSnapshot};

/// Commands waiting for the next cycle boundary.
pub const COMMAND_QUEUE: usize = 64;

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
        self.status.boundary.write(|| {
            for (axis, state, mode) in axes {
                self.status.publish_state_mode(axis, state, mode);
            }
            self.lease.publish(lease);
        });
    }

    /// `read` (of the lease and the status block) again until no boundary published during it, so a
    /// `status` never shows half of one: an expired lease with the mode from before its fallback, or a
    /// held one with the fallback's mode. Bounded: after `BOUNDARY_READS` tries the last read is taken
    /// (a loop stalled inside its publish must not hang the socket).
    pub fn boundary_consistent<T>(&self, read: impl FnMut() -> T) -> T {
        self.status.boundary.read_bounded(BOUNDARY_READS, read)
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
