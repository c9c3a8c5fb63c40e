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
use crate::io::can::{Bus, BusEvent, CanErrorKind, Outbox};
use crate::io::canopen::master::{self, DriveConfig, DriveMaster, MasterPhase};
use crate::io::canopen::nmt::{encode_sync, is_sync};
use crate::io::canopen::{CobKind, classify};
use crate::io::cia402::{self, Cia402State};
use crate::io::sensor::{
    SensorDecoder, SensorError, SensorLayout, SensorMeasurement, SensorParamError, SensorScaling,
};

/// Frames one cycle may queue (SYNC, RPDO1, SDO traffic during start-up).
const OUTBOX: usize = 16;

/// Everything the CAN implementation needs, validated by the configuration layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CanSetup {
    pub drive: DriveConfig,
    pub sensor_layout: SensorLayout,
    pub sensor_scaling: SensorScaling,
    /// How long after SYNC the cycle waits for the sensor and drive frames.
    pub collect_deadline: Duration,
}

/// Why the CAN actuators could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CanSetupError {
    #[error("sensor board: {0}")]
    Sensor(#[from] SensorParamError),
    #[error("drive node id: {0}")]
    Node(#[from] crate::io::canopen::BadNodeId),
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
    bus_error: bool,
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

/// One drive (CANopen, CiA 402 in cyclic synchronous torque) and one sensor board on a CAN bus: one axis.
pub struct CanActuators<B: Bus> {
    bus: B,
    master: DriveMaster,
    sensors: SensorDecoder,
    out: Outbox<OUTBOX>,
    collect: Duration,
    now: fn() -> u64,
    /// Set where the bus gives kernel receive timestamps: the clock they are on (SocketCAN: CLOCK_REALTIME).
    stamp_clock: Option<fn() -> u64>,
    axes: FixedVec<Feedback, MAX_AXES>,
    /// The power last asked for (the master is told on changes only).
    power: Power,
    torque_nm: f64,
    collected: Collected,
    /// The master was running when this cycle's inputs were gathered.
    running_at_begin: bool,
    /// SYNCs sent; the board samples (and counts) once per SYNC.
    syncs: u64,
    anchor: Option<CounterAnchor>,
    /// Sensor frames dropped because they belonged to an earlier SYNC.
    late_frames: u64,
    release_asked: bool,
    /// Set where the bus hands back the frames this endpoint sends (SocketCAN `CAN_RAW_RECV_OWN_MSGS`):
    /// SYNC echoes read so far.
    sync_echo: Option<SyncEcho>,
}

#[derive(Clone, Copy, Debug)]
struct SyncEcho {
    seen: u64,
}

impl<B: Bus> CanActuators<B> {
    /// Everything sized and validated here; `now` is the monotonic clock (ns) bounding the collect phase.
    pub fn new(bus: B, setup: &CanSetup, now: fn() -> u64) -> Result<Self, CanSetupError> {
        let master = DriveMaster::new(setup.drive);
        let sensors = SensorDecoder::new(setup.sensor_layout, setup.sensor_scaling)?;
        let mut axes = FixedVec::filled_with(Feedback::DISCONNECTED);
        axes.push(Feedback {
            sensor: None,
            sensor_implausible: false,
            sensor_lost: 0,
            sensor_restarted: false,
            sensor_late: 0,
            drive: drive_status(&master.status()),
        });
        Ok(Self {
            bus,
            master,
            sensors,
            out: Outbox::new(),
            collect: setup.collect_deadline,
            now,
            stamp_clock: None,
            axes,
            power: if setup.drive.enable_on_start {
                Power::On
            } else {
                Power::Off
            },
            torque_nm: 0.0,
            collected: Collected::default(),
            running_at_begin: false,
            syncs: 0,
            anchor: None,
            late_frames: 0,
            release_asked: false,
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

    /// Whether a sensor frame with `counter` belongs to this cycle's SYNC; notes a board restart (a counter
    /// back at 0 further on than the SYNCs sent since the last accepted sample allow). Without the SYNC's echo, lateness is
    /// judged by the counter against the SYNCs sent (the board counts once per SYNC); with the echo, the
    /// echo has judged it already and a board that missed a SYNC is simply followed.
    fn sensor_frame_is_current(&mut self, counter: u8, c: &mut Collected) -> bool {
        let modulus = self.sensors.counter_modulus();
        let here = CounterAnchor {
            counter,
            sync: self.syncs,
        };
        let Some(a) = self.anchor else {
            self.anchor = Some(here);
            return true;
        };
        let elapsed = self.syncs.saturating_sub(a.sync);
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
        } else if self.sync_echo.is_none() && counter16 != expected {
            let behind = (expected + modulus - counter16) % modulus;
            if behind < modulus / 2 {
                // An earlier SYNC's sample, late: not this cycle's.
                c.late = c.late.saturating_add(1);
                self.late_frames += 1;
                return false;
            }
        }
        self.anchor = Some(here);
        true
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

    /// The CANopen master, for diagnostics (an SDO of the caller's own once it runs).
    pub fn master_mut(&mut self) -> &mut DriveMaster {
        &mut self.master
    }

    /// Give the bus back (benchmarks replay what it recorded).
    pub fn into_bus(self) -> B {
        self.bus
    }

    /// The CANopen master, for diagnostics beyond the transport-neutral status.
    pub fn master(&self) -> &DriveMaster {
        &self.master
    }

    fn refresh_drive(&mut self) {
        let drive = drive_status(&self.master.status());
        if let Some(f) = self.axes.get_mut(Axis::FIRST.index()) {
            f.drive = drive;
        }
    }

    /// From the sensor frame's arrival to now: the kernel's receive stamp where asked for and given, else
    /// the moment the cycle read the frame.
    fn input_to_command_ns(&self) -> Option<u64> {
        let c = &self.collected;
        match (self.stamp_clock, c.sensor_stamp_ns) {
            (Some(clock), Some(stamp)) => Some(clock().saturating_sub(stamp)),
            _ => c.sensor_rx_ns.map(|rx| (self.now)().saturating_sub(rx)),
        }
    }

    fn collect(&mut self, t_ns: u64) -> Collected {
        let mut c = Collected::default();
        let want_tpdo = self.master.status().phase == MasterPhase::Running;
        let node = self.master.config().node;
        let deadline = (self.now)() + self.collect.as_nanos() as u64;
        let mut got_tpdo = false;
        loop {
            loop {
                let rx = match self.bus.try_recv() {
                    Ok(Some(rx)) => rx,
                    Ok(None) => break,
                    Err(_) => {
                        c.bus_error = true;
                        break;
                    }
                };
                // With the SYNC's own echo: what the kernel received before it belongs to an earlier SYNC.
                let after_sync = self.sync_echo.is_none_or(|e| e.seen == self.syncs);
                match rx.event {
                    BusEvent::Frame(f) if self.sync_echo.is_some() && is_sync(&f) => {
                        if let Some(e) = &mut self.sync_echo {
                            e.seen += 1;
                        }
                    }
                    BusEvent::Frame(f) if self.sensors.is_sensor_frame(&f) && !after_sync => {
                        c.late = c.late.saturating_add(1);
                        self.late_frames += 1;
                    }
                    BusEvent::Frame(f)
                        if self.sensors.is_sensor_frame(&f)
                            && self
                                .sensors
                                .counter_of(&f)
                                .is_some_and(|n| !self.sensor_frame_is_current(n, &mut c)) => {}
                    BusEvent::Frame(f) if self.sensors.is_sensor_frame(&f) => match self
                        .sensors
                        .decode(&f)
                    {
                        Ok(s) => {
                            c.lost = c.lost.saturating_add(s.lost_before);
                            c.sensor = Some(s);
                            c.sensor_rx_ns = Some((self.now)());
                            c.sensor_stamp_ns = rx.timestamp_ns;
                        }
                        Err(SensorError::SpringOutOfRange(_) | SensorError::JointOutOfRange(_)) => {
                            c.implausible = true;
                        }
                        Err(_) => {}
                    },
                    ev => {
                        if let BusEvent::Frame(f) = ev {
                            // An earlier SYNC's TPDO1 still updates the drive's state, but does not end
                            // this cycle's wait for its own.
                            got_tpdo |= after_sync && classify(&f, node) == CobKind::Tpdo1;
                        }
                        if ev == BusEvent::Error(CanErrorKind::BusOff) {
                            c.bus_error = true;
                        }
                        self.master.handle(&ev, t_ns);
                    }
                }
            }
            if c.sensor.is_some() && (got_tpdo || !want_tpdo) {
                break;
            }
            let now = (self.now)();
            if now >= deadline || c.bus_error {
                break;
            }
            if self.bus.wait(Duration::from_nanos(deadline - now)).is_err() {
                c.bus_error = true;
                break;
            }
        }
        c
    }
}

impl<B: Bus> ActuatorIo for CanActuators<B> {
    fn axes(&self) -> usize {
        self.axes.len()
    }

    fn begin_cycle(&mut self, now_ns: u64) -> LinkReport {
        // SYNC: the drive and the sensor board sample now.
        self.out.clear();
        self.out.push(encode_sync());
        let mut error = self.out.flush_to(&mut self.bus).is_err();
        if !error {
            self.syncs += 1;
        }
        self.collected = self.collect(now_ns);
        error |= self.collected.bus_error;
        let status = self.master.status();
        self.running_at_begin = status.phase == MasterPhase::Running;
        if let Some(f) = self.axes.get_mut(Axis::FIRST.index()) {
            *f = Feedback {
                sensor: self.collected.sensor,
                sensor_implausible: self.collected.implausible,
                sensor_lost: self.collected.lost,
                sensor_restarted: self.collected.restarted,
                sensor_late: self.collected.late,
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
        if axis.index() >= self.axes.len() {
            return;
        }
        match command.power {
            Power::FaultReset => self.master.request_fault_reset(),
            p if p == self.power => {}
            p => {
                match p {
                    Power::On => self.master.request_enable(),
                    Power::QuickStop => self.master.quick_stop(),
                    _ => self.master.request_disable(),
                }
                self.power = p;
            }
        }
        self.torque_nm = command.torque_nm;
    }

    fn end_cycle(&mut self, now_ns: u64) -> LinkReport {
        self.master.set_target_torque_nm(self.torque_nm);
        self.out.clear();
        self.master.poll(now_ns, &mut self.out);
        let error = self.out.flush_to(&mut self.bus).is_err();
        let input_to_command_ns = if self.running_at_begin {
            self.input_to_command_ns()
        } else {
            None
        };
        self.refresh_drive();
        LinkReport {
            error,
            input_to_command_ns,
        }
    }

    fn request_release(&mut self) {
        if !self.release_asked {
            self.release_asked = true;
            self.master.request_release();
        }
    }

    fn released(&self) -> bool {
        matches!(self.master.status().release, master::Release::Done { .. })
            || self.master.status().phase != MasterPhase::Running
    }
}
