//! Service side. The validated configuration: what every part of the daemon may trust. Built only by
//! `check`; the loop gets its own part of it as `rt::params` (`loop_params`).

use std::path::PathBuf;
use std::time::Duration;

use super::{
    ActuatorSettings, EthercatSettings, GroupSettings, Limits, LoopSettings, ReferenceSettings,
    SensorChecks, SimulatorSettings,
};
use crate::control::Gains;
use crate::io::sensor::{SensorLayout, SensorScaling};
use crate::rt::lease::Fallback;

/// Where the SEA is.
#[derive(Clone, Debug, PartialEq)]
pub enum BusSettings {
    /// The in-process simulated SEA (no CAN); `seed` picks the noise realisation.
    Sim { seed: u64 },
    /// A SocketCAN interface (real bus, or vcan with `sea-sim run`).
    SocketCan { iface: String },
    /// An EtherCAT segment on a network interface (the `[ethercat]` table).
    Ethercat(EthercatSettings),
}

/// Most CAN buses one daemon drives (`[[bus]]` tables).
pub use crate::io::can_actuators::MAX_BUSES;

/// One bus of the configuration: the `[bus]` table, or one of the `[[bus]]` tables (every one of the same
/// kind, "sim" or "socketcan"). Each has its own SYNC, collect deadline and budget.
#[derive(Clone, Debug, PartialEq)]
pub struct BusLine {
    /// What `[[axis]] bus` names; a single `[bus]` without a name is called by its interface (or `sim`,
    /// `ethercat`).
    pub name: String,
    pub transport: BusSettings,
    /// CAN bit rate (bit/s) for the bus budget.
    pub bitrate: u32,
    /// How long after this bus's SYNC the cycle waits for its axes' frames.
    pub collect_deadline: Duration,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveSettings {
    pub node_id: u8,
    /// Motor rated torque (object 0x6076); the target torque 0x6071 is in per mille of it.
    pub rated_torque_nm: f64,
    /// Heartbeat period the drive is told to produce (0x1017).
    pub heartbeat_producer_ms: u16,
    pub heartbeat_timeout: Duration,
    /// No answer to an SDO request within this is a start-up failure.
    pub sdo_timeout: Duration,
    /// The drive not reaching the next CiA 402 state within this is a fault.
    pub state_timeout: Duration,
    /// sead's own node id on the bus: its heartbeat 0x700 + this, which the drive supervises.
    pub master_node_id: u8,
    /// Period of sead's heartbeat, produced by the loop's cycle (a stalled loop starves it).
    pub master_heartbeat: Duration,
    /// The drive's consumer time for sead's heartbeat (0x1016:1, ms): silence this long and it stops.
    pub master_timeout_ms: u16,
    pub on_master_loss: MasterLoss,
    /// The drive's quick-stop ramp (0x6087) takes the torque limit to zero in this long.
    pub quick_stop_ramp: Duration,
    /// The torque limit in per mille of the rated torque: written to the drive's 0x6072 and 0x6073.
    pub limit_permille: u16,
    /// Cycles in a row without the drive's cyclic feedback (TPDO1) while it runs that are a fault
    /// (0 = check off).
    pub tpdo_missing_cycles: u32,
}

/// What the drive does when sead's heartbeat stops (0x6007); both end at zero torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MasterLoss {
    /// Ramp the torque to zero (0x6087), then switch on disabled.
    QuickStop,
    /// Torque off at once.
    DisableVoltage,
}

impl DriveSettings {
    /// The quick-stop ramp's slope (per mille of rated torque per second): the torque limit to zero in
    /// `quick_stop_ramp`.
    pub fn torque_slope_permille_per_s(&self) -> u32 {
        let ramp_s = self.quick_stop_ramp.as_secs_f64();
        (f64::from(self.limit_permille) / ramp_s)
            .ceil()
            .clamp(1.0, f64::from(u32::MAX)) as u32
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct SensorSettings {
    /// The sensor board's frame layout, from a DBC file (the shipped one unless `sensor.dbc` names another).
    pub layout: SensorLayout,
    /// Frame id and the raw → SI scaling (force in N via the spring stiffness).
    pub params: SensorScaling,
    /// What the supervisor holds the stream to (stale, stuck, range, lost samples).
    pub checks: SensorChecks,
}

#[derive(Clone, Debug, PartialEq)]
pub struct SocketSettings {
    pub path: PathBuf,
    pub group: Option<String>,
    /// Clients served at once; one more connection beyond them may still ask `status` or `disable`.
    pub max_clients: usize,
    /// Default command lease (ms); 0 = none unless a client asks for one.
    pub lease_ms: u32,
    pub on_lease_expired: Fallback,
}

/// Default `[bus] bitrate` (bit/s).
pub const DEFAULT_BITRATE: u32 = 1_000_000;

/// Default `[socket] max_clients`.
pub const DEFAULT_MAX_CLIENTS: usize = 16;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TelemetrySettings {
    pub queue_len: usize,
    pub status_line: bool,
}

/// One actuator: its drive and sensor board, its constants, limits, controller and reference.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisSettings {
    /// Unique in the group; what the socket's `"axis"` and `seactl --axis` name.
    pub name: String,
    /// The index in `Settings::buses` of the bus its drive and sensor board are on.
    pub bus: usize,
    pub drive: DriveSettings,
    pub sensor: SensorSettings,
    pub actuator: ActuatorSettings,
    pub limits: Limits,
    /// The law and its full, validated parameters.
    pub controller: Gains,
    pub reference: ReferenceSettings,
}

/// The name of the one axis of a file without `[[axis]]` tables.
pub const SINGLE_AXIS_NAME: &str = "sea";

/// A configuration every part of the daemon may trust.
#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// The first bus's transport (`buses[0].transport`), what single-bus code reads.
    pub bus: BusSettings,
    /// The first bus's bit rate (`buses[0].bitrate`; `[bus] bitrate`, default 1 Mbit/s).
    pub bitrate: u32,
    /// Every bus, at least one, at most `MAX_BUSES`; more than one only for CAN (`[[bus]]`).
    pub buses: Vec<BusLine>,
    /// At least one, at most `io::actuator::MAX_AXES`, in the order of the file (axis 0 first).
    pub axes: Vec<AxisSettings>,
    pub group: GroupSettings,
    pub cycle: LoopSettings,
    pub socket: SocketSettings,
    pub telemetry: TelemetrySettings,
    /// The embedded simulator's fault schedule (`[simulator]`; none by default, and none but on `sim`).
    pub simulator: SimulatorSettings,
}

/// The longest period the EESO-MFFC is known to be smooth at (ms): its design point is 1 kHz.
const EESO_MEASURED_PERIOD_MS: f64 = 2.0;

impl Settings {
    /// Axis 0 (every configuration has it): the single axis of a file without `[[axis]]`.
    pub fn first(&self) -> &AxisSettings {
        &self.axes[0]
    }

    pub fn first_mut(&mut self) -> &mut AxisSettings {
        &mut self.axes[0]
    }

    /// What is valid but outside what the project measured, one sentence each (`sead --check` prints them,
    /// the daemon logs them as warnings at start-up).
    pub fn advisories(&self) -> Vec<String> {
        let period_ms = self.cycle.period.as_secs_f64() * 1e3;
        self.axes
            .iter()
            .filter(|a| matches!(a.controller, Gains::Eeso(_)) && period_ms > EESO_MEASURED_PERIOD_MS)
            .map(|a| {
                format!(
                    "axis {}: eeso-mffc at a {period_ms} ms period: it was designed and measured at 1 ms; \
                     at 10 ms on the simulator its command rings into the torque limit on ~4 % of the \
                     cycles (docs/safety.md, scripts/long-period-stalls.sh)",
                    a.name
                )
            })
            .collect()
    }

    /// The indices of the axes on bus `bus`, in the loop's order.
    pub fn axes_on(&self, bus: usize) -> impl Iterator<Item = usize> + '_ {
        self.axes
            .iter()
            .enumerate()
            .filter(move |(_, a)| a.bus == bus)
            .map(|(i, _)| i)
    }

    /// The index of the axis called `name`.
    pub fn axis_index(&self, name: &str) -> Option<usize> {
        self.axes.iter().position(|a| a.name == name)
    }
}
