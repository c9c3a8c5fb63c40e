//! 1 kHz path. One control cycle, the same code on every transport behind [`ActuatorIo`]: inputs →
//! supervisor → reference → controller → limited command → outputs. Queued commands are applied at the
//! cycle boundary. Allocation-free after `new`.
//!
//! Architecture invariant: names no transport (no CAN, no CANopen) and reads no clock: the actuators get
//! the cycle's grid time as a number and report the input-to-command latency themselves.

use crate::control::filters::FilteredDerivative;
use crate::control::{
    Controller, ForceController, ImpedanceParams, JointState, Mode, ModeKind, PrefilterParams,
    Reference, SetpointFilter, Trajectory,
};
use crate::io::actuator::{ActuatorFault, ActuatorIo, Axis, DriveCommand, DrivePhase, Power};
use crate::io::cia402::Cia402State;
use crate::io::sensor::SensorMeasurement;
use crate::rt::channels::{Ack, Channels, CommandError, Envelope, Sample};
use crate::rt::command::{Command, Target};
use crate::rt::limiter::SetpointLimiter;
use crate::rt::supervisor::{
    Fault, Observation, Refusal, SensorReading, State, Supervisor, SupervisorParams, Verdict,
};
use crate::service::config::{ReferenceSettings, Settings};

/// The one axis this cycle controls.
const AXIS: Axis = Axis::FIRST;
/// Cycles a fault reset waits for the drive to leave its fault state before it is refused.
const RESET_WAIT_CYCLES: u32 = 200;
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
            io,
            supervisor,
            controller,
            limiter: SetpointLimiter::new(
                s.limits.setpoint_force_n,
                s.limits.setpoint_rate_n_per_s,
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
                lead_per_rad: s.actuator.screw_lead_m / (2.0 * std::f64::consts::PI),
                radius_m: s.actuator.joint_radius_m,
                k_l: s.actuator.spring_stiffness_n_per_m,
                offset: None,
            },
            radius_m: s.actuator.joint_radius_m,
            period_s: period_ns as f64 * 1e-9,
            torque_limit_nm: s.limits.torque_nm,
            force_n: 0.0,
            power: Power::Off,
            pending_reset: None,
            cycle: 0,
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
    fn apply(&mut self, env: Envelope, t_ns: u64) -> Option<Result<(), CommandError>> {
        Some(match env.command {
            Command::Enable => match self.io.feedback(AXIS).drive {
                d if d.phase == DrivePhase::Failed => Err(CommandError::Drive(
                    d.fault.unwrap_or(ActuatorFault::LinkLost),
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
            } => self.set_mode(mode, stiffness_nm_per_rad, t_ns),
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
        let fb = *self.io.feedback(AXIS);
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
            drive_cause: st.fault.and_then(named_drive_fault),
            sensor_lost: fb.sensor_lost,
            sensor_restarted: fb.sensor_restarted,
        };
        if fb.sensor_restarted {
            self.sensor_restarted = true;
        }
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
        let wanted = self.mode.reference(t, &self.joint.state(), self.period_s);
        let r = self.limiter.limit(&wanted, self.period_s);
        match self.controller.step(self.force_n, &r, self.period_s) {
            Ok(u) => (r, u.clamp(-self.torque_limit_nm, self.torque_limit_nm)),
            Err(_) => (r, f64::NAN),
        }
    }
}

#[cfg(test)]
mod tests;
