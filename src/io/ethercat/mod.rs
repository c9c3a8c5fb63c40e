//! 1 kHz path (the cycle) and start-up (`start`). EtherCAT as an [`ActuatorIo`]: one CiA 402 drive in
//! cyclic synchronous torque with the sensor board's values mapped into its inputs, through ethercrab's
//! MainDevice. A cycle: `begin_cycle` exchanges the process data once (one LRW with the AL status read in
//! the same frame: the outputs written by the previous `end_cycle` go out, the inputs come back) and gives
//! them to the sans-IO [`link::DriveLink`]; `end_cycle` writes the next outputs into the image.
//!
//! Who owns what: [`start::bring_up`] (service side, before the loop) owns the group through INIT →
//! PRE-OP (CoE configuration) → SAFE-OP → OP and hands the OP group to [`EthercatActuators`], which the
//! loop thread owns from then on. Dropping it (after the loop's safe stop) sends zero torque with the
//! drive disabled and takes the segment back to INIT.
//!
//! Architecture invariant: no SDO and no state change on the loop thread while the loop runs; the cycle
//! allocates nothing of its own (what ethercrab's std PDU path costs per cycle is in docs/performance.md).

pub mod link;
pub mod pdo;
pub mod raw;
pub mod start;

use core::time::Duration;

use ethercrab::subdevice_group::Op;
use ethercrab::{DefaultLock, MainDevice, SubDeviceGroup, SubDeviceState};

use crate::io::actuator::{ActuatorIo, Axis, DriveCommand, Feedback, LinkReport};
use link::{DriveLink, Exchange};
use raw::{PduLink, TxRxStats};

pub use link::{EcatFault, LinkConfig, LinkStats};
pub use start::{EthercatSetup, StartError, SubDeviceSelect};

/// SubDevices one segment may have.
pub const MAX_SUBDEVICES: usize = 8;
/// Bytes of the segment's process-data image.
pub const MAX_PDI: usize = 128;

/// The group in OP, as the loop drives it.
pub type OpGroup = SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, Op>;

/// One drive on an EtherCAT segment: one axis.
pub struct EthercatActuators {
    md: &'static MainDevice<'static>,
    group: Option<OpGroup>,
    /// The drive's index in the group.
    index: usize,
    link: DriveLink,
    now: fn() -> u64,
    /// When this cycle's inputs came back (input-to-command).
    inputs_at_ns: Option<u64>,
    last_round_trip_ns: u64,
    state_timeout: Duration,
    /// The loop thread waits this long at most for the exchange (ethercrab's own PDU timeout is the
    /// start-up's, longer).
    cycle_timeout_ns: u64,
    pdu: PduLink,
}

/// The segment in OP as start-up hands it over: the MainDevice, its PDU link, the group and the drive's
/// index in it.
pub struct Segment {
    pub md: &'static MainDevice<'static>,
    pub pdu: PduLink,
    pub group: OpGroup,
    pub index: usize,
}

impl EthercatActuators {
    /// `now`: the monotonic clock (ns), to bound the exchange (`cycle_timeout`) and to time it.
    pub fn new(
        segment: Segment,
        link: DriveLink,
        now: fn() -> u64,
        cycle_timeout: Duration,
        state_timeout: Duration,
    ) -> Self {
        let Segment {
            md,
            pdu,
            group,
            index,
        } = segment;
        Self {
            md,
            group: Some(group),
            index,
            link,
            now,
            inputs_at_ns: None,
            last_round_trip_ns: 0,
            state_timeout,
            cycle_timeout_ns: cycle_timeout.as_nanos() as u64,
            pdu,
        }
    }

    /// The EtherCAT-level fault behind the neutral one.
    pub fn fault(&self) -> Option<EcatFault> {
        self.link.fault()
    }

    pub fn stats(&self) -> LinkStats {
        self.link.stats()
    }

    /// Frames sent, received, and late replies dropped.
    pub fn frame_stats(&self) -> TxRxStats {
        self.pdu.stats()
    }

    /// Send-to-reply time of the latest exchange (ns).
    pub fn last_round_trip_ns(&self) -> u64 {
        self.last_round_trip_ns
    }

    fn exchange(&mut self) {
        let Some(group) = &self.group else {
            self.link.on_exchange(Exchange::Lost);
            return;
        };
        let t0 = (self.now)();
        let r = self.pdu.run(
            group.tx_rx(self.md),
            Some(t0 + self.cycle_timeout_ns),
            self.now,
        );
        let t1 = (self.now)();
        self.last_round_trip_ns = t1.saturating_sub(t0);
        let Some(Ok(resp)) = r else {
            self.inputs_at_ns = None;
            self.link.on_exchange(Exchange::Lost);
            return;
        };
        self.inputs_at_ns = Some(t1);
        let in_op = resp.subdevice_states.get(self.index) == Some(&SubDeviceState::Op);
        match group.subdevice(self.md, self.index) {
            Ok(sd) => {
                let io = sd.io_raw();
                self.link.on_exchange(Exchange::Reply {
                    working_counter: resp.working_counter,
                    in_op,
                    inputs: io.inputs(),
                });
            }
            Err(_) => self.link.on_exchange(Exchange::Lost),
        }
    }

    fn write_outputs(&mut self, now_ns: u64) {
        match self
            .group
            .as_ref()
            .map(|g| g.subdevice(self.md, self.index))
        {
            Some(Ok(sd)) => {
                let mut io = sd.io_raw_mut();
                self.link.fill_outputs(now_ns, io.outputs());
            }
            _ => self
                .link
                .fill_outputs(now_ns, &mut [0u8; pdo::OUTPUT_BYTES]),
        }
    }

    /// Zero torque, drive disabled, segment to INIT (after the loop stopped; blocking).
    pub fn shut_down(&mut self) {
        let Some(group) = self.group.take() else {
            return;
        };
        let md = self.md;
        if let Ok(sd) = group.subdevice(md, self.index) {
            let mut io = sd.io_raw_mut();
            let off = pdo::Outputs {
                controlword: crate::io::cia402::Command::DisableVoltage.controlword(),
                target_torque: 0,
            };
            let _ = off.encode(io.outputs());
        }
        let now = self.now;
        for _ in 0..3 {
            let _ = self.pdu.run(group.tx_rx(md), None, now);
            std::thread::sleep(Duration::from_millis(1));
        }
        let timeout = self.state_timeout;
        let r = self.pdu.run(
            async {
                let g = group.into_safe_op(md).await?;
                let g = g.into_pre_op(md).await?;
                g.into_init(md).await
            },
            None,
            now,
        );
        match r {
            Some(Ok(_)) => tracing::info!("EtherCAT: zero torque, drive disabled, segment in INIT"),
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
        1
    }

    fn begin_cycle(&mut self, _now_ns: u64) -> LinkReport {
        // A lost frame is not a link error by itself: `DriveLink` latches one after
        // `ethercat.lost_cycles` in a row.
        self.exchange();
        LinkReport {
            error: false,
            input_to_command_ns: None,
        }
    }

    fn feedback(&self, axis: Axis) -> &Feedback {
        if axis == Axis::FIRST {
            self.link.feedback()
        } else {
            &Feedback::DISCONNECTED
        }
    }

    fn set_command(&mut self, axis: Axis, command: DriveCommand) {
        if axis == Axis::FIRST {
            self.link.set_command(command);
        }
    }

    fn end_cycle(&mut self, now_ns: u64) -> LinkReport {
        self.write_outputs(now_ns);
        LinkReport {
            error: false,
            input_to_command_ns: self.inputs_at_ns.map(|t| (self.now)().saturating_sub(t)),
        }
    }
}
