//! 1 kHz path. One axis of the loop: its supervisor, controller, reference (mode, target, prefilter,
//! limiter), joint estimate, deflection, tare and the power it asks of its drive. `rt::cycle` steps every
//! axis through the same phases (observe all, then the group's policy, then control and commit).
//! Allocation-free after `new`.
//!
//! Architecture invariant: names no transport and reads no clock.

use crate::control::filters::FilteredDerivative;
use crate::control::gains::{GainKeys, GainRanges, apply as apply_gains};
use crate::control::{
    Controller, Estimates, ForceController, Gains, ImpedanceParams, JointState, Mode, ModeKind,
    PrefilterParams, Reference, SetpointFilter, Trajectory,
};
use crate::io::actuator::{ActuatorFault, Axis, Feedback, LinkReport, Power};
use crate::io::sensor::{Linear, SensorMeasurement};
use crate::rt::command::Target;
use crate::rt::limiter::SetpointLimiter;
use crate::rt::messages::{Ack, Applied, AppliedAt, CommandError, Envelope, TareRefusal};
use crate::rt::params::{AxisParams, JointRange, LoopSettings, ReferenceSettings};
use crate::rt::supervisor::{
    Fault, JointReading, Observation, SensorReading, State, Supervisor, SupervisorMemory,
    SupervisorParams, Verdict,
};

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

/// The joint angle and its filtered derivatives, for impedance control.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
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
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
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
        ActuatorFault::Rebooted => Fault::DriveReboot,
        ActuatorFault::LeftOperation => Fault::DriveNotOperational,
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
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
struct TareRun {
    /// The tare command and where it was applied (its ack carries both).
    env: Envelope,
    at: AppliedAt,
    cycles: u32,
    n: u32,
    sum: f64,
    sum_sq: f64,
    q_min: f64,
    q_max: f64,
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

/// Everything of one axis that carries from cycle to cycle and is not its configuration: what a loop
/// snapshot holds per axis (`rt::snapshot`). `Copy`: taken on the loop thread without allocating.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AxisState {
    supervisor: SupervisorMemory,
    controller: Controller,
    limiter: SetpointLimiter,
    mode: Mode,
    target: Target,
    mode_start_ns: u64,
    joint: JointTracker,
    deflection: Deflection,
    force_n: f64,
    power: Power,
    tare_n: f64,
    tare: Option<TareRun>,
    sensor_restarted: bool,
    fb: Feedback,
    verdict: Verdict,
}

/// One axis' state across cycles, and what it saw and decided in the current one.
pub(crate) struct AxisLoop {
    pub(crate) axis: Axis,
    /// The configured name (leaked once at start-up: errors and status name the axis without allocating).
    pub(crate) name: &'static str,
    pub(crate) supervisor: Supervisor,
    controller: Controller,
    limiter: SetpointLimiter,
    /// The reference in force; its kind is what status and telemetry report.
    pub(crate) mode: Mode,
    /// The tracking target, kept while another mode runs.
    target: Target,
    mode_start_ns: u64,
    prefilter: PrefilterParams,
    joint: JointTracker,
    deflection: Deflection,
    radius_m: f64,
    period_s: f64,
    torque_limit_nm: f64,
    pub(crate) force_n: f64,
    /// The power last asked of the drive.
    pub(crate) power: Power,
    /// What live gains may be.
    gain_ranges: GainRanges,
    joint_range: Option<JointRange>,
    /// Spring force offset (N) taken by the latest tare, subtracted from every reading.
    pub(crate) tare_n: f64,
    tare: Option<TareRun>,
    /// The configured spring pot scaling (for the zero in LSB that status shows).
    pub(crate) spring: Linear,
    force_limit_n: f64,
    /// The sensor board restarted since the deflection was zeroed: the next reset zeroes it again.
    sensor_restarted: bool,
    /// This cycle's feedback (tared) and verdict.
    pub(crate) fb: Feedback,
    pub(crate) verdict: Verdict,
}

impl AxisLoop {
    pub(crate) fn new(
        axis: Axis,
        a: &AxisParams,
        cycle: &LoopSettings,
    ) -> Result<Self, CommandError> {
        let period_ns = cycle.period.as_nanos() as u64;
        let controller = Controller::new(a.controller)?;
        let prefilter = PrefilterParams {
            rate_limit: a.limits.setpoint_rate_n_per_s,
            ..PrefilterParams::default()
        }
        .validate()?;
        let (target, mode_kind) = initial_target(&a.reference);
        let mut supervisor = Supervisor::new(SupervisorParams::new(a, cycle));
        if cycle.enable_on_start {
            supervisor.enable().ok();
        }
        let mut x = Self {
            axis,
            name: Box::leak(a.name.clone().into_boxed_str()),
            supervisor,
            controller,
            limiter: SetpointLimiter::new(
                a.limits.setpoint_force_n,
                a.limits.setpoint_rate_n_per_s,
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
                lead_per_rad: a.actuator.screw_lead_m / (2.0 * std::f64::consts::PI),
                radius_m: a.actuator.joint_radius_m,
                k_l: a.actuator.spring_stiffness_n_per_m,
                offset: None,
            },
            radius_m: a.actuator.joint_radius_m,
            period_s: period_ns as f64 * 1e-9,
            torque_limit_nm: a.limits.torque_nm,
            force_n: 0.0,
            power: Power::Off,
            gain_ranges: a.limits.gains,
            joint_range: a.limits.joint,
            tare_n: 0.0,
            tare: None,
            spring: a.spring,
            force_limit_n: a.limits.force_n,
            sensor_restarted: false,
            fb: Feedback::DISCONNECTED,
            verdict: Verdict {
                torque: false,
                drive_enabled: false,
            },
        };
        x.mode = x.mode_for(mode_kind, 0.0)?;
        Ok(x)
    }

    /// This axis' state now, for a snapshot.
    pub(crate) fn state(&self) -> AxisState {
        AxisState {
            supervisor: self.supervisor.memory(),
            controller: self.controller,
            limiter: self.limiter,
            mode: self.mode,
            target: self.target,
            mode_start_ns: self.mode_start_ns,
            joint: self.joint,
            deflection: self.deflection,
            force_n: self.force_n,
            power: self.power,
            tare_n: self.tare_n,
            tare: self.tare,
            sensor_restarted: self.sensor_restarted,
            fb: self.fb,
            verdict: self.verdict,
        }
    }

    /// Continue from `s` (a snapshot of an axis built from the same configuration).
    pub(crate) fn restore(&mut self, s: &AxisState) {
        self.supervisor.restore(&s.supervisor);
        self.controller = s.controller;
        self.limiter = s.limiter;
        self.mode = s.mode;
        self.target = s.target;
        self.mode_start_ns = s.mode_start_ns;
        self.joint = s.joint;
        self.deflection = s.deflection;
        self.force_n = s.force_n;
        self.power = s.power;
        self.tare_n = s.tare_n;
        self.tare = s.tare;
        self.sensor_restarted = s.sensor_restarted;
        self.fb = s.fb;
        self.verdict = s.verdict;
    }

    pub(crate) fn gains(&self) -> &Gains {
        self.controller.gains()
    }

    pub(crate) fn torque_limit_nm(&self) -> f64 {
        self.torque_limit_nm
    }

    pub(crate) fn estimates(&self) -> Estimates {
        self.controller.estimates()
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

    pub(crate) fn set_mode(
        &mut self,
        kind: ModeKind,
        stiffness: f64,
        t_ns: u64,
    ) -> Result<(), CommandError> {
        self.mode = self.mode_for(kind, stiffness)?;
        self.mode_start_ns = t_ns;
        Ok(())
    }

    /// Follow `target`: a new streamed setpoint carries the prefilter on from where it is.
    pub(crate) fn track(&mut self, target: Target, t_ns: u64) -> Result<(), CommandError> {
        if let (Target::Setpoint(f), Mode::Setpoint(sp)) = (target, &mut self.mode) {
            sp.set(f);
            self.target = target;
            return Ok(());
        }
        self.target = target;
        self.set_mode(ModeKind::Tracking, 0.0, t_ns)
    }

    /// The one writer of the running gains: checked against the configured ranges, then applied; the
    /// answer is what runs now.
    pub(crate) fn retune(&mut self, g: Gains) -> Result<Applied, CommandError> {
        self.gain_ranges.check(&g)?;
        self.controller.retune(g)?;
        Ok(Applied::Gains(*self.controller.gains()))
    }

    pub(crate) fn retune_keys(&mut self, keys: &GainKeys) -> Result<Applied, CommandError> {
        match apply_gains(*self.controller.gains(), keys, self.torque_limit_nm) {
            Ok(g) => self.retune(g),
            Err(e) => Err(e.into()),
        }
    }

    /// Start a force tare; its answer comes once enough samples are in.
    pub(crate) fn start_tare(
        &mut self,
        env: Envelope,
        at: AppliedAt,
        drive_idle: bool,
    ) -> Result<(), TareRefusal> {
        if self.supervisor.state() == State::Enabled || !drive_idle {
            return Err(TareRefusal::DriveEnabled);
        }
        if self.tare.is_some() {
            return Err(TareRefusal::Busy);
        }
        self.tare = Some(TareRun {
            env,
            at,
            cycles: 0,
            n: 0,
            sum: 0.0,
            sum_sq: 0.0,
            q_min: f64::INFINITY,
            q_max: f64::NEG_INFINITY,
        });
        Ok(())
    }

    /// Before a reset: a sensor board that restarted has a new encoder zero, so the deflection takes
    /// its zero again against the spring pot at the next sample.
    pub(crate) fn prepare_reset(&mut self) {
        if self.sensor_restarted {
            self.sensor_restarted = false;
            self.deflection.offset = None;
        }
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

    /// What an expired lease leaves: zero interaction force.
    pub(crate) fn zero_force(&mut self, t_ns: u64) {
        self.target = Target::Setpoint(0.0);
        self.mode = Mode::ZeroForce;
        self.mode_start_ns = t_ns;
    }

    /// Take this cycle's feedback (tare applied) and let the supervisor judge it.
    pub(crate) fn observe(&mut self, raw: &Feedback, link: LinkReport, overrun: bool) {
        let mut fb = *raw;
        if let Some(s) = fb.sensor.as_mut() {
            s.spring_force_n -= self.tare_n;
        }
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
        self.verdict = self.supervisor.observe(&obs);
        self.fb = fb;
    }

    /// Faulted by a cause of its own (not by a peer).
    pub(crate) fn own_fault(&self) -> bool {
        matches!(self.supervisor.state().fault(), Some(f) if f != Fault::PeerFault)
    }

    /// One cycle of a running tare: collect, and once enough samples (or cycles) are in, the answer (on
    /// success with the new zero in `force_zero`, which the caller publishes before the answer).
    pub(crate) fn settle_tare(&mut self) -> Option<Ack> {
        let mut t = self.tare?;
        t.cycles += 1;
        if let Some(s) = &self.fb.sensor {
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
            return None;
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
                Ok(())
            }
        };
        self.tare = None;
        Some(Ack {
            id: t.env.id,
            result: result.map(|()| Applied::Done).map_err(CommandError::from),
            at: t.at,
            envelope: t.env,
        })
    }

    /// The spring force zero in use: the tare's offset (N) and the potentiometer reading that means 0 N.
    pub(crate) fn force_zero(&self) -> (f64, f64) {
        (self.tare_n, self.spring.invert(self.tare_n))
    }

    /// The power the verdict asks for; `Some` when it changed.
    pub(crate) fn power_change(&mut self) -> Option<Power> {
        let power = if self.verdict.drive_enabled {
            Power::On
        } else {
            Power::Off
        };
        (power != self.power).then(|| {
            self.power = power;
            power
        })
    }

    /// The reference and the controller's command (not yet gated by the drive state).
    pub(crate) fn control(&mut self, t_ns: u64) -> (Reference, f64) {
        let active = self.verdict.torque && self.fb.drive.torque_enabled;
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
            // Reported as the limiter restarted at: the measured force clamped to the setpoint limit (a
            // spring relaxing after a disable may read beyond it; no reference ever is).
            return (
                Reference {
                    f: self.limiter.last(),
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
mod tests {
    use super::*;

    #[test]
    fn a_drive_that_left_its_operational_state_is_not_a_reboot() {
        let name = |f| named_drive_fault(f).map(Fault::name);
        assert_eq!(name(ActuatorFault::Rebooted), Some("drive-reboot"));
        assert_eq!(
            name(ActuatorFault::LeftOperation),
            Some("drive-not-operational")
        );
        let left = |voltage_enabled, quick_stop| ActuatorFault::LeftEnabled {
            voltage_enabled,
            quick_stop,
        };
        assert_eq!(name(left(true, true)), Some("drive-quick-stop"));
        assert_eq!(name(left(false, false)), Some("drive-sto"));
        assert_eq!(name(left(true, false)), Some("drive-left-operation"));
        assert_eq!(
            name(ActuatorFault::Drive { code: 0x2310 }),
            None,
            "drive-fault"
        );
    }
}
