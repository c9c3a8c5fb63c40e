//! 1 kHz path. The loop's telemetry sample: one per axis per cycle, `Copy` and fixed size, pushed into the
//! telemetry queue (`rt::channels`) and read by the status block, the socket and the recorder.

use crate::control::ModeKind;
use crate::io::actuator::Axis;
use crate::rt::snapshot::CycleInputs;
use crate::rt::supervisor::State;

/// One axis' telemetry for one cycle, the one sample type every consumer (status block, socket, recorder)
/// reads. `Copy`, fixed size; loop-wide fields (state, latencies) are repeated in each axis' sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub axis: Axis,
    pub cycle: u64,
    pub t_s: f64,
    pub ref_n: f64,
    pub force_n: f64,
    pub cmd_nm: f64,
    pub d_hat: f64,
    pub alpha_hat: f64,
    /// The law's force-rate estimate F̂' (N/s; `control::Estimates::force_rate`).
    pub force_rate_hat: f64,
    pub state: State,
    pub mode: ModeKind,
    pub wake_latency_ns: u64,
    pub compute_ns: u64,
    /// A valid sensor frame arrived this cycle.
    pub sensor_fresh: bool,
    /// The command sat at the torque limit.
    pub at_limit: bool,
    /// The drive reports its power stage supplied (CiA 402 statusword bit 4); false under STO.
    pub voltage_enabled: bool,
    /// What the cycle read (for exact replay): this axis' feedback and the loop-wide inputs.
    pub inputs: CycleInputs,
}

impl Sample {
    /// Axis 0 before anything ran: disabled, zero force, every value 0, no sensor frame; a cycle fills
    /// in the rest over it.
    pub const IDLE: Sample = Sample {
        axis: Axis::FIRST,
        cycle: 0,
        t_s: 0.0,
        ref_n: 0.0,
        force_n: 0.0,
        cmd_nm: 0.0,
        d_hat: 0.0,
        alpha_hat: 0.0,
        force_rate_hat: 0.0,
        state: State::Disabled,
        mode: ModeKind::ZeroForce,
        wake_latency_ns: 0,
        compute_ns: 0,
        sensor_fresh: false,
        at_limit: false,
        voltage_enabled: false,
        inputs: CycleInputs::NONE,
    };
}

#[cfg(test)]
impl Sample {
    /// Axis 0 enabled and tracking at `cycle` (1 ms periods), a fresh sensor frame: the service side's
    /// unit tests' sample.
    pub(crate) fn enabled_at(cycle: u64) -> Sample {
        Sample {
            cycle,
            t_s: cycle as f64 * 1e-3,
            state: State::Enabled,
            mode: ModeKind::Tracking,
            sensor_fresh: true,
            voltage_enabled: true,
            ..Sample::IDLE
        }
    }
}
