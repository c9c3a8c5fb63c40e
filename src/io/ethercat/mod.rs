//! 1 kHz path (the cycle) and start-up (`start`). EtherCAT as an [`ActuatorIo`]: one CiA 402 drive per
//! axis in cyclic synchronous torque with its sensor board's values mapped into its inputs, all on one
//! segment (one group) through ethercrab's MainDevice. A cycle: `begin_cycle` exchanges the process data
//! of every drive at once (one LRW for the whole image with the AL status read in the same frame: the
//! outputs written by the previous `end_cycle` go out, the inputs come back) and gives each drive's part
//! to its sans-IO [`link::DriveLink`]; `end_cycle` writes every axis' next outputs into the image.
//!
//! Who owns the group (ethercrab's typestate, consumed by state changes): [`start::bring_up`] (service
//! side, before the loop) owns it through INIT → PRE-OP (CoE configuration) → SAFE-OP → OP and hands the
//! OP group with its PDU link ([`SegmentIo`]) to [`EthercatActuators`], which the loop thread owns from
//! then on. When any drive's AL state, read in every exchange, is not OP, its link latches the fault
//! (zero torque; the other drives see the working counter short, and then the segment away, so every
//! axis latches a fault of its own besides the group policy) and the loop hands the `SegmentIo` to the
//! `sead-ecat-recovery` thread ([`recovery`]), which brings the whole segment back to OP and hands it
//! back; the loop takes it at a cycle boundary. Dropping
//! `EthercatActuators` (after the loop's safe stop) takes the segment back from wherever it is, sends
//! zero torque with every drive disabled and takes the segment back to INIT.
//!
//! Architecture invariant: no SDO and no state change on the loop thread while the loop runs; the cycle
//! allocates nothing of its own and takes no lock (the handover is an atomic pointer swap).

pub mod clock;
pub mod link;
pub mod pdo;
pub mod raw;
pub mod recovery;
pub mod start;

use core::time::Duration;
use std::sync::Arc;

use ethercrab::subdevice_group::{HasDc, Op};
use ethercrab::{DefaultLock, MainDevice, SubDeviceGroup, SubDeviceState};

use crate::io::actuator::{ActuatorIo, Axis, DriveCommand, Feedback, LinkReport, MAX_AXES};
use crate::io::frame_tap::{Direction, FrameTap, ProcessData, Wire};
use link::Exchange;
use raw::{PduLink, TxRxStats};
use recovery::Recovery;
pub use recovery::SegmentIo;

pub use link::{EcatFault, LinkConfig, LinkStats};
pub use start::{AxisDrive, DriveSetup, EthercatSetup, StartError, SubDeviceSelect};

/// SubDevices one segment may have.
pub const MAX_SUBDEVICES: usize = 8;
/// Bytes of the segment's process-data image (`MAX_AXES` drives of sead's mapping take 168).
pub const MAX_PDI: usize = 256;

/// The group in OP, as the loop drives it (with a DC reference clock; SYNC0 if `dc_sync0`).
pub type OpGroup = SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, Op, HasDc>;

/// The drives of one EtherCAT segment, one per axis.
pub struct EthercatActuators {
    md: &'static MainDevice<'static>,
    /// `None` while the recovery thread has it (or after shut-down).
    io: Option<Box<SegmentIo>>,
    recovery: Recovery,
    /// The link's counts when it was last here.
    frame_stats: TxRxStats,
    /// Per axis (fixed at `new`): its drive's index in the group and its link.
    drives: Vec<AxisDrive>,
    now: fn() -> u64,
    /// When this cycle's inputs came back (input-to-command).
    inputs_at_ns: Option<u64>,
    last_round_trip_ns: u64,
    state_timeout: Duration,
    /// The loop thread waits this long at most for the exchange (ethercrab's own PDU timeout is the
    /// start-up's, longer).
    cycle_timeout_ns: u64,
    /// Where each drive's process data goes for a recording (`tap_frames`).
    tap: Option<Arc<FrameTap>>,
}

/// The segment in OP as start-up hands it over: the MainDevice, its PDU link, the group and each axis'
/// drive in it.
pub struct Segment {
    pub md: &'static MainDevice<'static>,
    pub pdu: PduLink,
    pub group: OpGroup,
    pub drives: Vec<AxisDrive>,
}

impl EthercatActuators {
    /// `now`: the monotonic clock (ns), to bound the exchange (`cycle_timeout`) and to time it. The one
    /// allocation: the box the segment's IO travels in between the loop and `recovery`. At most
    /// `MAX_AXES` drives (more are not served).
    pub fn new(
        segment: Segment,
        recovery: Recovery,
        now: fn() -> u64,
        cycle_timeout: Duration,
        state_timeout: Duration,
    ) -> Self {
        let Segment {
            md,
            pdu,
            group,
            mut drives,
        } = segment;
        drives.truncate(MAX_AXES);
        Self {
            md,
            io: Some(Box::new(SegmentIo { group, pdu })),
            recovery,
            frame_stats: TxRxStats::default(),
            drives,
            now,
            inputs_at_ns: None,
            last_round_trip_ns: 0,
            state_timeout,
            cycle_timeout_ns: cycle_timeout.as_nanos() as u64,
            tap: None,
        }
    }

    /// The first axis' EtherCAT-level fault behind the neutral one.
    pub fn fault(&self) -> Option<EcatFault> {
        self.axis_fault(Axis::FIRST)
    }

    /// An axis' EtherCAT-level fault (`None` for an axis it does not have).
    pub fn axis_fault(&self, axis: Axis) -> Option<EcatFault> {
        self.drives.get(axis.index()).and_then(|d| d.link.fault())
    }

    /// The first axis' link counts (the working counter and frames are the segment's, the same on every
    /// axis).
    pub fn stats(&self) -> LinkStats {
        self.axis_stats(Axis::FIRST)
    }

    pub fn axis_stats(&self, axis: Axis) -> LinkStats {
        self.drives
            .get(axis.index())
            .map_or_else(LinkStats::default, |d| d.link.stats())
    }

    /// Frames sent, received, and late replies dropped (as of the latest cycle the segment was here).
    pub fn frame_stats(&self) -> TxRxStats {
        self.io
            .as_ref()
            .map_or(self.frame_stats, |io| io.pdu.stats())
    }

    /// Segments brought back to OP by the recovery thread, and its attempts that failed.
    pub fn recoveries(&self) -> (u64, u64) {
        self.recovery.counts()
    }

    /// Whether the segment is with the recovery thread now.
    pub fn recovering(&self) -> bool {
        self.io.is_none()
    }

    /// Send-to-reply time of the latest exchange (ns).
    pub fn last_round_trip_ns(&self) -> u64 {
        self.last_round_trip_ns
    }

    /// One exchange for every drive; `Some(every drive in OP)` from a reply.
    fn exchange(&mut self) -> Option<bool> {
        let Some(io) = self.io.as_deref_mut() else {
            for d in &mut self.drives {
                d.link.on_exchange(Exchange::Away);
            }
            return None;
        };
        let SegmentIo { group, pdu } = io;
        let t0 = (self.now)();
        let r = pdu.run(
            group.tx_rx_dc(self.md),
            Some(t0 + self.cycle_timeout_ns),
            self.now,
        );
        let t1 = (self.now)();
        self.last_round_trip_ns = t1.saturating_sub(t0);
        let Some(Ok(resp)) = r else {
            self.inputs_at_ns = None;
            for d in &mut self.drives {
                d.link.on_exchange(Exchange::Lost);
            }
            return None;
        };
        self.inputs_at_ns = Some(t1);
        let tap = self.tap.as_deref().filter(|t| t.is_on());
        let mut all_op = true;
        for (axis, d) in self.drives.iter_mut().enumerate() {
            let in_op = resp.subdevice_states.get(d.index) == Some(&SubDeviceState::Op);
            all_op &= in_op;
            match group.subdevice(self.md, d.index) {
                Ok(sd) => {
                    let io = sd.io_raw();
                    if let Some(t) = tap {
                        let pd = ProcessData::new(
                            axis as u8,
                            io.inputs(),
                            resp.working_counter,
                            Some(resp.extra.dc_system_time),
                        );
                        t.put(t1, None, 0, Direction::Rx, Wire::ProcessData(pd));
                    }
                    d.link.on_exchange(Exchange::Reply {
                        working_counter: resp.working_counter,
                        in_op,
                        inputs: io.inputs(),
                    });
                }
                Err(_) => d.link.on_exchange(Exchange::Lost),
            }
        }
        Some(all_op)
    }

    /// At the cycle boundary: the segment back from the recovery thread if it is done.
    fn take_back(&mut self) {
        if self.io.is_none()
            && let Some(io) = self.recovery.take_back()
        {
            self.io = Some(io);
        }
    }

    /// A drive is not in OP: the segment goes to the recovery thread (the faults are latched already).
    fn hand_over(&mut self) {
        if let Some(io) = self.io.take() {
            self.frame_stats = io.pdu.stats();
            self.inputs_at_ns = None;
            self.recovery.hand_over(io);
        }
    }

    fn write_outputs(&mut self, now_ns: u64) {
        let tap = self.tap.as_deref().filter(|t| t.is_on());
        for (axis, d) in self.drives.iter_mut().enumerate() {
            match self
                .io
                .as_ref()
                .map(|io| io.group.subdevice(self.md, d.index))
            {
                Some(Ok(sd)) => {
                    let mut io = sd.io_raw_mut();
                    d.link.fill_outputs(now_ns, io.outputs());
                    if let Some(t) = tap {
                        // Written into the image now; on the wire with the next exchange.
                        let pd = ProcessData::new(axis as u8, io.outputs(), 0, None);
                        t.put((self.now)(), None, 0, Direction::Tx, Wire::ProcessData(pd));
                    }
                }
                _ => d.link.fill_outputs(now_ns, &mut [0u8; pdo::OUTPUT_BYTES]),
            }
        }
    }

    /// Zero torque, every drive disabled, segment to INIT (after the loop stopped; blocking).
    pub fn shut_down(&mut self) {
        let Some(io) = self.io.take().or_else(|| self.recovery.stop()) else {
            return;
        };
        // The working counter and the frames are the segment's (the same on every axis); not in OP is
        // the sum over the drives.
        let s = self.stats();
        let not_op: u64 = self.drives.iter().map(|d| d.link.stats().not_op).sum();
        let (recoveries, failed) = self.recovery.counts();
        tracing::info!(
            "EtherCAT: {} drive{}, {} exchanges, {} working-counter errors, {} lost, {not_op} not in OP, {} cycles away, {recoveries} recoveries ({failed} failed attempts)",
            self.drives.len(),
            if self.drives.len() == 1 { "" } else { "s" },
            s.exchanges,
            s.wrong_wkc,
            s.lost,
            s.away
        );
        let SegmentIo { group, mut pdu } = *io;
        let md = self.md;
        for d in &self.drives {
            if let Ok(sd) = group.subdevice(md, d.index) {
                let mut io = sd.io_raw_mut();
                let off = pdo::Outputs {
                    controlword: crate::io::cia402::Command::DisableVoltage.controlword(),
                    target_torque: 0,
                };
                let _ = off.encode(io.outputs());
            }
        }
        let now = self.now;
        for _ in 0..3 {
            let _ = pdu.run(group.tx_rx_dc(md), None, now);
            std::thread::sleep(Duration::from_millis(1));
        }
        let timeout = self.state_timeout;
        let r = pdu.run(
            async {
                let g = group.into_safe_op(md).await?;
                let g = g.into_pre_op(md).await?;
                g.into_init(md).await
            },
            None,
            now,
        );
        match r {
            Some(Ok(_)) if self.drives.len() == 1 => {
                tracing::info!("EtherCAT: zero torque, drive disabled, segment in INIT")
            }
            Some(Ok(_)) => tracing::info!(
                "EtherCAT: zero torque, drive disabled on all {} axes, segment in INIT",
                self.drives.len()
            ),
            Some(Err(e)) => {
                tracing::warn!("EtherCAT: segment not back to INIT ({e}; timeout {timeout:?})")
            }
            None => {}
        }
    }
}

impl Drop for EthercatActuators {
    fn drop(&mut self) {
        self.shut_down();
    }
}

impl ActuatorIo for EthercatActuators {
    fn axes(&self) -> usize {
        self.drives.len()
    }

    fn begin_cycle(&mut self, _now_ns: u64) -> LinkReport {
        // A lost frame is not a link error by itself: `DriveLink` latches one after
        // `ethercat.lost_cycles` in a row. A drive out of OP is latched by its `DriveLink` and the
        // segment recovered off this thread.
        self.take_back();
        if self.exchange() == Some(false) {
            self.hand_over();
        }
        LinkReport {
            error: false,
            input_to_command_ns: None,
        }
    }

    fn feedback(&self, axis: Axis) -> &Feedback {
        self.drives
            .get(axis.index())
            .map_or(&Feedback::DISCONNECTED, |d| d.link.feedback())
    }

    fn set_command(&mut self, axis: Axis, command: DriveCommand) {
        if let Some(d) = self.drives.get_mut(axis.index()) {
            d.link.set_command(command);
        }
    }

    fn tap_frames(&mut self, tap: Arc<FrameTap>) {
        self.tap = Some(tap);
    }

    fn end_cycle(&mut self, now_ns: u64) -> LinkReport {
        self.write_outputs(now_ns);
        LinkReport {
            error: false,
            input_to_command_ns: self.inputs_at_ns.map(|t| (self.now)().saturating_sub(t)),
        }
    }
}
