//! 1 kHz path (the loop's half: a copy into storage allocated at start-up, an atomic store). What exact
//! replay (`sea-sim replay`) needs from the running loop beyond its outputs: each cycle's inputs
//! (`CycleInputs`, carried in every `Sample`) and, when a recording starts mid-run, the loop's whole state
//! at one cycle boundary (`LoopSnapshot`), handed over through `SnapshotSlot`.
//!
//! The slot: the service asks (`request`), the loop copies its state in at its next cycle boundary
//! (`offer`, no allocation, no lock: the storage is a `Box` made in `Channels::new`), the service takes a
//! copy out (`take`). Only one side touches the storage in each of the slot's states.

use std::cell::UnsafeCell;
use std::sync::atomic::{
    AtomicU8,
    Ordering::{AcqRel, Acquire, Release},
};

use serde::{Deserialize, Serialize};

use crate::io::actuator::{DriveStatus, Feedback, LinkReport, MAX_AXES};
use crate::rt::axis::AxisState;
use crate::rt::lease::{ClientId, Lease};

/// What the loop read in one cycle besides its own state: with the commands it applied (their acks) and
/// a snapshot, enough to step it again offline and get the same commands bit for bit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleInputs {
    /// The cycle's grid time (ns since the loop started) and whether it started late.
    pub t_ns: u64,
    pub overrun: bool,
    /// The loop was stopping (a safe stop asked) when this cycle began.
    pub stopping: bool,
    /// The disable line's sequence this boundary applied, if it applied one.
    pub disable_taken: Option<u64>,
    /// The lease renewal and hang-up forwarded by the socket (client ids, 0 = none).
    pub lease_renew: ClientId,
    pub lease_gone: ClientId,
    /// Commands this boundary took from the queue (each is recorded with its ack).
    pub commands: u8,
    /// `begin_cycle`'s report, `end_cycle`'s error flag.
    pub begin: LinkReport,
    pub end_error: bool,
    /// This axis' feedback as the actuators served it after `begin_cycle` (before the tare) ...
    pub feedback: Feedback,
    /// ... and its drive after `end_cycle` (what an enable or a tare at the next boundary reads).
    pub drive_after: DriveStatus,
}

impl CycleInputs {
    /// Before any cycle ran.
    pub const NONE: CycleInputs = CycleInputs {
        t_ns: 0,
        overrun: false,
        stopping: false,
        disable_taken: None,
        lease_renew: 0,
        lease_gone: 0,
        commands: 0,
        begin: LinkReport {
            error: false,
            input_to_command_ns: None,
        },
        end_error: false,
        feedback: Feedback::DISCONNECTED,
        drive_after: Feedback::DISCONNECTED.drive,
    };
}

/// A reset waiting for the drives (and every other cause) to clear.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct PendingReset {
    pub(crate) env: crate::rt::messages::Envelope,
    pub(crate) at: crate::rt::messages::AppliedAt,
    pub(crate) cycles_left: u32,
}

/// The loop's whole state at one cycle boundary, before the cycle `cycle` runs: with the configuration
/// it was built from, everything that decides its future outputs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopSnapshot {
    /// The next cycle to run (its count since the loop started).
    pub cycle: u64,
    /// Axes in the loop (the first `axes` entries of `axis` and `feedback`).
    pub axes: usize,
    pub(crate) axis: [Option<AxisState>; MAX_AXES],
    /// What the actuators serve before the cycle's `begin_cycle` (the previous cycle's feedback: an
    /// enable or a tare applied at the boundary reads it).
    pub(crate) feedback: [Feedback; MAX_AXES],
    pub(crate) peer_reacted: bool,
    pub(crate) pending_reset: Option<PendingReset>,
    pub(crate) lease: Option<Lease>,
    pub(crate) disable_seen: u64,
    pub(crate) stopping: bool,
}

impl LoopSnapshot {
    pub const EMPTY: LoopSnapshot = LoopSnapshot {
        cycle: 0,
        axes: 0,
        axis: [None; MAX_AXES],
        feedback: [Feedback::DISCONNECTED; MAX_AXES],
        peer_reacted: false,
        pending_reset: None,
        lease: None,
        disable_seen: 0,
        stopping: false,
    };

    /// The feedback the actuators served before the snapshot's cycle, per axis.
    pub fn feedback(&self) -> &[Feedback] {
        &self.feedback[..self.axes.min(MAX_AXES)]
    }
}

const IDLE: u8 = 0;
const ASKED: u8 = 1;
const READY: u8 = 2;

/// One snapshot in flight between the service and the loop.
pub struct SnapshotSlot {
    state: AtomicU8,
    storage: Box<UnsafeCell<LoopSnapshot>>,
}

// The storage is written by the loop only in `ASKED` and read by the service only in `READY`; the
// state's Release / Acquire pairs order those accesses.
unsafe impl Sync for SnapshotSlot {}

impl Default for SnapshotSlot {
    fn default() -> Self {
        Self {
            state: AtomicU8::new(IDLE),
            storage: Box::new(UnsafeCell::new(LoopSnapshot::EMPTY)),
        }
    }
}

impl SnapshotSlot {
    /// Service side: ask the loop for a snapshot at its next cycle boundary (one not yet taken is
    /// discarded).
    pub fn request(&self) {
        let _ = self.state.compare_exchange(READY, ASKED, AcqRel, Acquire);
        let _ = self.state.compare_exchange(IDLE, ASKED, AcqRel, Acquire);
    }

    /// Loop side: whether a snapshot is asked for.
    pub fn asked(&self) -> bool {
        self.state.load(Acquire) == ASKED
    }

    /// Loop side: fill the snapshot (only while asked; `fill` must not allocate).
    pub fn offer(&self, fill: impl FnOnce(&mut LoopSnapshot)) {
        if self.asked() {
            // SAFETY: in `ASKED` only the loop touches the storage (see the `Sync` impl).
            fill(unsafe { &mut *self.storage.get() });
            self.state.store(READY, Release);
        }
    }

    /// Service side: the snapshot, once the loop has written it (the slot is free again after).
    pub fn take(&self) -> Option<LoopSnapshot> {
        if self.state.load(Acquire) != READY {
            return None;
        }
        // SAFETY: in `READY` only the service touches the storage.
        let s = unsafe { *self.storage.get() };
        self.state.store(IDLE, Release);
        Some(s)
    }

    /// Service side: a recording that asked stopped before the loop answered.
    pub fn cancel(&self) {
        let _ = self.state.compare_exchange(ASKED, IDLE, AcqRel, Acquire);
        let _ = self.state.compare_exchange(READY, IDLE, AcqRel, Acquire);
    }
}
