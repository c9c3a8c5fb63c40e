//! 1 kHz path. The safety supervisor: pure logic, stepped once per cycle with what the loop observed. It decides whether
//! torque may reach the motor and whether the drive stays enabled. Any fault means zero torque in the same
//! cycle, then the drive disabled; the fault latches until an explicit reset once its cause is gone.

use crate::rt::params::{AxisParams, Limits, LoopSettings, OverrunPolicy};

/// Why the supervisor stopped the actuator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Fault {
    SensorStale,
    SensorStuck,
    SensorOutOfRange,
    ForceOverLimit,
    DeflectionOverLimit,
    DriveFault,
    /// The link to the drive went silent; named `heartbeat-lost` (CANopen's heartbeat) in status and docs.
    LinkLost,
    Controller,
    Overrun,
    /// The transport failed; named `bus-error` in status and docs.
    LinkError,
    /// The joint beyond its range of motion by more than the margin.
    JointOutOfRange,
    /// |joint speed| above `limits.joint_speed_rad_s`.
    JointOverspeed,
    /// A cycle panicked; the runner stopped the actuators without the cycle (`rt::runner`).
    LoopPanic,
    /// The drive rebooted (power, NMT reset) and lost its configuration; `reset` configures it again.
    DriveReboot,
    /// The drive left operation enabled by itself into quick stop (its quick-stop input).
    DriveQuickStop,
    /// The drive left operation enabled by itself with its power stage off: STO ("voltage enabled" clear).
    DriveSto,
    /// The drive left operation enabled by itself otherwise (a panel, a local command).
    DriveLeftOperation,
    /// The drive sent a status word that is no CiA 402 state.
    DriveStatusUndefined,
    /// The drive's cyclic feedback (TPDO1) stopped for the configured number of cycles.
    DriveFeedbackMissing,
    /// The drive left its operational communication state without a reboot (CANopen: an NMT state other
    /// than operational; EtherCAT: its AL state out of OP): it no longer applies cyclic commands; `reset`
    /// brings it back (CANopen: the whole start-up; EtherCAT: the segment back in OP first).
    DriveNotOperational,
    /// The sensor board restarted (its counter began again); its encoder zero is gone until `reset`.
    SensorReboot,
    /// More sensor samples lost (by the board's counter) within the window than allowed.
    SensorFramesLost,
    /// Another axis of the group faulted (`[group] fault_policy = "all"`, `on_peer_fault = "zero-torque"`);
    /// this axis has no cause of its own, a group reset clears it once the other's cause is gone.
    PeerFault,
}

impl Fault {
    /// Every fault, in a fixed order (the status block stores a fault as its index here).
    pub const ALL: [Fault; 23] = [
        Fault::SensorStale,
        Fault::SensorStuck,
        Fault::SensorOutOfRange,
        Fault::ForceOverLimit,
        Fault::DeflectionOverLimit,
        Fault::DriveFault,
        Fault::LinkLost,
        Fault::Controller,
        Fault::Overrun,
        Fault::LinkError,
        Fault::JointOutOfRange,
        Fault::JointOverspeed,
        Fault::LoopPanic,
        Fault::DriveReboot,
        Fault::DriveQuickStop,
        Fault::DriveSto,
        Fault::DriveLeftOperation,
        Fault::DriveStatusUndefined,
        Fault::DriveFeedbackMissing,
        Fault::SensorReboot,
        Fault::SensorFramesLost,
        Fault::PeerFault,
        // Last: each fault's position here is its code in the status block.
        Fault::DriveNotOperational,
    ];

    /// Stable name for telemetry, the socket and recordings.
    pub fn name(self) -> &'static str {
        match self {
            Fault::SensorStale => "sensor-stale",
            Fault::SensorStuck => "sensor-stuck",
            Fault::SensorOutOfRange => "sensor-out-of-range",
            Fault::ForceOverLimit => "force-over-limit",
            Fault::DeflectionOverLimit => "deflection-over-limit",
            Fault::DriveFault => "drive-fault",
            Fault::LinkLost => "heartbeat-lost",
            Fault::Controller => "controller",
            Fault::Overrun => "overrun",
            Fault::LinkError => "bus-error",
            Fault::JointOutOfRange => "joint-out-of-range",
            Fault::JointOverspeed => "joint-overspeed",
            Fault::LoopPanic => "loop-panic",
            Fault::DriveReboot => "drive-reboot",
            Fault::DriveQuickStop => "drive-quick-stop",
            Fault::DriveSto => "drive-sto",
            Fault::DriveLeftOperation => "drive-left-operation",
            Fault::DriveStatusUndefined => "drive-status-undefined",
            Fault::DriveFeedbackMissing => "drive-feedback-missing",
            Fault::SensorReboot => "sensor-reboot",
            Fault::SensorFramesLost => "sensor-frames-lost",
            Fault::PeerFault => "peer-fault",
            Fault::DriveNotOperational => "drive-not-operational",
        }
    }
}

/// The actuator's state as users see it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum State {
    /// Drive disabled, no fault: ready to enable.
    Disabled,
    /// Drive enabled, controller in charge.
    Enabled,
    /// Stopped by a fault; `drive_off` once the drive has been told to disable.
    Fault { cause: Fault, drive_off: bool },
}

impl State {
    pub fn name(self) -> &'static str {
        match self {
            State::Disabled => "disabled",
            State::Enabled => "enabled",
            State::Fault { .. } => "fault",
        }
    }

    pub fn fault(self) -> Option<Fault> {
        match self {
            State::Fault { cause, .. } => Some(cause),
            _ => None,
        }
    }
}

/// A decoded sensor frame, as far as the supervisor cares.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorReading {
    /// The raw sample (encoder and both ADCs) packed into one word, to spot a stuck board.
    pub fingerprint: u64,
    pub force_n: f64,
    pub deflection_m: f64,
}

/// The joint as the loop estimates it from the sensor frame (angle, filtered speed).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointReading {
    pub angle_rad: f64,
    pub speed_rad_s: f64,
}

/// What the loop saw this cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Observation {
    /// The sensor frame received this cycle, if one came.
    pub sensor: Option<SensorReading>,
    /// A sensor frame came but its ADC readings were outside the plausible range (broken wire, pot at a stop).
    pub sensor_implausible: bool,
    /// The drive reports a fault (its fault state or an emergency), left operation, or did not start.
    pub drive_fault: bool,
    /// The link to the drive went silent (CANopen: no heartbeat within the configured timeout).
    pub link_lost: bool,
    /// The transport reported an error (CAN: bus-off, transmit failure).
    pub link_error: bool,
    /// This cycle started late (one or more periods missed).
    pub overrun: bool,
    /// The joint, when this cycle's sensor frame gave it.
    pub joint: Option<JointReading>,
    /// With `drive_fault`: the named drive fault, when it is more than a generic `drive-fault`.
    pub drive_cause: Option<Fault>,
    /// Sensor samples lost before this cycle's (by the board's counter).
    pub sensor_lost: u16,
    /// The sensor board restarted this cycle.
    pub sensor_restarted: bool,
}

/// What the supervisor allows this cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Verdict {
    /// The controller's torque may be sent; otherwise the command is exactly zero.
    pub torque: bool,
    /// The drive should be (or stay) enabled.
    pub drive_enabled: bool,
}

/// Why a request was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("in fault ({}): reset first", .0.name())]
    Faulted(Fault),
    #[error("the fault's cause ({}) is still present", .0.name())]
    CauseActive(Fault),
    #[error("not in fault")]
    NotFaulted,
}

/// Thresholds, in cycles and SI units, taken from the validated settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SupervisorParams {
    pub limits: Limits,
    pub force_range_n: f64,
    pub stale_cycles: u32,
    /// 0 turns the stuck check off.
    pub stuck_cycles: u32,
    pub overrun_cycles: u32,
    /// More than `lost_max` samples lost within `lost_window_cycles` cycles is a fault (window 0 = off).
    pub lost_max: u32,
    pub lost_window_cycles: u32,
}

impl SupervisorParams {
    /// One axis' thresholds; the overrun policy is the loop's.
    pub fn new(a: &AxisParams, cycle: &LoopSettings) -> Self {
        Self {
            limits: a.limits,
            force_range_n: a.sensor.force_range_n,
            stale_cycles: a.sensor.stale_cycles,
            stuck_cycles: a.sensor.stuck_cycles,
            overrun_cycles: match cycle.overrun {
                OverrunPolicy::Skip { fault_after } => fault_after,
                OverrunPolicy::Fault => 1,
            },
            lost_max: a.sensor.lost_max,
            lost_window_cycles: a.sensor.lost_window_cycles,
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct Supervisor {
    params: SupervisorParams,
    m: SupervisorMemory,
}

/// What a supervisor carries from cycle to cycle (its parameters come from the configuration): the
/// part of a loop snapshot (`rt::snapshot`) that restores it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SupervisorMemory {
    state: State,
    missed_sensor: u32,
    same_raw: u32,
    last_raw: Option<u64>,
    overruns_in_a_row: u32,
    /// The cause seen in the latest `observe` (or reported since), used to refuse a reset.
    active: Option<Fault>,
    /// Samples lost in the current window and the window's age in cycles.
    lost_in_window: u32,
    window_cycles: u32,
}

impl Supervisor {
    pub fn memory(&self) -> SupervisorMemory {
        self.m
    }

    /// Continue from `m` with this supervisor's own parameters.
    pub fn restore(&mut self, m: &SupervisorMemory) {
        self.m = *m;
    }

    pub fn new(params: SupervisorParams) -> Self {
        Self {
            params,
            m: SupervisorMemory {
                state: State::Disabled,
                missed_sensor: 0,
                same_raw: 0,
                last_raw: None,
                overruns_in_a_row: 0,
                active: None,
                lost_in_window: 0,
                window_cycles: 0,
            },
        }
    }

    pub fn state(&self) -> State {
        self.m.state
    }

    /// Step once per cycle, before the controller. Returns what is allowed this cycle.
    pub fn observe(&mut self, o: &Observation) -> Verdict {
        if let State::Fault {
            cause,
            drive_off: false,
        } = self.m.state
        {
            // The zero-torque cycle has been sent; now disable the drive.
            self.m.state = State::Fault {
                cause,
                drive_off: true,
            };
        }
        self.m.active = self.detect(o);
        if let Some(cause) = self.m.active {
            self.trip(cause);
        }
        self.verdict()
    }

    /// A fault found after `observe` (the controller's output was not finite): zero torque this cycle.
    pub fn report(&mut self, cause: Fault) -> Verdict {
        self.m.active = Some(cause);
        self.trip(cause);
        self.verdict()
    }

    /// Another axis of the group faulted: zero torque now, the drive off next cycle (`peer-fault`). No
    /// cause of this axis' own, so a reset succeeds as soon as the group's does.
    pub fn trip_by_peer(&mut self) -> Verdict {
        self.trip(Fault::PeerFault);
        self.verdict()
    }

    pub fn enable(&mut self) -> Result<(), Refusal> {
        match self.m.state {
            State::Fault { cause, .. } => Err(Refusal::Faulted(cause)),
            _ => {
                self.m.state = State::Enabled;
                Ok(())
            }
        }
    }

    pub fn disable(&mut self) {
        if self.m.state == State::Enabled {
            self.m.state = State::Disabled;
        }
    }

    /// Leave the fault state, only once the cycle just observed showed no cause.
    pub fn reset(&mut self) -> Result<(), Refusal> {
        match (self.m.state, self.m.active) {
            (State::Fault { .. }, Some(active)) => Err(Refusal::CauseActive(active)),
            (State::Fault { .. }, None) => {
                self.m.state = State::Disabled;
                self.m.overruns_in_a_row = 0;
                self.m.lost_in_window = 0;
                self.m.window_cycles = 0;
                Ok(())
            }
            _ => Err(Refusal::NotFaulted),
        }
    }

    fn trip(&mut self, cause: Fault) {
        match self.m.state {
            State::Fault { .. } => {}
            // Already disabled: nothing to ramp down, the drive is off.
            State::Disabled => {
                self.m.state = State::Fault {
                    cause,
                    drive_off: true,
                }
            }
            State::Enabled => {
                self.m.state = State::Fault {
                    cause,
                    drive_off: false,
                }
            }
        }
    }

    fn verdict(&self) -> Verdict {
        match self.m.state {
            State::Enabled => Verdict {
                torque: true,
                drive_enabled: true,
            },
            State::Disabled => Verdict {
                torque: false,
                drive_enabled: false,
            },
            State::Fault { drive_off, .. } => Verdict {
                torque: false,
                drive_enabled: !drive_off,
            },
        }
    }

    fn joint_fault(&self, j: Option<JointReading>) -> Option<Fault> {
        let j = j?;
        let l = &self.params.limits;
        if let Some(r) = l.joint {
            // Trips beyond the margin; once tripped, the cause stays until the joint is back inside the
            // range itself (hysteresis: a noisy reading at the edge cannot reset and re-trip).
            let margin = if self.m.state.fault() == Some(Fault::JointOutOfRange) {
                0.0
            } else {
                r.margin_rad
            };
            if !(r.min_rad - margin..=r.max_rad + margin).contains(&j.angle_rad) {
                return Some(Fault::JointOutOfRange);
            }
        }
        match l.joint_speed_rad_s {
            Some(max) if j.speed_rad_s.is_nan() || j.speed_rad_s.abs() > max => {
                Some(Fault::JointOverspeed)
            }
            _ => None,
        }
    }

    fn detect(&mut self, o: &Observation) -> Option<Fault> {
        let p = &self.params;
        self.m.overruns_in_a_row = if o.overrun {
            self.m.overruns_in_a_row + 1
        } else {
            0
        };
        match o.sensor {
            None => self.m.missed_sensor = self.m.missed_sensor.saturating_add(1),
            Some(s) => {
                self.m.missed_sensor = 0;
                self.m.same_raw = if self.m.last_raw == Some(s.fingerprint) {
                    self.m.same_raw + 1
                } else {
                    0
                };
                self.m.last_raw = Some(s.fingerprint);
            }
        }
        if o.sensor_implausible {
            // A rejected frame is still a frame: the stream is alive, the reading is not.
            self.m.missed_sensor = 0;
        }
        let frames_lost = if p.lost_window_cycles > 0 {
            if self.m.window_cycles >= p.lost_window_cycles {
                self.m.window_cycles = 0;
                self.m.lost_in_window = 0;
            }
            self.m.window_cycles += 1;
            self.m.lost_in_window = self
                .m
                .lost_in_window
                .saturating_add(u32::from(o.sensor_lost));
            self.m.lost_in_window > p.lost_max
        } else {
            false
        };
        let sensor_fault = o.sensor.and_then(|s| {
            if !s.force_n.is_finite()
                || s.force_n.abs() > p.force_range_n
                || !s.deflection_m.is_finite()
            {
                Some(Fault::SensorOutOfRange)
            } else if p.stuck_cycles > 0 && self.m.same_raw >= p.stuck_cycles {
                Some(Fault::SensorStuck)
            } else if s.force_n.abs() > p.limits.force_n {
                Some(Fault::ForceOverLimit)
            } else if s.deflection_m.abs() > p.limits.deflection_m {
                Some(Fault::DeflectionOverLimit)
            } else {
                None
            }
        });
        if o.link_error {
            Some(Fault::LinkError)
        } else if o.drive_fault {
            Some(o.drive_cause.unwrap_or(Fault::DriveFault))
        } else if o.link_lost {
            Some(Fault::LinkLost)
        } else if o.sensor_restarted {
            Some(Fault::SensorReboot)
        } else if self.m.missed_sensor >= p.stale_cycles {
            Some(Fault::SensorStale)
        } else if frames_lost {
            Some(Fault::SensorFramesLost)
        } else if o.sensor_implausible {
            Some(Fault::SensorOutOfRange)
        } else if sensor_fault.is_some() {
            sensor_fault
        } else if self.m.overruns_in_a_row >= p.overrun_cycles {
            Some(Fault::Overrun)
        } else {
            self.joint_fault(o.joint)
        }
    }
}

#[cfg(test)]
mod tests;
