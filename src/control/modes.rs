//! Operating modes as reference sources: force tracking (a trajectory or a streamed setpoint), zero force,
//! and joint impedance F_d = −(K·q + D·q')/r (64). The joint signals come from the joint potentiometer through
//! a `SetpointFilter` used as a tracking differentiator (q, q', q'').

use super::Reference;
use super::params::{ControlConfigError, non_negative, positive};
use super::reference::{SetpointFilter, Trajectory};

/// Joint angle (rad) and its first two derivatives.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointState {
    pub q: f64,
    pub dq: f64,
    pub ddq: f64,
}

/// Eq (64) with optional damping.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ImpedanceParams {
    /// Joint stiffness K (Nm/rad); the paper's 0.035 Nm/deg is `0.035 * 180/π`.
    pub stiffness_nm_per_rad: f64,
    /// Joint damping D (Nm s/rad).
    pub damping_nms_per_rad: f64,
    /// Joint radius r (m).
    pub radius_m: f64,
    /// Equilibrium joint angle (rad).
    pub q0: f64,
}

impl Default for ImpedanceParams {
    fn default() -> Self {
        ImpedanceParams {
            stiffness_nm_per_rad: 0.035 * 180.0 / core::f64::consts::PI,
            damping_nms_per_rad: 0.0,
            radius_m: 0.05,
            q0: 0.0,
        }
    }
}

impl ImpedanceParams {
    pub fn validate(self) -> Result<Self, ControlConfigError> {
        non_negative("stiffness_nm_per_rad", self.stiffness_nm_per_rad)?;
        non_negative("damping_nms_per_rad", self.damping_nms_per_rad)?;
        positive("radius_m", self.radius_m)?;
        if !self.q0.is_finite() {
            return Err(ControlConfigError::Invalid {
                field: "q0",
                reason: "must be finite",
            });
        }
        Ok(self)
    }

    pub fn reference(&self, j: &JointState) -> Reference {
        let (k, d, r) = (
            self.stiffness_nm_per_rad,
            self.damping_nms_per_rad,
            self.radius_m,
        );
        Reference {
            f: -(k * (j.q - self.q0) + d * j.dq) / r,
            df: -(k * j.dq + d * j.ddq) / r,
            ddf: -(k * j.ddq) / r,
        }
    }
}

/// Which kind of reference the loop follows, as users name it (socket, status, recordings). A [`Mode`] is
/// one of these with its parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ModeKind {
    /// A streamed setpoint or a trajectory.
    Tracking,
    ZeroForce,
    Impedance,
}

impl ModeKind {
    pub const ALL: [ModeKind; 3] = [ModeKind::Tracking, ModeKind::ZeroForce, ModeKind::Impedance];

    /// Stable name for the socket, status and recordings.
    pub fn name(self) -> &'static str {
        match self {
            ModeKind::Tracking => "tracking",
            ModeKind::ZeroForce => "zero-force",
            ModeKind::Impedance => "impedance",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }
}

/// Where the force reference comes from.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Mode {
    Trajectory(Trajectory),
    Setpoint(SetpointFilter),
    ZeroForce,
    Impedance(ImpedanceParams),
}

impl Mode {
    pub fn kind(&self) -> ModeKind {
        match self {
            Mode::Trajectory(_) | Mode::Setpoint(_) => ModeKind::Tracking,
            Mode::ZeroForce => ModeKind::ZeroForce,
            Mode::Impedance(_) => ModeKind::Impedance,
        }
    }

    /// The reference for this period. `t` is the time since the mode started (s); `joint` is only read by
    /// the impedance mode.
    pub fn reference(&mut self, t: f64, joint: &JointState, dt: f64) -> Reference {
        match self {
            Mode::Trajectory(tr) => tr.eval(t),
            Mode::Setpoint(sp) => sp.step(dt),
            Mode::ZeroForce => Reference::default(),
            Mode::Impedance(p) => p.reference(joint),
        }
    }
}
