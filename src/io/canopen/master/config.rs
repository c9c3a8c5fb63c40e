//! 1 kHz path (built at start-up). What the master is told about its drive: the validated parameters, how
//! the drive supervises the master, and the identity it must have.

use crate::io::canopen::NodeId;

/// Whether start-up writes the PDO configuration or only checks that the drive already has it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PdoSetup {
    Configure,
    Verify,
}

/// The master's parameters (validated by the daemon's config layer).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveConfig {
    pub node: NodeId,
    /// Written to the drive's 0x1017.
    pub heartbeat_producer_ms: u16,
    /// The master declares the drive dead after this long without a heartbeat.
    pub heartbeat_timeout_ns: u64,
    pub sdo_timeout_ns: u64,
    /// Longest wait for one step of the 402 enable sequence.
    pub transition_timeout_ns: u64,
    pub pdo_setup: PdoSetup,
    /// Run the enable sequence as soon as start-up is done.
    pub enable_on_start: bool,
    /// The motor rated torque (Nm) the configuration assumes; start-up fails when the drive's 0x6076
    /// (whole mNm) is not this rounded to whole mNm. `None`: take whatever the drive says.
    pub expected_rated_torque_nm: Option<f64>,
    /// The drive supervises the master (its heartbeat, 0x1016) and clamps on its own; `None`: neither
    /// (scripted test drives that have no such objects).
    pub supervision: Option<Supervision>,
    /// Polls in a row without a TPDO1 while running that latch `TpdoMissing` (0 = check off).
    pub tpdo_missing_cycles: u32,
}

/// What the drive does when it loses its master (0x6007), both ending at zero torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnMasterLoss {
    /// Quick stop: torque ramps to zero on 0x6087, then switch on disabled (0x6007 = 3, 0x605A = 2).
    QuickStop,
    /// Disable voltage: torque off at once (0x6007 = 2).
    DisableVoltage,
}

impl OnMasterLoss {
    /// The 0x6007 abort connection option code.
    pub fn abort_connection_code(self) -> i16 {
        match self {
            Self::QuickStop => 3,
            Self::DisableVoltage => 2,
        }
    }
}

/// 0x605A quick stop option: slow down on the quick-stop ramp (0x6087 in torque mode), then switch on
/// disabled: zero torque and the drive off.
pub const QUICK_STOP_OPTION: i16 = 2;
/// 0x605E fault reaction option: disable drive function, torque off at once.
pub const FAULT_REACTION_OPTION: i16 = 0;

/// The master's own heartbeat and what start-up writes (and reads back) so that the drive stops itself
/// when the master goes silent, and clamps torque and current whatever the master sends.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Supervision {
    /// The master's node id: its heartbeat is 0x700 + this, one byte (its NMT state, operational).
    pub master_node: NodeId,
    /// The master's heartbeat period, on the time passed to `poll` (the loop's grid: a stalled loop
    /// starves it).
    pub heartbeat_period_ns: u64,
    /// 0x1016:1 consumer time (ms): the drive reacts after this long without the master's heartbeat.
    pub consumer_timeout_ms: u16,
    pub on_loss: OnMasterLoss,
    /// 0x6087 torque slope (per mille of rated torque per second) of the quick-stop ramp.
    pub torque_slope_permille_per_s: u32,
    /// 0x6072 max torque and 0x6073 max current (per mille of rated torque / rated current).
    pub max_torque_permille: u16,
    pub max_current_permille: u16,
}

impl Supervision {
    /// The 0x1016:1 entry: master node id in bits 16..23, consumer time in ms below.
    pub fn consumer_entry(&self) -> u32 {
        u32::from(self.master_node.get()) << 16 | u32::from(self.consumer_timeout_ms)
    }
}

/// A [`DriveConfig`] that cannot work.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DriveConfigError {
    #[error("heartbeat producer time must be at least 1 ms")]
    NoHeartbeat,
    #[error("heartbeat timeout ({timeout_ns} ns) must exceed the producer time ({producer_ms} ms)")]
    HeartbeatTimeoutTooShort { timeout_ns: u64, producer_ms: u16 },
    #[error("{0} timeout must be non-zero")]
    ZeroTimeout(&'static str),
    #[error("master node id {0} is the drive's node id")]
    MasterIsDrive(u8),
    #[error(
        "master heartbeat period must be non-zero and at most half the drive's consumer time ({timeout_ms} ms)"
    )]
    MasterHeartbeat { timeout_ms: u16 },
}

impl DriveConfig {
    pub fn validate(&self) -> Result<(), DriveConfigError> {
        if self.heartbeat_producer_ms == 0 {
            return Err(DriveConfigError::NoHeartbeat);
        }
        if self.heartbeat_timeout_ns <= u64::from(self.heartbeat_producer_ms) * 1_000_000 {
            return Err(DriveConfigError::HeartbeatTimeoutTooShort {
                timeout_ns: self.heartbeat_timeout_ns,
                producer_ms: self.heartbeat_producer_ms,
            });
        }
        if self.sdo_timeout_ns == 0 {
            return Err(DriveConfigError::ZeroTimeout("SDO"));
        }
        if self.transition_timeout_ns == 0 {
            return Err(DriveConfigError::ZeroTimeout("transition"));
        }
        if let Some(s) = self.supervision {
            if s.master_node == self.node {
                return Err(DriveConfigError::MasterIsDrive(s.master_node.get()));
            }
            if s.heartbeat_period_ns == 0
                || s.heartbeat_period_ns * 2 > u64::from(s.consumer_timeout_ms) * 1_000_000
            {
                return Err(DriveConfigError::MasterHeartbeat {
                    timeout_ms: s.consumer_timeout_ms,
                });
            }
        }
        Ok(())
    }
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            node: NodeId::default(),
            heartbeat_producer_ms: 50,
            heartbeat_timeout_ns: 150_000_000,
            sdo_timeout_ns: 100_000_000,
            transition_timeout_ns: 200_000_000,
            pdo_setup: PdoSetup::Configure,
            enable_on_start: false,
            expected_rated_torque_nm: None,
            supervision: None,
            tpdo_missing_cycles: 0,
        }
    }
}
