//! Service side, not 1 kHz: the `sead-ecat-recovery` thread brings a segment whose SubDevice left OP back
//! to OP, away from the loop. The loop hands it the segment's IO ([`SegmentIo`]: the group in its OP
//! typestate and the PDU link that carries its frames) at a cycle boundary and keeps its fault latched
//! (zero torque, no exchange) while the segment is away; this thread acknowledges the AL error (SAFE-OP +
//! acknowledge), exchanges zero outputs with the drive disabled, requests OP, waits for the whole group
//! in OP, and hands the IO back. The loop takes it back at its next cycle boundary; `seactl reset` then
//! clears the latched fault and `enable` enables the drive again, in the same process.
//!
//! The handover is one pointer slot each way ([`Slot`], an `AtomicPtr` to the one boxed `SegmentIo` made
//! at start-up): the loop's side is an atomic swap and an unpark (a futex wake), no lock, no allocation.

use core::ptr;
use core::sync::atomic::{AtomicBool, AtomicPtr, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::{JoinHandle, Thread};
use std::time::Duration;

use ethercrab::error::Error;
use ethercrab::{MainDevice, SubDeviceState};

use super::raw::PduLink;
use super::{MAX_SUBDEVICES, OpGroup};
use crate::io::cia402::Command;

/// What travels between the loop and the recovery thread: whoever holds it owns the group and its frames.
pub struct SegmentIo {
    pub group: OpGroup,
    pub pdu: PduLink,
}

// The group and the link move between threads whole: both must be `Send`.
const _: fn() = || {
    fn send<T: Send>() {}
    send::<SegmentIo>();
};

/// One owner's box, passed by pointer: at most one of the two slots holds it.
struct Slot<T = SegmentIo>(AtomicPtr<T>);

impl<T> Slot<T> {
    const fn empty() -> Self {
        Self(AtomicPtr::new(ptr::null_mut()))
    }

    fn put(&self, io: Box<T>) {
        let old = self.0.swap(Box::into_raw(io), Ordering::AcqRel);
        if !old.is_null() {
            // Cannot happen (there is one box); never leak or alias it if it did.
            // SAFETY: a non-null pointer in a slot came from `Box::into_raw` and is owned by the slot.
            drop(unsafe { Box::from_raw(old) });
        }
    }

    fn take(&self) -> Option<Box<T>> {
        let p = self.0.swap(ptr::null_mut(), Ordering::AcqRel);
        // SAFETY: as in `put`; the swap made this the only owner.
        (!p.is_null()).then(|| unsafe { Box::from_raw(p) })
    }
}

impl<T> Drop for Slot<T> {
    fn drop(&mut self) {
        drop(self.take());
    }
}

struct Shared {
    to_recovery: Slot,
    to_loop: Slot,
    stop: AtomicBool,
    recoveries: AtomicU64,
    failures: AtomicU64,
}

/// Why an attempt did not bring the segment back (the segment is handed back anyway; the loop hands it
/// over again while the drive is not in OP).
#[derive(Debug, thiserror::Error)]
pub enum RecoveryError {
    #[error("exchange: {0}")]
    Exchange(Error),
    #[error("no reply within the state timeout")]
    NoReply,
    #[error("AL control of SubDevice {index}: {error}")]
    AlControl { index: usize, error: Error },
    #[error("not in OP within {0:?}")]
    Timeout(Duration),
    #[error("sead is stopping")]
    Stopped,
}

/// The loop's handle on the recovery thread.
pub struct Recovery {
    shared: Arc<Shared>,
    thread: Thread,
    join: Option<JoinHandle<()>>,
}

/// AL control: SAFE-OP with the error acknowledged; OP.
const AL_SAFE_OP_ACK: u16 = 0x0014;
const AL_OP: u16 = 0x0008;
/// Exchanges with zero outputs in SAFE-OP before OP is requested (a drive wants valid outputs first).
const SAFE_OP_CYCLES: u32 = 10;
/// Exchanges with the whole group in OP before the segment goes back to the loop.
const OP_CYCLES: u32 = 10;

impl Recovery {
    /// Start the thread. `timeout`: one attempt's bound; `now`: the monotonic clock (ns).
    pub fn spawn(
        md: &'static MainDevice<'static>,
        timeout: Duration,
        now: fn() -> u64,
    ) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            to_recovery: Slot::empty(),
            to_loop: Slot::empty(),
            stop: AtomicBool::new(false),
            recoveries: AtomicU64::new(0),
            failures: AtomicU64::new(0),
        });
        let s = shared.clone();
        let join = std::thread::Builder::new()
            .name("sead-ecat-recovery".into())
            .spawn(move || serve(&s, md, timeout, now))?;
        Ok(Self {
            shared,
            thread: join.thread().clone(),
            join: Some(join),
        })
    }

    /// Loop side: give the segment to the recovery thread (no lock, no allocation).
    pub fn hand_over(&self, io: Box<SegmentIo>) {
        self.shared.to_recovery.put(io);
        self.thread.unpark();
    }

    /// Loop side, at a cycle boundary: the segment back, once it is in OP again.
    pub fn take_back(&self) -> Option<Box<SegmentIo>> {
        self.shared.to_loop.take()
    }

    /// Segments brought back to OP, attempts that failed.
    pub fn counts(&self) -> (u64, u64) {
        (
            self.shared.recoveries.load(Ordering::Relaxed),
            self.shared.failures.load(Ordering::Relaxed),
        )
    }

    /// End the thread (an attempt under way stops at its next step) and return the segment wherever it is.
    pub fn stop(&mut self) -> Option<Box<SegmentIo>> {
        self.shared.stop.store(true, Ordering::Release);
        self.thread.unpark();
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
        self.shared
            .to_loop
            .take()
            .or_else(|| self.shared.to_recovery.take())
    }
}

impl Drop for Recovery {
    fn drop(&mut self) {
        drop(self.stop());
    }
}

fn serve(shared: &Shared, md: &'static MainDevice<'static>, timeout: Duration, now: fn() -> u64) {
    while !shared.stop.load(Ordering::Acquire) {
        let Some(mut io) = shared.to_recovery.take() else {
            std::thread::park_timeout(Duration::from_millis(100));
            continue;
        };
        tracing::warn!("EtherCAT: a SubDevice left OP; bringing the segment back to OP");
        let t0 = now();
        match back_to_op(&mut io, md, timeout, now, &shared.stop) {
            Ok(()) => {
                shared.recoveries.fetch_add(1, Ordering::Relaxed);
                tracing::info!(
                    "EtherCAT: segment back in OP after {} ms; the fault stays latched until reset, then enable",
                    (now() - t0) / 1_000_000
                );
            }
            Err(e) => {
                shared.failures.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("EtherCAT: segment not back in OP ({e}); trying again");
                if !shared.stop.load(Ordering::Acquire) {
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
        }
        shared.to_loop.put(io);
    }
}

/// Every SubDevice's outputs zero: for the drive that is controlword 0 = disable voltage and target
/// torque 0 (`Outputs` of sead's mapping), for any other SubDevice its outputs off.
fn zero_outputs(io: &SegmentIo, md: &MainDevice<'_>) {
    debug_assert_eq!(Command::DisableVoltage.controlword(), 0);
    for sd in io.group.iter(md) {
        sd.io_raw_mut().outputs().fill(0);
    }
}

/// One process-data exchange with zero outputs: whether the group is in OP, and which SubDevice is not.
fn exchange(
    io: &mut SegmentIo,
    md: &MainDevice<'_>,
    deadline: u64,
    now: fn() -> u64,
) -> Result<(bool, [bool; MAX_SUBDEVICES]), RecoveryError> {
    zero_outputs(io, md);
    let SegmentIo { group, pdu } = io;
    match pdu.run(group.tx_rx_dc(md), Some(deadline), now) {
        Some(Ok(r)) => {
            let mut not_op = [false; MAX_SUBDEVICES];
            for (flag, s) in not_op.iter_mut().zip(r.subdevice_states.iter()) {
                *flag = *s != SubDeviceState::Op;
            }
            Ok((r.all_op(), not_op))
        }
        Some(Err(e)) => Err(RecoveryError::Exchange(e)),
        None => Err(RecoveryError::NoReply),
    }
}

fn al_control(
    io: &mut SegmentIo,
    md: &MainDevice<'_>,
    index: usize,
    value: u16,
    deadline: u64,
    now: fn() -> u64,
) -> Result<(), RecoveryError> {
    let SegmentIo { group, pdu } = io;
    let sd = group
        .subdevice(md, index)
        .map_err(|error| RecoveryError::AlControl { index, error })?;
    match pdu.run(sd.register_write(0x0120u16, value), Some(deadline), now) {
        Some(Ok(_)) => Ok(()),
        Some(Err(error)) => Err(RecoveryError::AlControl { index, error }),
        None => Err(RecoveryError::NoReply),
    }
}

fn back_to_op(
    io: &mut SegmentIo,
    md: &MainDevice<'_>,
    timeout: Duration,
    now: fn() -> u64,
    stop: &AtomicBool,
) -> Result<(), RecoveryError> {
    let deadline = now() + timeout.as_nanos() as u64;
    let tick = || std::thread::sleep(Duration::from_millis(1));
    let check = || {
        if stop.load(Ordering::Acquire) {
            Err(RecoveryError::Stopped)
        } else if now() >= deadline {
            Err(RecoveryError::Timeout(timeout))
        } else {
            Ok(())
        }
    };
    let (_, not_op) = exchange(io, md, deadline, now)?;
    let away = || (0..MAX_SUBDEVICES).filter(|&i| not_op[i]);
    for i in away() {
        al_control(io, md, i, AL_SAFE_OP_ACK, deadline, now)?;
    }
    for _ in 0..SAFE_OP_CYCLES {
        check()?;
        exchange(io, md, deadline, now)?;
        tick();
    }
    for i in away() {
        al_control(io, md, i, AL_OP, deadline, now)?;
    }
    let mut in_op = 0;
    while in_op < OP_CYCLES {
        check()?;
        let (all_op, _) = exchange(io, md, deadline, now)?;
        in_op = if all_op { in_op + 1 } else { 0 };
        tick();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_slot_hands_one_box_over_once() {
        let slot = Slot::<u32>::empty();
        assert!(slot.take().is_none());
        slot.put(Box::new(7));
        assert_eq!(slot.take().as_deref(), Some(&7));
        assert!(slot.take().is_none(), "taken once");
        // Across threads: the box arrives whole.
        let slot = Arc::new(Slot::<[u64; 64]>::empty());
        let s = slot.clone();
        std::thread::spawn(move || s.put(Box::new([3; 64])))
            .join()
            .expect("thread");
        assert_eq!(slot.take().map(|b| b.iter().sum::<u64>()), Some(192));
        // One still in a slot when it goes is dropped, not leaked (Miri would see a leak).
        slot.put(Box::new([1; 64]));
    }
}
