//! 1 kHz path (built before it starts). The loop's own parameters: what `ControlCycle`, `AxisLoop` and the
//! supervisor are made from. `service::config` validates the TOML file and builds these; the loop never sees
//! the file's format, so a change there neither recompiles nor re-reviews this side.

use std::time::Duration;

use crate::control::Gains;
use crate::control::gains::GainRanges;
use crate::io::sensor::Linear;
use crate::rt::lease::LeaseParams;

/// Everything one `ControlCycle` is built from: its axes in order (axis 0 first), the group's fault policy,
/// the period and the lease.
#[derive(Clone, Debug, PartialEq)]
pub struct CycleParams {
    pub axes: Vec<AxisParams>,
    pub group: GroupSettings,
    pub cycle: LoopSettings,
    pub lease: LeaseParams,
}

/// One axis as the loop sees it: its law, start reference, limits, mechanics and sensor checks.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisParams {
    /// Unique in the group; how status and the journal name it.
    pub name: String,
    /// The law and its full, validated parameters.
    pub controller: Gains,
    pub reference: ReferenceSettings,
    pub limits: Limits,
    pub actuator: ActuatorSettings,
    /// The spring potentiometer's raw → m scaling (the deflection a force reading comes from).
    pub spring: Linear,
    pub sensor: SensorChecks,
}

/// The supervisor's thresholds on one sensor board's stream.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorChecks {
    /// Force the spring potentiometer can report at its ends (N); a reading beyond it means a broken sensor.
    pub force_range_n: f64,
    /// Missing sensor frames tolerated in a row before the fault.
    pub stale_cycles: u32,
    /// Identical raw samples in a row taken as a stuck sensor (0 = check off).
    pub stuck_cycles: u32,
    /// More samples than this lost (by the board's counter) within `lost_window_cycles` is a fault
    /// (0 with a window of 0 = check off).
    pub lost_max: u32,
    pub lost_window_cycles: u32,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatorSettings {
    pub spring_stiffness_n_per_m: f64,
    pub screw_lead_m: f64,
    pub joint_radius_m: f64,
}

/// Safety limits; every setpoint is clamped to them, every measurement checked against them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    pub force_n: f64,
    pub deflection_m: f64,
    pub torque_nm: f64,
    pub setpoint_force_n: f64,
    pub setpoint_rate_n_per_s: f64,
    /// What the live gains may be (configuration, SIGHUP and socket alike).
    pub gains: GainRanges,
    /// Joint range of motion, when configured.
    pub joint: Option<JointRange>,
    /// |joint speed| above this (rad/s) is a fault, when configured.
    pub joint_speed_rad_s: Option<f64>,
}

/// The joint's range of motion: outside `[min_rad, max_rad]` a virtual wall pushes back (stiffness
/// `wall_nm_per_rad`, added to every reference); beyond it by more than `margin_rad` is a fault.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointRange {
    pub min_rad: f64,
    pub max_rad: f64,
    pub margin_rad: f64,
    pub wall_nm_per_rad: f64,
}

/// Default `[limits] joint_margin_rad` (about 3°).
pub const DEFAULT_JOINT_MARGIN_RAD: f64 = 0.05;
/// Default `[limits] joint_wall_nm_per_rad`: the paper's impedance stiffness, 0.035 Nm/deg.
pub const DEFAULT_JOINT_WALL_NM_PER_RAD: f64 = 0.035 * 180.0 / std::f64::consts::PI;

/// The built-in force reference the daemon tracks at start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ReferenceSettings {
    Constant {
        force_n: f64,
    },
    Sine {
        amplitude_n: f64,
        frequency_hz: f64,
        offset_n: f64,
    },
    ZeroForce,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OverrunPolicy {
    /// Skip the missed periods and stay on the grid; fault after `fault_after` consecutive overruns.
    Skip { fault_after: u32 },
    /// Fault at the first overrun.
    Fault,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopSettings {
    pub period: Duration,
    /// How long after SYNC the loop waits for the sensor and drive frames.
    pub collect_deadline: Duration,
    pub priority: i32,
    pub cpu: Option<usize>,
    pub overrun: OverrunPolicy,
    /// Enable the drive and track the reference as soon as the drive is up (simulator setups only).
    pub enable_on_start: bool,
}

/// What a fault on one axis does to the others.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultPolicy {
    /// A fault on any axis acts on every axis in the same cycle (`on_peer_fault` says how).
    All,
    /// Only the faulted axis stops (independent actuators on a bench).
    PerAxis,
}

/// What the axes that did not fault do under `FaultPolicy::All`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PeerFaultReaction {
    /// Zero torque in the same cycle, drive disabled the next (the fault `peer-fault`).
    ZeroTorque,
    /// Stay enabled and controlled, transparent (zero force).
    ZeroForce,
    /// Stay enabled, impedance around the joint position at the fault.
    Hold,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupSettings {
    pub fault_policy: FaultPolicy,
    pub on_peer_fault: PeerFaultReaction,
    /// Joint stiffness (Nm/rad) of `PeerFaultReaction::Hold`.
    pub hold_stiffness_nm_per_rad: f64,
}

impl Default for GroupSettings {
    fn default() -> Self {
        Self {
            fault_policy: FaultPolicy::All,
            on_peer_fault: PeerFaultReaction::ZeroTorque,
            hold_stiffness_nm_per_rad: DEFAULT_JOINT_WALL_NM_PER_RAD,
        }
    }
}
