//! 1 kHz path. [`CanActuators`]: the [`ActuatorIo`] of CiA 402 drives on CANopen plus their sensor boards'
//! frames, over one or several [`Bus`]es of one kind (the embedded simulator's `SimBus`, vcan, can0). A
//! cycle: one SYNC per bus, back to back → collect the sensor and drive frames on every bus until each axis
//! reported or its bus's deadline → decode; then the commands → the masters' RPDO1s.
//!
//! Architecture invariant: the only IO is the bus; the protocol state machines get the cycle's grid time as
//! a number. The wall clock is read only to bound the collect phase and to time input-to-command latency.
//! No allocation after `new`.

use core::time::Duration;
use std::sync::Arc;

use crate::fixed::FixedVec;
use crate::io::actuator::{
    ActuatorFault, ActuatorIo, Axis, DriveCommand, DrivePhase, DriveStatus, Feedback, LinkReport,
    MAX_AXES, Power,
};
use crate::io::can::{Bus, BusEvent, CanErrorKind, Outbox, Received};
use crate::io::canopen::master::{self, DriveConfig, DriveMaster, MasterPhase};
use crate::io::canopen::nmt::{encode_sync, is_sync};
use crate::io::canopen::{CobKind, classify};
use crate::io::cia402::{self, Cia402State};
use crate::io::frame_tap::{Direction, FrameTap, Wire};
use crate::io::sensor::{
    SensorDecoder, SensorError, SensorLayout, SensorMeasurement, SensorParamError, SensorScaling,
};

/// Frames one axis' master may queue in one cycle (RPDO1, heartbeat, SDO traffic during start-up).
const OUTBOX: usize = 16;

/// Most CAN buses one `CanActuators` drives (each its own SYNC, collect deadline and budget).
pub const MAX_BUSES: usize = 4;

/// One axis on the bus: its drive and its sensor board, validated by the configuration layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CanAxisSetup {
    /// The index of its bus (in the order the buses are given to `CanActuators::on_buses`).
    pub bus: usize,
    pub drive: DriveConfig,
    pub sensor_layout: SensorLayout,
    pub sensor_scaling: SensorScaling,
}

/// Everything the CAN implementation needs: the axes (in the loop's order, each naming its bus) and each
/// bus's collect deadline.
#[derive(Clone, Debug, PartialEq)]
pub struct CanSetup {
    pub axes: Vec<CanAxisSetup>,
    /// Per bus: how long after its SYNC the cycle waits for the sensor and drive frames of its axes.
    pub collect_deadlines: Vec<Duration>,
}

/// Why the CAN actuators could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CanSetupError {
    #[error("sensor board: {0}")]
    Sensor(#[from] SensorParamError),
    #[error("drive node id: {0}")]
    Node(#[from] crate::io::canopen::BadNodeId),
    #[error("{0} axes: the actuators serve 1 to {MAX_AXES}")]
    Axes(usize),
    #[error(
        "{buses} buses given for {deadlines} collect deadlines (1 to {MAX_BUSES} buses, one deadline each)"
    )]
    Buses { buses: usize, deadlines: usize },
    #[error("an axis is on bus {bus}, and there are {buses} buses")]
    AxisBus { bus: usize, buses: usize },
    #[error("bus {0} has no axis")]
    EmptyBus(usize),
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
        identity: s.identity,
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
    /// Its bus (an index into `CanActuators::lines`).
    bus: usize,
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

/// One CAN bus and what the cycle keeps of it.
struct CanLine<B: Bus> {
    bus: B,
    collect: Duration,
    /// SYNCs sent on it; every board on it samples (and counts) once per SYNC.
    syncs: u64,
    /// Set where the bus hands back the frames this endpoint sends (SocketCAN `CAN_RAW_RECV_OWN_MSGS`):
    /// SYNC echoes read so far.
    sync_echo: Option<SyncEcho>,
    /// This cycle: a bus error was seen.
    error: bool,
    /// This cycle's collect phase: until then (monotonic ns).
    deadline_ns: u64,
}

/// CiA 402 drives (CANopen, cyclic synchronous torque) and their sensor boards on one or several CAN buses,
/// one axis each: one SYNC per bus (back to back), collect on every bus until every axis reported or its
/// bus's deadline, then every RPDO1.
pub struct CanActuators<B: Bus> {
    /// Built in `new`, never resized.
    lines: Vec<CanLine<B>>,
    /// Built in `new`, never resized.
    units: Vec<CanAxis>,
    out: Outbox<OUTBOX>,
    now: fn() -> u64,
    /// Set where the bus gives kernel receive timestamps: the clock they are on (SocketCAN: CLOCK_REALTIME).
    stamp_clock: Option<fn() -> u64>,
    axes: FixedVec<Feedback, MAX_AXES>,
    /// sead's own heartbeat (every master produces it; one per cycle and bus goes out).
    master_heartbeat_id: Option<u32>,
    /// Sensor frames dropped because they belonged to an earlier SYNC.
    late_frames: u64,
    /// Where every frame sent and received goes for a recording (`tap_frames`).
    tap: Option<Arc<FrameTap>>,
}

/// `wire` on `tap` if a recording asks for frames (the clock is read only then).
fn tap_put(
    tap: Option<&FrameTap>,
    now: fn() -> u64,
    bus: usize,
    direction: Direction,
    wire: Wire,
    stamp_ns: Option<u64>,
) {
    if let Some(t) = tap
        && t.is_on()
    {
        t.put(now(), stamp_ns, bus as u8, direction, wire);
    }
}

/// A received event as the tap shows it.
fn rx_wire(rx: &Received) -> Wire {
    match rx.event {
        BusEvent::Frame(f) => Wire::Can(f),
        BusEvent::Error(e) => Wire::CanError(e),
    }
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
    /// Every axis on one bus; `now` is the monotonic clock (ns) bounding the collect phase.
    pub fn new(bus: B, setup: &CanSetup, now: fn() -> u64) -> Result<Self, CanSetupError> {
        Self::on_buses(vec![bus], setup, now)
    }

    /// The axes on `buses` (each axis names its bus by index); everything sized and validated here.
    pub fn on_buses(
        buses: Vec<B>,
        setup: &CanSetup,
        now: fn() -> u64,
    ) -> Result<Self, CanSetupError> {
        if setup.axes.is_empty() || setup.axes.len() > MAX_AXES {
            return Err(CanSetupError::Axes(setup.axes.len()));
        }
        let n = buses.len();
        if n == 0 || n > MAX_BUSES || n != setup.collect_deadlines.len() {
            return Err(CanSetupError::Buses {
                buses: n,
                deadlines: setup.collect_deadlines.len(),
            });
        }
        if let Some(a) = setup.axes.iter().find(|a| a.bus >= n) {
            return Err(CanSetupError::AxisBus {
                bus: a.bus,
                buses: n,
            });
        }
        if let Some(b) = (0..n).find(|&b| setup.axes.iter().all(|a| a.bus != b)) {
            return Err(CanSetupError::EmptyBus(b));
        }
        let lines = buses
            .into_iter()
            .zip(&setup.collect_deadlines)
            .map(|(bus, &collect)| CanLine {
                bus,
                collect,
                syncs: 0,
                sync_echo: None,
                error: false,
                deadline_ns: 0,
            })
            .collect();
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
                bus: a.bus,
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
            lines,
            units,
            out: Outbox::new(),
            now,
            stamp_clock: None,
            axes,
            master_heartbeat_id: setup.axes[0]
                .drive
                .supervision
                .map(|s| 0x700 + u32::from(s.master_node.get())),
            late_frames: 0,
            tap: None,
        })
    }

    /// The bus returns this endpoint's own frames in the order the kernel received them (SocketCAN with
    /// `receive_own`): a sensor frame or TPDO1 received before this cycle's SYNC echo belongs to an earlier
    /// SYNC and is not this cycle's (sensor frames are dropped and counted as late).
    pub fn expect_sync_echo(&mut self) {
        for l in &mut self.lines {
            l.sync_echo = Some(SyncEcho { seen: l.syncs });
        }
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

    /// The first bus.
    pub fn bus(&self) -> &B {
        &self.lines[0].bus
    }

    /// The first bus itself (tests inject frames and move a simulated clock).
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.lines[0].bus
    }

    /// How many buses.
    pub fn buses(&self) -> usize {
        self.lines.len()
    }

    /// Bus `index`.
    pub fn bus_at(&self, index: usize) -> Option<&B> {
        self.lines.get(index).map(|l| &l.bus)
    }

    /// Bus `index` itself.
    pub fn bus_at_mut(&mut self, index: usize) -> Option<&mut B> {
        self.lines.get_mut(index).map(|l| &mut l.bus)
    }

    /// Axis 0's CANopen master, for diagnostics (an SDO of the caller's own once it runs).
    pub fn master_mut(&mut self) -> &mut DriveMaster {
        &mut self.units[0].master
    }

    /// Give the first bus back (benchmarks replay what it recorded).
    pub fn into_bus(self) -> B {
        self.into_buses().swap_remove(0)
    }

    /// Give every bus back, in order.
    pub fn into_buses(self) -> Vec<B> {
        self.lines.into_iter().map(|l| l.bus).collect()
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

    /// Every axis on bus `line` has its sensor sample and, where its drive runs, its TPDO1.
    fn all_reported(&self, line: usize) -> bool {
        self.units
            .iter()
            .filter(|u| u.bus == line)
            .all(|u| u.collected.sensor.is_some() && (u.got_tpdo || !u.want_tpdo))
    }

    /// One frame or bus event received on bus `line`, to the axis on it it belongs to.
    fn dispatch(&mut self, line: usize, rx: Received, t_ns: u64) {
        let l = &mut self.lines[line];
        // With the SYNC's own echo: what the kernel received before it belongs to an earlier SYNC.
        let after_sync = l.sync_echo.is_none_or(|e| e.seen == l.syncs);
        let echo = l.sync_echo.is_some();
        let syncs = l.syncs;
        let f = match rx.event {
            BusEvent::Frame(f) if echo && is_sync(&f) => {
                if let Some(e) = &mut l.sync_echo {
                    e.seen += 1;
                }
                return;
            }
            BusEvent::Frame(f) => f,
            ev => {
                if ev == BusEvent::Error(CanErrorKind::BusOff) {
                    l.error = true;
                }
                for u in self.units.iter_mut().filter(|u| u.bus == line) {
                    u.master.handle(&ev, t_ns);
                }
                return;
            }
        };
        if let Some(u) = self
            .units
            .iter_mut()
            .find(|u| u.bus == line && u.sensors.is_sensor_frame(&f))
        {
            if !after_sync {
                u.collected.late = u.collected.late.saturating_add(1);
                self.late_frames += 1;
                return;
            }
            if let Some(n) = u.sensors.counter_of(&f) {
                let late_before = u.collected.late;
                if !u.sensor_frame_is_current(syncs, echo, n) {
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
        for u in self.units.iter_mut().filter(|u| u.bus == line) {
            // An earlier SYNC's TPDO1 still updates the drive's state, but does not end this cycle's wait
            // for its own.
            u.got_tpdo |= after_sync && classify(&f, u.master.config().node) == CobKind::Tpdo1;
            u.master.handle(&ev, t_ns);
        }
    }

    /// Gather every axis' frames until each reported or its bus's deadline passed; `true` on a bus error.
    /// One wait at a time, on the first bus still waited for: frames of the others queue meanwhile and are
    /// read the moment it is done, so the phase lasts as long as the slowest bus (no poll over several).
    fn collect(&mut self, t_ns: u64) -> bool {
        for u in &mut self.units {
            u.collected = Collected::default();
            u.got_tpdo = false;
            u.want_tpdo = u.master.status().phase == MasterPhase::Running;
        }
        let start = (self.now)();
        for l in &mut self.lines {
            l.deadline_ns = start + l.collect.as_nanos() as u64;
        }
        loop {
            for i in 0..self.lines.len() {
                while !self.lines[i].error {
                    match self.lines[i].bus.try_recv() {
                        Ok(Some(rx)) => {
                            let (tap, now) = (self.tap.as_deref(), self.now);
                            tap_put(tap, now, i, Direction::Rx, rx_wire(&rx), rx.timestamp_ns);
                            self.dispatch(i, rx, t_ns);
                        }
                        Ok(None) => break,
                        Err(_) => self.lines[i].error = true,
                    }
                }
            }
            let now = (self.now)();
            let waiting = (0..self.lines.len()).find(|&i| {
                let l = &self.lines[i];
                !l.error && now < l.deadline_ns && !self.all_reported(i)
            });
            let Some(i) = waiting else { break };
            let l = &mut self.lines[i];
            if l.bus
                .wait(Duration::from_nanos(l.deadline_ns - now))
                .is_err()
            {
                l.error = true;
            }
        }
        self.lines.iter().any(|l| l.error)
    }
}

impl<B: Bus> ActuatorIo for CanActuators<B> {
    fn axes(&self) -> usize {
        self.axes.len()
    }

    fn begin_cycle(&mut self, now_ns: u64) -> LinkReport {
        // SYNC on every bus, back to back: every drive and sensor board samples now.
        let mut error = false;
        for (i, l) in self.lines.iter_mut().enumerate() {
            l.error = false;
            self.out.clear();
            self.out.push(encode_sync());
            if self.out.flush_to(&mut l.bus).is_err() {
                l.error = true;
                error = true;
            } else {
                l.syncs += 1;
                let sync = Wire::Can(encode_sync());
                tap_put(self.tap.as_deref(), self.now, i, Direction::Tx, sync, None);
            }
        }
        self.out.clear();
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
        let mut heartbeat_sent = [false; MAX_BUSES];
        for u in &mut self.units {
            u.master.set_target_torque_nm(u.torque_nm);
            self.out.clear();
            u.master.poll(now_ns, &mut self.out);
            // Every master produces sead's heartbeat on the same grid: one copy per cycle and bus serves
            // every drive on it.
            let bus = &mut self.lines[u.bus].bus;
            for f in self.out.frames() {
                if Some(f.id()) == self.master_heartbeat_id {
                    if heartbeat_sent[u.bus] {
                        continue;
                    }
                    heartbeat_sent[u.bus] = true;
                }
                match bus.send(f) {
                    Ok(()) => {
                        let (tap, now) = (self.tap.as_deref(), self.now);
                        tap_put(tap, now, u.bus, Direction::Tx, Wire::Can(*f), None);
                    }
                    Err(_) => error = true,
                }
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

    fn tap_frames(&mut self, tap: Arc<FrameTap>) {
        self.tap = Some(tap);
    }

    fn released(&self) -> bool {
        self.units.iter().all(|u| {
            matches!(u.master.status().release, master::Release::Done { .. })
                || u.master.status().phase != MasterPhase::Running
        })
    }
}
