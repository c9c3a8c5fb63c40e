//! 1 kHz path. [`CanActuators`]: the [`ActuatorIo`] of one CiA 402 drive on CANopen plus the sensor board's
//! frame, over any [`Bus`] (the embedded simulator's `SimBus`, vcan, can0). A cycle: SYNC → collect the
//! sensor and drive frames until the deadline → decode; then the commands → the master's RPDO1.
//!
//! Architecture invariant: the only IO is the bus; the protocol state machines get the cycle's grid time as
//! a number. The wall clock is read only to bound the collect phase and to time input-to-command latency.
//! No allocation after `new`.

use core::time::Duration;

use crate::fixed::FixedVec;
use crate::io::actuator::{
    ActuatorFault, ActuatorIo, Axis, DriveCommand, DriveIdentity, DrivePhase, DriveStatus,
    Feedback, LinkReport, MAX_AXES, Power,
};
use crate::io::can::{Bus, BusEvent, CanErrorKind, Outbox, Received};
use crate::io::canopen::master::{self, DriveConfig, DriveMaster, MasterPhase};
use crate::io::canopen::nmt::{encode_sync, is_sync};
use crate::io::canopen::{CobKind, classify};
use crate::io::cia402::{self, Cia402State};
use crate::io::sensor::{
    SensorDecoder, SensorError, SensorLayout, SensorMeasurement, SensorParamError, SensorScaling,
};

/// Frames one axis' master may queue in one cycle (RPDO1, heartbeat, SDO traffic during start-up).
const OUTBOX: usize = 16;

/// One axis on the bus: its drive and its sensor board, validated by the configuration layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CanAxisSetup {
    pub drive: DriveConfig,
    pub sensor_layout: SensorLayout,
    pub sensor_scaling: SensorScaling,
}

/// Everything the CAN implementation needs: the axes on this bus (in the loop's order) and the collect
/// deadline they share.
#[derive(Clone, Debug, PartialEq)]
pub struct CanSetup {
    pub axes: Vec<CanAxisSetup>,
    /// How long after SYNC the cycle waits for the sensor and drive frames of every axis.
    pub collect_deadline: Duration,
}

/// Why the CAN actuators could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CanSetupError {
    #[error("sensor board: {0}")]
    Sensor(#[from] SensorParamError),
    #[error("drive node id: {0}")]
    Node(#[from] crate::io::canopen::BadNodeId),
    #[error("{0} axes: one bus serves 1 to {MAX_AXES}")]
    Axes(usize),
}

/// The CANopen master's latched fault, as the loop sees it.
pub fn neutral_fault(f: master::DriveFault) -> ActuatorFault {
    use master::DriveFault as F;
    match f {
        F::Sdo(_) | F::Mismatch { .. } | F::NotCia402(_) | F::NoRatedTorque => {
            ActuatorFault::StartUp
        }
        F::RatedTorqueMismatch { .. } => ActuatorFault::StartUp,
        F::HeartbeatLost => ActuatorFault::LinkLost,
        F::NmtChanged(_) => ActuatorFault::LeftOperation,
        F::Drive(statusword) => ActuatorFault::Drive { code: statusword },
        F::Emcy(e) => ActuatorFault::Drive { code: e.code },
        F::EnableTimeout(s) => ActuatorFault::EnableTimeout(s),
        F::Bus(_) => ActuatorFault::LinkError,
        F::Rebooted => ActuatorFault::Rebooted,
        F::LeftOperationEnabled(sw) => ActuatorFault::LeftEnabled {
            voltage_enabled: sw & cia402::sw::VOLTAGE_ENABLED != 0,
            quick_stop: Cia402State::from_statusword(sw) == Some(Cia402State::QuickStopActive),
        },
        F::UndefinedStatusword(sw) => ActuatorFault::UndefinedStatus(sw),
        F::TpdoMissing(_) => ActuatorFault::FeedbackMissing,
    }
}

fn drive_status(s: &master::DriveStatus) -> DriveStatus {
    DriveStatus {
        phase: match s.phase {
            MasterPhase::Starting => DrivePhase::Starting,
            MasterPhase::Running => DrivePhase::Running,
            MasterPhase::Failed => DrivePhase::Failed,
        },
        state: s.state,
        torque_enabled: s.torque_enabled,
        fault: s.fault.map(neutral_fault),
        torque_actual_nm: s.torque_actual_nm,
        position_counts: s.position_actual_counts,
        voltage_enabled: s.statusword & cia402::sw::VOLTAGE_ENABLED != 0,
        identity: s.identity.map(|i| DriveIdentity {
            vendor_id: i.vendor_id,
            product_code: i.product_code,
        }),
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Collected {
    sensor: Option<SensorMeasurement>,
    sensor_rx_ns: Option<u64>,
    /// The transport's receive timestamp of that frame.
    sensor_stamp_ns: Option<u64>,
    implausible: bool,
    /// Samples lost before this cycle's (by the counter).
    lost: u16,
    restarted: bool,
    /// Frames of an earlier SYNC that came this cycle (dropped).
    late: u16,
}

/// Where the sensor board's counter should be: counter `counter` belonged to SYNC number `sync`.
#[derive(Clone, Copy, Debug)]
struct CounterAnchor {
    counter: u8,
    sync: u64,
}

/// How far (SYNCs) the board's counter may run ahead of the SYNCs sent before a counter back at 0 counts as
/// a board restart rather than its wrap.
const RESTART_SLACK_SYNCS: u64 = 2;

/// One axis' drive master, sensor decoder and what it gathered this cycle.
struct CanAxis {
    master: DriveMaster,
    sensors: SensorDecoder,
    /// The power last asked for (the master is told on changes only).
    power: Power,
    torque_nm: f64,
    collected: Collected,
    /// The master was running when this cycle's inputs were gathered.
    running_at_begin: bool,
    /// The drive ran when this cycle's collect began: its TPDO1 is awaited.
    want_tpdo: bool,
    /// This cycle's TPDO1 (after the SYNC) came.
    got_tpdo: bool,
    anchor: Option<CounterAnchor>,
    release_asked: bool,
}

/// CiA 402 drives (CANopen, cyclic synchronous torque) and their sensor boards on one CAN bus, one axis
/// each: one SYNC for all, collect until every axis reported or the deadline, then every RPDO1.
pub struct CanActuators<B: Bus> {
    bus: B,
    /// Built in `new`, never resized.
    units: Vec<CanAxis>,
    out: Outbox<OUTBOX>,
    collect: Duration,
    now: fn() -> u64,
    /// Set where the bus gives kernel receive timestamps: the clock they are on (SocketCAN: CLOCK_REALTIME).
    stamp_clock: Option<fn() -> u64>,
    axes: FixedVec<Feedback, MAX_AXES>,
    /// sead's own heartbeat (every master produces it; one per cycle goes out).
    master_heartbeat_id: Option<u32>,
    /// SYNCs sent; every board samples (and counts) once per SYNC.
    syncs: u64,
    /// Sensor frames dropped because they belonged to an earlier SYNC.
    late_frames: u64,
    /// Set where the bus hands back the frames this endpoint sends (SocketCAN `CAN_RAW_RECV_OWN_MSGS`):
    /// SYNC echoes read so far.
    sync_echo: Option<SyncEcho>,
}

impl CanAxis {
    /// Whether a sensor frame with `counter` belongs to this cycle's SYNC; notes a board restart (a counter
    /// back at 0 further on than the SYNCs sent since the last accepted sample allow). Without the SYNC's echo, lateness is
    /// judged by the counter against the SYNCs sent (the board counts once per SYNC); with the echo, the
    /// echo has judged it already and a board that missed a SYNC is simply followed.
    fn sensor_frame_is_current(&mut self, syncs: u64, echo: bool, counter: u8) -> bool {
        let c = &mut self.collected;
        let modulus = self.sensors.counter_modulus();
        let here = CounterAnchor {
            counter,
            sync: syncs,
        };
        let Some(a) = self.anchor else {
            self.anchor = Some(here);
            return true;
        };
        let elapsed = syncs.saturating_sub(a.sync);
        let expected = ((u64::from(a.counter) + elapsed) % u64::from(modulus)) as u16;
        let counter16 = u16::from(counter);
        // The board counts once per SYNC: a continuous stream cannot have advanced more than the SYNCs
        // sent since the last accepted sample. A counter back at 0 that did is a board that started over.
        let advance = (counter16 + modulus - u16::from(a.counter)) % modulus;
        // The slack: an anchor taken a SYNC or two off (a late frame accepted in a stalled cycle) must not
        // turn the counter's ordinary wrap to 0 into a "restart" (seen in the emulated guest at the first
        // wrap). A real restart that lands within the slack is still caught by the deflection check.
        if counter == 0 && u64::from(advance) > elapsed + RESTART_SLACK_SYNCS {
            // A board that starts over: its counter (and its encoder) begin again.
            c.restarted = true;
            self.sensors.restart();
        } else if !echo && counter16 != expected {
            let behind = (expected + modulus - counter16) % modulus;
            if behind < modulus / 2 {
                // An earlier SYNC's sample, late: not this cycle's.
                c.late = c.late.saturating_add(1);
                return false;
            }
        }
        self.anchor = Some(here);
        true
    }
}

#[derive(Clone, Copy, Debug)]
struct SyncEcho {
    seen: u64,
}

impl<B: Bus> CanActuators<B> {
    /// Everything sized and validated here; `now` is the monotonic clock (ns) bounding the collect phase.
    pub fn new(bus: B, setup: &CanSetup, now: fn() -> u64) -> Result<Self, CanSetupError> {
        if setup.axes.is_empty() || setup.axes.len() > MAX_AXES {
            return Err(CanSetupError::Axes(setup.axes.len()));
        }
        let mut units = Vec::with_capacity(setup.axes.len());
        let mut axes = FixedVec::filled_with(Feedback::DISCONNECTED);
        for a in &setup.axes {
            let master = DriveMaster::new(a.drive);
            axes.push(Feedback {
                sensor: None,
                sensor_implausible: false,
                sensor_lost: 0,
                sensor_restarted: false,
                sensor_late: 0,
                drive: drive_status(&master.status()),
            });
            units.push(CanAxis {
                sensors: SensorDecoder::new(a.sensor_layout, a.sensor_scaling)?,
                master,
                power: if a.drive.enable_on_start {
                    Power::On
                } else {
                    Power::Off
                },
                torque_nm: 0.0,
                collected: Collected::default(),
                running_at_begin: false,
                want_tpdo: false,
                got_tpdo: false,
                anchor: None,
                release_asked: false,
            });
        }
        Ok(Self {
            bus,
            units,
            out: Outbox::new(),
            collect: setup.collect_deadline,
            now,
            stamp_clock: None,
            axes,
            master_heartbeat_id: setup.axes[0]
                .drive
                .supervision
                .map(|s| 0x700 + u32::from(s.master_node.get())),
            syncs: 0,
            late_frames: 0,
            sync_echo: None,
        })
    }

    /// The bus returns this endpoint's own frames in the order the kernel received them (SocketCAN with
    /// `receive_own`): a sensor frame or TPDO1 received before this cycle's SYNC echo belongs to an earlier
    /// SYNC and is not this cycle's (sensor frames are dropped and counted as late).
    pub fn expect_sync_echo(&mut self) {
        self.sync_echo = Some(SyncEcho { seen: self.syncs });
    }

    /// Sensor frames dropped so far because they came after their own SYNC's cycle.
    pub fn late_sensor_frames(&self) -> u64 {
        self.late_frames
    }

    /// Measure input-to-command latency from the kernel's receive timestamps, which are on `clock` (for
    /// SocketCAN, CLOCK_REALTIME), instead of from the moment the cycle read the frame.
    pub fn measure_from_kernel_timestamps(&mut self, clock: fn() -> u64) {
        self.stamp_clock = Some(clock);
    }

    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// The bus itself (tests inject frames and move a simulated clock).
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    /// Axis 0's CANopen master, for diagnostics (an SDO of the caller's own once it runs).
    pub fn master_mut(&mut self) -> &mut DriveMaster {
        &mut self.units[0].master
    }

    /// Give the bus back (benchmarks replay what it recorded).
    pub fn into_bus(self) -> B {
        self.bus
    }

    /// Axis 0's CANopen master, for diagnostics beyond the transport-neutral status.
    pub fn master(&self) -> &DriveMaster {
        &self.units[0].master
    }

    /// The CANopen master of `axis`.
    pub fn master_of(&self, axis: Axis) -> Option<&DriveMaster> {
        self.units.get(axis.index()).map(|u| &u.master)
    }

    fn refresh_drives(&mut self) {
        for (u, f) in self.units.iter().zip(self.axes.as_mut_slice()) {
            f.drive = drive_status(&u.master.status());
        }
    }

    /// From the earliest sensor frame's arrival to now (the worst axis): the kernel's receive stamp where
    /// asked for and given, else the moment the cycle read the frame.
    fn input_to_command_ns(&self) -> Option<u64> {
        self.units
            .iter()
            .filter(|u| u.running_at_begin)
            .filter_map(|u| {
                let c = &u.collected;
                match (self.stamp_clock, c.sensor_stamp_ns) {
                    (Some(clock), Some(stamp)) => Some(clock().saturating_sub(stamp)),
                    _ => c.sensor_rx_ns.map(|rx| (self.now)().saturating_sub(rx)),
                }
            })
            .max()
    }

    /// Every axis has its sensor sample and, where its drive runs, its TPDO1.
    fn all_reported(&self) -> bool {
        self.units
            .iter()
            .all(|u| u.collected.sensor.is_some() && (u.got_tpdo || !u.want_tpdo))
    }

    /// One received frame or bus event, to the axis it belongs to.
    fn dispatch(&mut self, rx: Received, t_ns: u64, bus_error: &mut bool) {
        // With the SYNC's own echo: what the kernel received before it belongs to an earlier SYNC.
        let after_sync = self.sync_echo.is_none_or(|e| e.seen == self.syncs);
        let echo = self.sync_echo.is_some();
        let f = match rx.event {
            BusEvent::Frame(f) if echo && is_sync(&f) => {
                if let Some(e) = &mut self.sync_echo {
                    e.seen += 1;
                }
                return;
            }
            BusEvent::Frame(f) => f,
            ev => {
                if ev == BusEvent::Error(CanErrorKind::BusOff) {
                    *bus_error = true;
                }
                for u in &mut self.units {
                    u.master.handle(&ev, t_ns);
                }
                return;
            }
        };
        if let Some(u) = self
            .units
            .iter_mut()
            .find(|u| u.sensors.is_sensor_frame(&f))
        {
            if !after_sync {
                u.collected.late = u.collected.late.saturating_add(1);
                self.late_frames += 1;
                return;
            }
            if let Some(n) = u.sensors.counter_of(&f) {
                let late_before = u.collected.late;
                if !u.sensor_frame_is_current(self.syncs, echo, n) {
                    self.late_frames += u64::from(u.collected.late - late_before);
                    return;
                }
            }
            match u.sensors.decode(&f) {
                Ok(s) => {
                    let c = &mut u.collected;
                    c.lost = c.lost.saturating_add(s.lost_before);
                    c.sensor = Some(s);
                    c.sensor_rx_ns = Some((self.now)());
                    c.sensor_stamp_ns = rx.timestamp_ns;
                }
                Err(SensorError::SpringOutOfRange(_) | SensorError::JointOutOfRange(_)) => {
                    u.collected.implausible = true;
                }
                Err(_) => {}
            }
            return;
        }
        let ev = BusEvent::Frame(f);
        for u in &mut self.units {
            // An earlier SYNC's TPDO1 still updates the drive's state, but does not end this cycle's wait
            // for its own.
            u.got_tpdo |= after_sync && classify(&f, u.master.config().node) == CobKind::Tpdo1;
            u.master.handle(&ev, t_ns);
        }
    }

    /// Gather every axis' frames until all reported or the deadline; `true` on a bus error.
    fn collect(&mut self, t_ns: u64) -> bool {
        for u in &mut self.units {
            u.collected = Collected::default();
            u.got_tpdo = false;
            u.want_tpdo = u.master.status().phase == MasterPhase::Running;
        }
        let deadline = (self.now)() + self.collect.as_nanos() as u64;
        let mut bus_error = false;
        loop {
            loop {
                match self.bus.try_recv() {
                    Ok(Some(rx)) => self.dispatch(rx, t_ns, &mut bus_error),
                    Ok(None) => break,
                    Err(_) => {
                        bus_error = true;
                        break;
                    }
                }
            }
            if self.all_reported() {
                break;
            }
            let now = (self.now)();
            if now >= deadline || bus_error {
                break;
            }
            if self.bus.wait(Duration::from_nanos(deadline - now)).is_err() {
                bus_error = true;
                break;
            }
        }
        bus_error
    }
}

impl<B: Bus> ActuatorIo for CanActuators<B> {
    fn axes(&self) -> usize {
        self.axes.len()
    }

    fn begin_cycle(&mut self, now_ns: u64) -> LinkReport {
        // SYNC: every drive and sensor board samples now.
        self.out.clear();
        self.out.push(encode_sync());
        let mut error = self.out.flush_to(&mut self.bus).is_err();
        if !error {
            self.syncs += 1;
        }
        error |= self.collect(now_ns);
        for (u, f) in self.units.iter_mut().zip(self.axes.as_mut_slice()) {
            let status = u.master.status();
            u.running_at_begin = status.phase == MasterPhase::Running;
            let c = &u.collected;
            *f = Feedback {
                sensor: c.sensor,
                sensor_implausible: c.implausible,
                sensor_lost: c.lost,
                sensor_restarted: c.restarted,
                sensor_late: c.late,
                drive: drive_status(&status),
            };
        }
        LinkReport {
            error,
            input_to_command_ns: None,
        }
    }

    fn feedback(&self, axis: Axis) -> &Feedback {
        self.axes
            .get(axis.index())
            .unwrap_or(&Feedback::DISCONNECTED)
    }

    fn set_command(&mut self, axis: Axis, command: DriveCommand) {
        let Some(u) = self.units.get_mut(axis.index()) else {
            return;
        };
        match command.power {
            Power::FaultReset => u.master.request_fault_reset(),
            p if p == u.power => {}
            p => {
                match p {
                    Power::On => u.master.request_enable(),
                    Power::QuickStop => u.master.quick_stop(),
                    _ => u.master.request_disable(),
                }
                u.power = p;
            }
        }
        u.torque_nm = command.torque_nm;
    }

    fn end_cycle(&mut self, now_ns: u64) -> LinkReport {
        let mut error = false;
        let mut heartbeat_sent = false;
        for u in &mut self.units {
            u.master.set_target_torque_nm(u.torque_nm);
            self.out.clear();
            u.master.poll(now_ns, &mut self.out);
            // Every master produces sead's heartbeat on the same grid: one copy per cycle serves every drive.
            for f in self.out.frames() {
                if Some(f.id()) == self.master_heartbeat_id {
                    if heartbeat_sent {
                        continue;
                    }
                    heartbeat_sent = true;
                }
                error |= self.bus.send(f).is_err();
            }
        }
        self.out.clear();
        let input_to_command_ns = self.input_to_command_ns();
        self.refresh_drives();
        LinkReport {
            error,
            input_to_command_ns,
        }
    }

    fn request_release(&mut self) {
        for u in &mut self.units {
            if !u.release_asked {
                u.release_asked = true;
                u.master.request_release();
            }
        }
    }

    fn released(&self) -> bool {
        self.units.iter().all(|u| {
            matches!(u.master.status().release, master::Release::Done { .. })
                || u.master.status().phase != MasterPhase::Running
        })
    }
}
