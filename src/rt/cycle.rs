//! 1 kHz path. One control cycle, the same code on every transport behind [`ActuatorIo`]: inputs →
//! supervisor → reference → controller → limited command → outputs. Queued commands are applied at the
//! cycle boundary. Allocation-free after `new`.
//!
//! Architecture invariant: names no transport (no CAN, no CANopen) and reads no clock: the actuators get
//! the cycle's grid time as a number and report the input-to-command latency themselves.

use std::sync::atomic::Ordering::AcqRel;

use crate::control::filters::FilteredDerivative;
use crate::control::{
    Controller, ForceController, Gains, ImpedanceParams, JointState, Mode, ModeKind,
    PrefilterParams, Reference, SetpointFilter, Trajectory,
};
use crate::io::actuator::{
    ActuatorFault, ActuatorIo, Axis, DriveCommand, DrivePhase, Feedback, Power,
};
use crate::io::cia402::Cia402State;
use crate::io::sensor::{Linear, SensorMeasurement};
use crate::rt::channels::{Ack, Applied, Channels, CommandError, Envelope, Sample, TareRefusal};
use crate::rt::command::{Command, Target};
use crate::rt::lease::{Fallback, Lease, LeaseParams, LeaseState};
use crate::rt::limiter::SetpointLimiter;
use crate::rt::supervisor::{
    Fault, JointReading, Observation, Refusal, SensorReading, State, Supervisor, SupervisorParams,
    Verdict,
};
use crate::service::config::{GainRanges, JointRange, ReferenceSettings, Settings, apply_gains};

/// The one axis this cycle controls.
const AXIS: Axis = Axis::FIRST;
/// Cycles a fault reset waits for the drive to leave its fault state before it is refused.
const RESET_WAIT_CYCLES: u32 = 200;
/// Sensor samples a force tare averages (0.2 s at 1 kHz) ...
const TARE_SAMPLES: u32 = 200;
/// ... within at most this many cycles, or it is refused.
const TARE_MAX_CYCLES: u32 = 400;
/// A tare is refused when the force reading's standard deviation over it is above this (N) ...
const TARE_MAX_STD_N: f64 = 0.5;
/// ... or the joint moved more than this (rad) ...
const TARE_MAX_JOINT_RAD: f64 = 0.005;
/// ... or the zero it finds is further than this fraction of `limits.force_n` from the configured zero.
const TARE_MAX_OFFSET_FRACTION: f64 = 0.1;
/// Bandwidth of the joint velocity / acceleration estimate used by the impedance mode (rad/s).
const JOINT_DIFF_BW: f64 = 60.0;

/// Why the cycle could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CycleError {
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
    fn of(&mut self, s: &SensorMeasurement) -> f64 {
        let raw = self.lead_per_rad * s.motor_angle_rad - self.radius_m * s.joint_angle_rad;
        let offset = *self.offset.get_or_insert(raw - s.spring_force_n / self.k_l);
        raw - offset
    }
}

/// The supervisor's name for a drive fault that has one beyond `drive-fault`.
fn named_drive_fault(f: ActuatorFault) -> Option<Fault> {
    Some(match f {
        ActuatorFault::Rebooted | ActuatorFault::LeftOperation => Fault::DriveReboot,
        ActuatorFault::LeftEnabled {
            quick_stop: true, ..
        } => Fault::DriveQuickStop,
        ActuatorFault::LeftEnabled {
            voltage_enabled: false,
            ..
        } => Fault::DriveSto,
        ActuatorFault::LeftEnabled { .. } => Fault::DriveLeftOperation,
        ActuatorFault::UndefinedStatus(_) => Fault::DriveStatusUndefined,
        ActuatorFault::FeedbackMissing => Fault::DriveFeedbackMissing,
        _ => return None,
    })
}

fn fingerprint(s: &SensorMeasurement) -> u64 {
    u64::from(s.raw.encoder_counts as u32)
        | u64::from(s.raw.spring_adc) << 32
        | u64::from(s.raw.joint_adc) << 48
}

/// A force tare collecting its samples.
#[derive(Clone, Copy, Debug)]
struct TareRun {
    id: u64,
    cycles: u32,
    n: u32,
    sum: f64,
    sum_sq: f64,
    q_min: f64,
    q_max: f64,
}

/// A reset waiting for the drive (and every other cause) to clear.
#[derive(Clone, Copy, Debug)]
struct PendingReset {
    id: u64,
    cycles_left: u32,
}

pub struct ControlCycle<A: ActuatorIo> {
    io: A,
    supervisor: Supervisor,
    controller: Controller,
    limiter: SetpointLimiter,
    /// The reference in force; its kind is what status and telemetry report.
    mode: Mode,
    /// The tracking target, kept while another mode runs.
    target: Target,
    mode_start_ns: u64,
    prefilter: PrefilterParams,
    joint: JointTracker,
    deflection: Deflection,
    radius_m: f64,
    period_s: f64,
    torque_limit_nm: f64,
    force_n: f64,
    /// The power last asked of the drive.
    power: Power,
    pending_reset: Option<PendingReset>,
    cycle: u64,
    /// Who may command setpoints, mode and gains.
    lease: Lease,
    /// The last disable sequence applied from `Channels::disable`.
    disable_seen: u64,
    /// What live gains may be.
    gain_ranges: GainRanges,
    joint_range: Option<JointRange>,
    /// Spring force offset (N) taken by the latest tare, subtracted from every reading.
    tare_n: f64,
    tare: Option<TareRun>,
    /// The configured spring pot scaling (for the zero in LSB that status shows).
    spring: Linear,
    force_limit_n: f64,
    /// The sensor board restarted since the deflection was zeroed: the next reset zeroes it again.
    sensor_restarted: bool,
    /// A safe stop was asked: once the drive is off, the actuators release its supervision.
    stopping: bool,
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

impl<A: ActuatorIo> ControlCycle<A> {
    /// Everything sized and validated here.
    pub fn new(io: A, s: &Settings) -> Result<Self, CycleError> {
        let period_ns = s.cycle.period.as_nanos() as u64;
        let controller = Controller::new(s.first().controller)?;
        let prefilter = PrefilterParams {
            rate_limit: s.first().limits.setpoint_rate_n_per_s,
            ..PrefilterParams::default()
        }
        .validate()?;
        let (target, mode_kind) = initial_target(&s.first().reference);
        let mut supervisor = Supervisor::new(SupervisorParams::from_settings(s));
        if s.cycle.enable_on_start {
            supervisor.enable().ok();
        }
        let mut c = Self {
            io,
            supervisor,
            controller,
            limiter: SetpointLimiter::new(
                s.first().limits.setpoint_force_n,
                s.first().limits.setpoint_rate_n_per_s,
            ),
            mode: Mode::ZeroForce,
            target,
            mode_start_ns: 0,
            prefilter,
            joint: JointTracker {
                q: 0.0,
                dq: FilteredDerivative::new(JOINT_DIFF_BW),
                ddq: FilteredDerivative::new(JOINT_DIFF_BW),
            },
            deflection: Deflection {
                lead_per_rad: s.first().actuator.screw_lead_m / (2.0 * std::f64::consts::PI),
                radius_m: s.first().actuator.joint_radius_m,
                k_l: s.first().actuator.spring_stiffness_n_per_m,
                offset: None,
            },
            radius_m: s.first().actuator.joint_radius_m,
            period_s: period_ns as f64 * 1e-9,
            torque_limit_nm: s.first().limits.torque_nm,
            force_n: 0.0,
            power: Power::Off,
            pending_reset: None,
            cycle: 0,
            lease: Lease::new(LeaseParams {
                default_ms: s.socket.lease_ms,
                fallback: s.socket.on_lease_expired,
            }),
            disable_seen: 0,
            gain_ranges: s.first().limits.gains,
            joint_range: s.first().limits.joint,
            tare_n: 0.0,
            tare: None,
            spring: s.first().sensor.params.spring,
            force_limit_n: s.first().limits.force_n,
            sensor_restarted: false,
            stopping: false,
        };
        c.mode = c.mode_for(mode_kind, 0.0)?;
        Ok(c)
    }

    pub fn io(&self) -> &A {
        &self.io
    }

    pub fn io_mut(&mut self) -> &mut A {
        &mut self.io
    }

    /// Give the actuators back (benchmarks replay what their bus recorded).
    pub fn into_io(self) -> A {
        self.io
    }

    pub fn state(&self) -> State {
        self.supervisor.state()
    }

    /// The gains the controller runs (the loop is their one writer).
    pub fn gains(&self) -> &Gains {
        self.controller.gains()
    }

    /// The command lease as the loop holds it.
    pub fn lease(&self) -> LeaseState {
        self.lease.state()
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
        self.mode_start_ns = t_ns;
        Ok(())
    }

    /// Apply one command; `None` when its answer comes in a later cycle (a fault reset).
    fn apply(&mut self, env: Envelope, t_ns: u64) -> Option<Result<Applied, CommandError>> {
        if env.command.is_owned()
            && let Err(e) = self.lease.authorize(env.client, env.pid, t_ns)
        {
            return Some(Err(e.into()));
        }
        // Whatever else it is, a request of the holder renews its lease.
        self.lease.renew(env.client, t_ns);
        let done = |r: Result<(), CommandError>| r.map(|()| Applied::Done);
        Some(match env.command {
            Command::Enable if env.disable_seq < self.disable_seen => {
                Err(CommandError::SupersededByDisable)
            }
            Command::Enable => done(match self.io.feedback(AXIS).drive {
                d if d.phase == DrivePhase::Failed => Err(CommandError::Drive(
                    d.fault.unwrap_or(ActuatorFault::LinkLost),
                )),
                _ => self.supervisor.enable().map_err(CommandError::from),
            }),
            Command::Disable => {
                self.supervisor.disable();
                Ok(Applied::Done)
            }
            Command::Reset => {
                if self.supervisor.state().fault().is_none() {
                    return Some(Err(Refusal::NotFaulted.into()));
                }
                if self.sensor_restarted {
                    // The board's encoder starts from a new zero: take the deflection's zero again
                    // against the spring pot at the next sample.
                    self.sensor_restarted = false;
                    self.deflection.offset = None;
                }
                self.io.set_command(
                    AXIS,
                    DriveCommand {
                        power: Power::FaultReset,
                        torque_nm: 0.0,
                    },
                );
                self.pending_reset = Some(PendingReset {
                    id: env.id,
                    cycles_left: RESET_WAIT_CYCLES,
                });
                return None;
            }
            Command::Mode {
                mode,
                stiffness_nm_per_rad,
            } => done(self.set_mode(mode, stiffness_nm_per_rad, t_ns)),
            Command::Track(target) => {
                if let (Target::Setpoint(f), Mode::Setpoint(sp)) = (target, &mut self.mode) {
                    // A new streamed setpoint: the prefilter carries on from where it is.
                    sp.set(f);
                    self.target = target;
                    return Some(Ok(Applied::Done));
                }
                self.target = target;
                done(self.set_mode(ModeKind::Tracking, 0.0, t_ns))
            }
            Command::Gains(g) => self.retune(g),
            Command::Retune(keys) => {
                match apply_gains(*self.controller.gains(), &keys, self.torque_limit_nm) {
                    Ok(g) => self.retune(g),
                    Err(e) => Err(e.into()),
                }
            }
            Command::Tare => {
                if self.supervisor.state() == State::Enabled || !self.drive_idle() {
                    return Some(Err(TareRefusal::DriveEnabled.into()));
                }
                if self.tare.is_some() {
                    return Some(Err(TareRefusal::Busy.into()));
                }
                self.tare = Some(TareRun {
                    id: env.id,
                    cycles: 0,
                    n: 0,
                    sum: 0.0,
                    sum_sq: 0.0,
                    q_min: f64::INFINITY,
                    q_max: f64::NEG_INFINITY,
                });
                return None;
            }
            Command::Lease { ms } => self
                .lease
                .request(env.client, env.pid, ms, t_ns)
                .map(|()| Applied::Done)
                .map_err(CommandError::from),
        })
    }

    /// The one writer of the running gains: checked against the configured ranges, then applied; the
    /// answer is what runs now.
    fn retune(&mut self, g: Gains) -> Result<Applied, CommandError> {
        self.gain_ranges.check(&g)?;
        self.controller.retune(g)?;
        Ok(Applied::Gains(*self.controller.gains()))
    }

    fn joint_reading(&self) -> JointReading {
        let j = self.joint.state();
        JointReading {
            angle_rad: j.q,
            speed_rad_s: j.dq,
        }
    }

    /// Outside the joint's range of motion a virtual wall pushes back, whatever the mode: F = −K·(q − q_end)/r.
    fn joint_wall_n(&self) -> f64 {
        let Some(r) = self.joint_range else {
            return 0.0;
        };
        let q = self.joint.q;
        let beyond = if q > r.max_rad {
            q - r.max_rad
        } else if q < r.min_rad {
            q - r.min_rad
        } else {
            return 0.0;
        };
        -r.wall_nm_per_rad * beyond / self.radius_m
    }

    /// What an expired lease leaves: zero interaction force, and with `disable` the drive off too.
    fn lease_fallback(&mut self, f: Fallback, t_ns: u64) {
        if f == Fallback::Disable {
            self.supervisor.disable();
        }
        self.target = Target::Setpoint(0.0);
        self.mode = Mode::ZeroForce;
        self.mode_start_ns = t_ns;
    }

    fn apply_commands(&mut self, ch: &Channels, t_ns: u64) {
        // First, before anything else: the disable line, which no queued request can hold up.
        if let Some(seq) = ch.disable.take(self.disable_seen) {
            self.supervisor.disable();
            self.disable_seen = seq;
            ch.disable.applied(seq);
        }
        // The lease: its holder's renewals and disconnect, then its deadline on the loop's clock.
        self.lease.renew(ch.lease.renew.swap(0, AcqRel), t_ns);
        let gone = ch.lease.gone.swap(0, AcqRel);
        if let Some(f) = self.lease.gone(gone).or_else(|| self.lease.tick(t_ns)) {
            self.lease_fallback(f, t_ns);
        }
        while let Some(env) = ch.commands.pop() {
            if let Some(result) = self.apply(env, t_ns) {
                // The lease as it is now, before the answer (a status after a lease reply shows it).
                ch.lease.publish(self.lease.state());
                // The ack queue is as deep as the command queue: a full one means nobody is listening.
                let _ = ch.acks.push(Ack { id: env.id, result });
            }
        }
        ch.lease.publish(self.lease.state());
        ch.force_zero
            .publish(self.tare_n, self.spring.invert(self.tare_n));
    }

    /// The actuators' feedback with the tare applied to the spring force.
    fn tared(&self, mut fb: Feedback) -> Feedback {
        if let Some(s) = fb.sensor.as_mut() {
            s.spring_force_n -= self.tare_n;
        }
        fb
    }

    /// One cycle of a running tare: collect, and once enough samples (or cycles) are in, answer.
    fn settle_tare(&mut self, ch: &Channels, sensor: Option<&SensorMeasurement>) {
        let Some(mut t) = self.tare else { return };
        t.cycles += 1;
        if let Some(s) = sensor {
            t.n += 1;
            t.sum += s.spring_force_n;
            t.sum_sq += s.spring_force_n * s.spring_force_n;
            t.q_min = t.q_min.min(s.joint_angle_rad);
            t.q_max = t.q_max.max(s.joint_angle_rad);
        }
        let result = if self.supervisor.state() == State::Enabled {
            Err(TareRefusal::EnabledDuring)
        } else if t.n < TARE_SAMPLES && t.cycles < TARE_MAX_CYCLES {
            self.tare = Some(t);
            return;
        } else if t.n < TARE_SAMPLES {
            Err(TareRefusal::NoSensor {
                got: t.n,
                wanted: TARE_SAMPLES,
                cycles: t.cycles,
            })
        } else {
            let n = f64::from(t.n);
            let mean = t.sum / n;
            let std_n = (t.sum_sq / n - mean * mean).max(0.0).sqrt();
            let offset_n = self.tare_n + mean;
            let max_offset = TARE_MAX_OFFSET_FRACTION * self.force_limit_n;
            if std_n.is_nan() || std_n > TARE_MAX_STD_N {
                Err(TareRefusal::ForceMoving {
                    std_n,
                    max_n: TARE_MAX_STD_N,
                })
            } else if t.q_max - t.q_min > TARE_MAX_JOINT_RAD {
                Err(TareRefusal::JointMoving {
                    moved_rad: t.q_max - t.q_min,
                    max_rad: TARE_MAX_JOINT_RAD,
                })
            } else if !offset_n.is_finite() || offset_n.abs() > max_offset {
                Err(TareRefusal::Implausible {
                    offset_n,
                    max_n: max_offset,
                })
            } else {
                self.tare_n = offset_n;
                // The encoder deflection estimate is zeroed against the spring pot: again, on the new zero.
                self.deflection.offset = None;
                // Published before the answer, so that a status after it shows the new zero.
                ch.force_zero
                    .publish(self.tare_n, self.spring.invert(self.tare_n));
                Ok(())
            }
        };
        self.tare = None;
        let _ = ch.acks.push(Ack {
            id: t.id,
            result: result.map(|()| Applied::Done).map_err(CommandError::from),
        });
    }

    /// The spring force offset the latest tare took (N).
    pub fn force_zero_n(&self) -> f64 {
        self.tare_n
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
        }
        .map(|()| Applied::Done);
        self.pending_reset = None;
        let _ = ch.acks.push(Ack { id: p.id, result });
    }

    /// Ask for a safe stop: the supervisor disables, the next cycles send zero torque and disable the drive.
    pub fn request_stop(&mut self) {
        self.supervisor.disable();
        self.stopping = true;
    }

    /// The drive no longer takes torque (after `request_stop`, once the disable went through) and the
    /// actuators have released the drive's supervision of this process (a clean stop trips nothing).
    pub fn drive_idle(&self) -> bool {
        let d = self.io.feedback(AXIS).drive;
        !d.torque_enabled
            && d.state != Some(Cia402State::OperationEnabled)
            && (!self.stopping || self.io.released())
    }

    /// Run one cycle at grid time `t_ns` (since the loop started). `overrun`: this cycle started late.
    pub fn step(&mut self, t_ns: u64, overrun: bool, ch: &Channels) -> Sample {
        self.apply_commands(ch, t_ns);

        // The drive and the sensors sample now; their inputs come in until the transport's deadline.
        let link = self.io.begin_cycle(t_ns);
        let fb = self.tared(*self.io.feedback(AXIS));
        if let Some(s) = &fb.sensor {
            self.force_n = s.spring_force_n;
            self.joint.update(s.joint_angle_rad, self.period_s);
        }

        let st = fb.drive;
        let obs = Observation {
            sensor: fb.sensor.map(|s| SensorReading {
                fingerprint: fingerprint(&s),
                force_n: s.spring_force_n,
                deflection_m: self.deflection.of(&s),
            }),
            sensor_implausible: fb.sensor_implausible,
            drive_fault: matches!(st.fault, Some(f) if !matches!(f, ActuatorFault::LinkLost | ActuatorFault::LinkError)),
            link_lost: matches!(st.fault, Some(ActuatorFault::LinkLost)),
            link_error: link.error || matches!(st.fault, Some(ActuatorFault::LinkError)),
            overrun,
            joint: fb.sensor.map(|_| self.joint_reading()),
            drive_cause: st.fault.and_then(named_drive_fault),
            sensor_lost: fb.sensor_lost,
            sensor_restarted: fb.sensor_restarted,
        };
        if fb.sensor_restarted {
            self.sensor_restarted = true;
        }
        let mut verdict = self.supervisor.observe(&obs);
        self.settle_reset(ch);
        self.settle_tare(ch, fb.sensor.as_ref());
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
        self.io.set_command(
            AXIS,
            DriveCommand {
                power: self.power,
                torque_nm: command,
            },
        );
        if self.stopping {
            self.io.request_release();
        }
        let sent = self.io.end_cycle(t_ns);
        if sent.error {
            self.supervisor.report(Fault::LinkError);
        }
        if let Some(ns) = sent.input_to_command_ns {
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
            mode: self.mode.kind(),
            wake_latency_ns: 0,
            compute_ns: 0,
            sensor_fresh: fb.sensor.is_some(),
            at_limit: command.abs() >= self.torque_limit_nm,
            voltage_enabled: fb.drive.voltage_enabled,
            axis: AXIS,
        };
        self.cycle += 1;
        sample
    }

    fn sync_drive(&mut self, v: Verdict) {
        let power = if v.drive_enabled {
            Power::On
        } else {
            Power::Off
        };
        if power != self.power {
            self.power = power;
            self.io.set_command(
                AXIS,
                DriveCommand {
                    power,
                    torque_nm: 0.0,
                },
            );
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
        let mut wanted = self.mode.reference(t, &self.joint.state(), self.period_s);
        wanted.f += self.joint_wall_n();
        let r = self.limiter.limit(&wanted, self.period_s);
        match self.controller.step(self.force_n, &r, self.period_s) {
            Ok(u) => (r, u.clamp(-self.torque_limit_nm, self.torque_limit_nm)),
            Err(_) => (r, f64::NAN),
        }
    }
}

#[cfg(test)]
mod tests;
