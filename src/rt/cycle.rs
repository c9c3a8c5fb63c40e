//! One control cycle, the same code on every bus (in-process simulator, vcan, real CAN): SYNC → collect the
//! sensor and drive frames until the deadline → decode → supervisor → reference → controller → limited
//! command → RPDO1. Queued commands are applied at the cycle boundary. Allocation-free after `new`.
//!
//! Architecture invariant: the only IO is the bus; protocol state machines get the cycle's grid time as a
//! number. The wall clock is read only to bound the collect phase and to time frame-to-command latency.

use core::time::Duration;

use crate::control::filters::FilteredDerivative;
use crate::control::{
    Controller, ForceController, ImpedanceParams, JointState, Mode, PrefilterParams, Reference,
    SetpointFilter, Trajectory,
};
use crate::io::can::{Bus, BusEvent, CanErrorKind, Outbox};
use crate::io::canopen::master::{DriveConfig, DriveFault, DriveMaster, MasterPhase, PdoSetup};
use crate::io::canopen::nmt::encode_sync;
use crate::io::canopen::{CobKind, NodeId, classify};
use crate::io::sensor::{SensorDecoder, SensorError, SensorSample};
use crate::rt::channels::{Ack, Channels, CommandError, Envelope, ModeKind, Sample};
use crate::rt::limiter::SetpointLimiter;
use crate::rt::supervisor::{
    Fault, Observation, Refusal, SensorReading, State, Supervisor, SupervisorParams, Verdict,
};
use crate::service::config::{ReferenceSettings, Settings};
use crate::service::protocol::{Command, Target};

/// Frames one cycle may queue (SYNC, RPDO1, SDO traffic during start-up).
const OUTBOX: usize = 16;
/// Cycles a fault reset waits for the drive to leave its fault state before it is refused.
const RESET_WAIT_CYCLES: u32 = 200;
/// Bandwidth of the joint velocity / acceleration estimate used by the impedance mode (rad/s).
const JOINT_DIFF_BW: f64 = 60.0;

/// Why the cycle could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CycleError {
    #[error("sensor board: {0}")]
    Sensor(#[from] crate::io::sensor::SensorParamError),
    #[error("drive node id: {0}")]
    Node(#[from] crate::io::canopen::BadNodeId),
    #[error("controller: {0}")]
    Control(#[from] crate::control::ControlConfigError),
    #[error("reference: {0}")]
    Reference(#[from] CommandError),
}

/// The joint angle and its filtered derivatives, for impedance control.
#[derive(Clone, Copy, Debug)]
struct JointTracker {
    q: f64,
    dq: FilteredDerivative,
    ddq: FilteredDerivative,
}

impl JointTracker {
    fn update(&mut self, q: f64, dt: f64) {
        self.q = q;
        let v = self.dq.step(q, dt);
        self.ddq.step(v, dt);
    }

    fn state(&self) -> JointState {
        JointState {
            q: self.q,
            dq: self.dq.value(),
            ddq: self.ddq.value(),
        }
    }
}

/// Spring deflection from the encoders, G·θm − r·q, zeroed against the spring pot at the first sample: an
/// estimate independent of the force channel.
#[derive(Clone, Copy, Debug)]
struct Deflection {
    lead_per_rad: f64,
    radius_m: f64,
    k_l: f64,
    offset: Option<f64>,
}

impl Deflection {
    fn of(&mut self, s: &SensorSample) -> f64 {
        let raw = self.lead_per_rad * s.motor_angle_rad - self.radius_m * s.joint_angle_rad;
        let offset = *self.offset.get_or_insert(raw - s.spring_force_n / self.k_l);
        raw - offset
    }
}

fn fingerprint(s: &SensorSample) -> u64 {
    u64::from(s.raw.encoder_counts as u32)
        | u64::from(s.raw.spring_adc) << 32
        | u64::from(s.raw.joint_adc) << 48
}

/// A reset waiting for the drive (and every other cause) to clear.
#[derive(Clone, Copy, Debug)]
struct PendingReset {
    id: u64,
    cycles_left: u32,
}

pub struct ControlCycle<B: Bus> {
    bus: B,
    master: DriveMaster,
    sensors: SensorDecoder,
    supervisor: Supervisor,
    controller: Controller,
    limiter: SetpointLimiter,
    mode: Mode,
    mode_kind: ModeKind,
    /// The tracking target, kept while another mode runs.
    target: Target,
    mode_start_ns: u64,
    prefilter: PrefilterParams,
    joint: JointTracker,
    deflection: Deflection,
    radius_m: f64,
    out: Outbox<OUTBOX>,
    period_s: f64,
    collect: Duration,
    torque_limit_nm: f64,
    force_n: f64,
    drive_wanted: bool,
    pending_reset: Option<PendingReset>,
    cycle: u64,
    now: fn() -> u64,
    /// Set where the bus gives kernel receive timestamps: the clock they are on (SocketCAN: CLOCK_REALTIME).
    stamp_clock: Option<fn() -> u64>,
}

fn initial_target(r: &ReferenceSettings) -> (Target, ModeKind) {
    match *r {
        ReferenceSettings::Constant { force_n } => (Target::Setpoint(force_n), ModeKind::Tracking),
        ReferenceSettings::Sine {
            amplitude_n,
            frequency_hz,
            offset_n,
        } => (
            Target::Sine {
                amplitude_n,
                frequency_hz,
                offset_n,
            },
            ModeKind::Tracking,
        ),
        ReferenceSettings::ZeroForce => (Target::Setpoint(0.0), ModeKind::ZeroForce),
    }
}

impl<B: Bus> ControlCycle<B> {
    /// Everything sized and validated here; `now` is the monotonic clock (ns) bounding the collect phase.
    pub fn new(bus: B, s: &Settings, now: fn() -> u64) -> Result<Self, CycleError> {
        let period_ns = s.cycle.period.as_nanos() as u64;
        let master = DriveMaster::new(DriveConfig {
            node: NodeId::new(s.drive.node_id)?,
            heartbeat_producer_ms: s.drive.heartbeat_producer_ms,
            heartbeat_timeout_ns: s.drive.heartbeat_timeout.as_nanos() as u64,
            sdo_timeout_ns: s.drive.sdo_timeout.as_nanos() as u64,
            transition_timeout_ns: s.drive.state_timeout.as_nanos() as u64,
            pdo_setup: PdoSetup::Configure,
            enable_on_start: false,
        });
        let sensors = SensorDecoder::new(s.sensor.layout, s.sensor.params)?;
        let controller = Controller::new(s.controller)?;
        let prefilter = PrefilterParams {
            rate_limit: s.limits.setpoint_rate_n_per_s,
            ..PrefilterParams::default()
        }
        .validate()?;
        let (target, mode_kind) = initial_target(&s.reference);
        let mut supervisor = Supervisor::new(SupervisorParams::from_settings(s));
        if s.cycle.enable_on_start {
            supervisor.enable().ok();
        }
        let mut c = Self {
            bus,
            master,
            sensors,
            supervisor,
            controller,
            limiter: SetpointLimiter::new(
                s.limits.setpoint_force_n,
                s.limits.setpoint_rate_n_per_s,
            ),
            mode: Mode::ZeroForce,
            mode_kind,
            target,
            mode_start_ns: 0,
            prefilter,
            joint: JointTracker {
                q: 0.0,
                dq: FilteredDerivative::new(JOINT_DIFF_BW),
                ddq: FilteredDerivative::new(JOINT_DIFF_BW),
            },
            deflection: Deflection {
                lead_per_rad: s.actuator.screw_lead_m / (2.0 * std::f64::consts::PI),
                radius_m: s.actuator.joint_radius_m,
                k_l: s.actuator.spring_stiffness_n_per_m,
                offset: None,
            },
            radius_m: s.actuator.joint_radius_m,
            out: Outbox::new(),
            period_s: period_ns as f64 * 1e-9,
            collect: s.cycle.collect_deadline,
            torque_limit_nm: s.limits.torque_nm,
            force_n: 0.0,
            drive_wanted: false,
            pending_reset: None,
            cycle: 0,
            now,
            stamp_clock: None,
        };
        c.mode = c.mode_for(mode_kind, 0.0)?;
        Ok(c)
    }

    pub fn bus(&self) -> &B {
        &self.bus
    }

    /// Measure frame-to-command latency from the kernel's receive timestamps, which are on `clock` (for
    /// SocketCAN, CLOCK_REALTIME), instead of from the moment the loop read the frame.
    pub fn measure_from_kernel_timestamps(&mut self, clock: fn() -> u64) {
        self.stamp_clock = Some(clock);
    }

    /// Give the bus back (benchmarks replay what it recorded).
    pub fn into_bus(self) -> B {
        self.bus
    }

    pub fn state(&self) -> State {
        self.supervisor.state()
    }

    pub fn master(&self) -> &DriveMaster {
        &self.master
    }

    fn mode_for(&self, kind: ModeKind, stiffness_nm_per_rad: f64) -> Result<Mode, CommandError> {
        Ok(match kind {
            ModeKind::ZeroForce => Mode::ZeroForce,
            ModeKind::Impedance => Mode::Impedance(
                ImpedanceParams {
                    stiffness_nm_per_rad,
                    damping_nms_per_rad: 0.0,
                    radius_m: self.radius_m,
                    q0: self.joint.q,
                }
                .validate()?,
            ),
            ModeKind::Tracking => match self.target {
                Target::Setpoint(f) => {
                    let mut sp = SetpointFilter::new(self.prefilter, self.force_n)?;
                    sp.set(f);
                    Mode::Setpoint(sp)
                }
                Target::Sine {
                    amplitude_n,
                    frequency_hz,
                    offset_n,
                } => Mode::Trajectory(
                    Trajectory::Sine {
                        offset: offset_n,
                        amplitude: amplitude_n,
                        hz: frequency_hz,
                    }
                    .validate()?,
                ),
            },
        })
    }

    fn set_mode(&mut self, kind: ModeKind, stiffness: f64, t_ns: u64) -> Result<(), CommandError> {
        self.mode = self.mode_for(kind, stiffness)?;
        self.mode_kind = kind;
        self.mode_start_ns = t_ns;
        Ok(())
    }

    /// Apply one command; `None` when its answer comes in a later cycle (a fault reset).
    fn apply(&mut self, env: Envelope, t_ns: u64) -> Option<Result<(), CommandError>> {
        Some(match env.command {
            Command::Enable => match self.master.status() {
                s if s.phase == MasterPhase::Failed => Err(CommandError::Drive(
                    s.fault.unwrap_or(DriveFault::HeartbeatLost),
                )),
                _ => self.supervisor.enable().map_err(CommandError::from),
            },
            Command::Disable => {
                self.supervisor.disable();
                Ok(())
            }
            Command::Reset => {
                if self.supervisor.state().fault().is_none() {
                    return Some(Err(Refusal::NotFaulted.into()));
                }
                self.master.request_fault_reset();
                self.pending_reset = Some(PendingReset {
                    id: env.id,
                    cycles_left: RESET_WAIT_CYCLES,
                });
                return None;
            }
            Command::Tracking => self.set_mode(ModeKind::Tracking, 0.0, t_ns),
            Command::ZeroForce => self.set_mode(ModeKind::ZeroForce, 0.0, t_ns),
            Command::Impedance {
                stiffness_nm_per_rad,
            } => self.set_mode(ModeKind::Impedance, stiffness_nm_per_rad, t_ns),
            Command::Track(target) => {
                if let (Target::Setpoint(f), Mode::Setpoint(sp)) = (target, &mut self.mode) {
                    // A new streamed setpoint: the prefilter carries on from where it is.
                    sp.set(f);
                    self.target = target;
                    return Some(Ok(()));
                }
                self.target = target;
                self.set_mode(ModeKind::Tracking, 0.0, t_ns)
            }
            Command::Gains(g) => self.controller.retune(g).map_err(CommandError::from),
        })
    }

    fn apply_commands(&mut self, ch: &Channels, t_ns: u64) {
        while let Some(env) = ch.commands.pop() {
            if let Some(result) = self.apply(env, t_ns) {
                // The ack queue is as deep as the command queue: a full one means nobody is listening.
                let _ = ch.acks.push(Ack { id: env.id, result });
            }
        }
    }

    fn settle_reset(&mut self, ch: &Channels) {
        let Some(p) = self.pending_reset else { return };
        let result = match self.supervisor.reset() {
            Ok(()) => Ok(()),
            Err(Refusal::CauseActive(_)) if p.cycles_left > 0 => {
                self.pending_reset = Some(PendingReset {
                    cycles_left: p.cycles_left - 1,
                    ..p
                });
                return;
            }
            Err(e) => Err(e.into()),
        };
        self.pending_reset = None;
        let _ = ch.acks.push(Ack { id: p.id, result });
    }

    /// Ask for a safe stop: the supervisor disables, the next cycles send zero torque and disable the drive.
    pub fn request_stop(&mut self) {
        self.supervisor.disable();
    }

    /// The drive no longer takes torque (after `request_stop`, once the disable went through).
    pub fn drive_idle(&self) -> bool {
        let s = self.master.status();
        !s.torque_enabled && s.state != Some(crate::io::cia402::Cia402State::OperationEnabled)
    }

    /// Run one cycle at grid time `t_ns` (since the loop started). `overrun`: this cycle started late.
    pub fn step(&mut self, t_ns: u64, overrun: bool, ch: &Channels) -> Sample {
        self.apply_commands(ch, t_ns);
        let mut bus_error = false;

        // SYNC: the drive and the sensor board sample now.
        self.out.clear();
        self.out.push(encode_sync());
        bus_error |= self.out.flush_to(&mut self.bus).is_err();

        let collected = self.collect(t_ns);
        bus_error |= collected.bus_error;
        if let Some(s) = &collected.sensor {
            self.force_n = s.spring_force_n;
            self.joint.update(s.joint_angle_rad, self.period_s);
        }

        let st = self.master.status();
        let obs = Observation {
            sensor: collected.sensor.map(|s| SensorReading {
                fingerprint: fingerprint(&s),
                force_n: s.spring_force_n,
                deflection_m: self.deflection.of(&s),
            }),
            sensor_implausible: collected.implausible,
            drive_fault: matches!(st.fault, Some(f) if !matches!(f, DriveFault::HeartbeatLost | DriveFault::Bus(_))),
            heartbeat_lost: matches!(st.fault, Some(DriveFault::HeartbeatLost)),
            bus_error: bus_error || matches!(st.fault, Some(DriveFault::Bus(_))),
            overrun,
        };
        let mut verdict = self.supervisor.observe(&obs);
        self.settle_reset(ch);
        self.sync_drive(verdict);

        let (reference, mut u) = self.control(verdict, st.torque_enabled, t_ns);
        if !u.is_finite() {
            verdict = self.supervisor.report(Fault::Controller);
            self.sync_drive(verdict);
            u = 0.0;
        }
        let command = if verdict.torque && st.torque_enabled {
            u
        } else {
            0.0
        };
        self.master.set_target_torque_nm(command);
        self.out.clear();
        self.master.poll(t_ns, &mut self.out);
        let sent_at_ok = self.out.flush_to(&mut self.bus);
        if sent_at_ok.is_err() {
            self.supervisor.report(Fault::Bus);
        }
        if st.phase == MasterPhase::Running
            && let Some(ns) = self.frame_to_command_ns(&collected)
        {
            ch.status.frame_to_command.record(ns);
        }

        let est = self.controller.estimates();
        let sample = Sample {
            cycle: self.cycle,
            t_s: t_ns as f64 * 1e-9,
            ref_n: reference.f,
            force_n: self.force_n,
            cmd_nm: command,
            d_hat: est.disturbance,
            alpha_hat: est.alpha,
            state: self.supervisor.state(),
            mode: self.mode_kind,
            wake_latency_ns: 0,
            compute_ns: 0,
            sensor_fresh: collected.sensor.is_some(),
        };
        self.cycle += 1;
        sample
    }

    /// From the sensor frame's arrival to now: the kernel's receive stamp where asked for and given, else
    /// the moment the loop read the frame.
    fn frame_to_command_ns(&self, c: &Collected) -> Option<u64> {
        match (self.stamp_clock, c.sensor_stamp_ns) {
            (Some(clock), Some(stamp)) => Some(clock().saturating_sub(stamp)),
            _ => c.sensor_rx_ns.map(|rx| (self.now)().saturating_sub(rx)),
        }
    }

    fn sync_drive(&mut self, v: Verdict) {
        if v.drive_enabled != self.drive_wanted {
            if v.drive_enabled {
                self.master.request_enable();
            } else {
                self.master.request_disable();
            }
            self.drive_wanted = v.drive_enabled;
        }
    }

    /// The reference and the controller's command (not yet gated by the drive state).
    fn control(&mut self, v: Verdict, drive_ready: bool, t_ns: u64) -> (Reference, f64) {
        let active = v.torque && drive_ready;
        if !active {
            // Idle: track the measured force so that enabling is bumpless.
            self.controller.reset_to(self.force_n, 0.0);
            self.limiter.restart_at(self.force_n);
            self.mode_start_ns = t_ns;
            if let Mode::Setpoint(sp) = &mut self.mode {
                sp.reset(self.force_n);
                if let Target::Setpoint(f) = self.target {
                    sp.set(f);
                }
            }
            return (
                Reference {
                    f: self.force_n,
                    ..Reference::default()
                },
                0.0,
            );
        }
        let t = t_ns.saturating_sub(self.mode_start_ns) as f64 * 1e-9;
        let wanted = self.mode.reference(t, &self.joint.state(), self.period_s);
        let r = self.limiter.limit(&wanted, self.period_s);
        match self.controller.step(self.force_n, &r, self.period_s) {
            Ok(u) => (r, u.clamp(-self.torque_limit_nm, self.torque_limit_nm)),
            Err(_) => (r, f64::NAN),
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
                match rx.event {
                    BusEvent::Frame(f) if self.sensors.is_sensor_frame(&f) => match self
                        .sensors
                        .decode(&f)
                    {
                        Ok(s) => {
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
                            got_tpdo |= classify(&f, node) == CobKind::Tpdo1;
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

#[derive(Clone, Copy, Debug, Default)]
struct Collected {
    sensor: Option<SensorSample>,
    sensor_rx_ns: Option<u64>,
    /// The transport's receive timestamp of that frame.
    sensor_stamp_ns: Option<u64>,
    implausible: bool,
    bus_error: bool,
}

#[cfg(test)]
mod tests;
