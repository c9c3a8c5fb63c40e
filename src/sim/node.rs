//! `SimNode`: the emulated CiA 402 drive and the sensor board on one bus, backed by one `Sea`.
//!
//! Sans-IO: `handle(frame, now)` takes a received frame, `poll(now)` lets time pass, `pop()` hands out what
//! the node sends (frames, and error frames when injected). Time is the runner's, in ns. After `new`
//! nothing allocates: the outbox and the delay line are fixed-capacity.
//!
//! Two clocks. The node's clock is the runner's time passed to `handle` and `poll` (`sea-sim run`: its
//! monotonic clock, polled at least once a period even when no frame arrives; `SimBus`: its simulated
//! clock). Everything the drive does by itself runs on it: the heartbeat producer, the consumer heartbeat
//! (0x1016:1) that supervises the master, and its reaction (0x6007). The plant's clock depends on `Timing`.
//!
//! Lockstep (the default): every SYNC advances the plant by one period, then the board and the drive
//! sample it, so a run is the same whatever the scheduling. A SYNC is the master's, though, and a dead master
//! sends none: once the consumer heartbeat has timed out, the plant runs on the node's clock (from the last
//! SYNC on, so no time is lost), and the reaction's torque ramp and the current's decay happen in the plant
//! as they would on hardware; the next SYNC hands the plant back to lockstep. While the master is alive and
//! merely pauses its SYNCs, the plant waits (the drive meanwhile holds the last target torque, as a real
//! one does). Free-running: the plant advances on the node's clock, and a SYNC only samples it.
//!
//! The fault schedule (`[faults]`) runs on simulated time: SYNC periods in lockstep, elapsed time in free-run.

mod faults;
mod nmt;
mod sdo;

use crate::io::can::{CanErrorKind, CanFrame};
use crate::io::canopen::emcy::Emcy;
use crate::io::canopen::nmt::{
    NmtCommand, NmtState, NmtTarget, decode_nmt, encode_heartbeat, is_sync,
};
use crate::io::canopen::pdo::{Rpdo1, Tpdo1};
use crate::io::canopen::sdo::{
    Expedited, Initiate, ObjAddr, SdoAbort, SdoRequest, SdoResponse, Segment,
};
use crate::io::canopen::{BadNodeId, CobKind, NodeId, classify, cob};
use crate::io::cia402::torque_to_per_mille;
use crate::io::cia402::{Command, MODE_CST};
use crate::io::sensor::{LayoutError, RawSample, SHIPPED_DBC, SensorLayout};
use crate::plant::{ADC_MAX, HumanMotion, PlantError, Sea, SeaParams, SensorParams, SensorSample};

use super::consumer::{ConsumerState, HeartbeatConsumer};
use super::drive402::{Drive402, PowerState};
use super::faults::{FaultConfigError, Faults, FaultsConfig, NoiseGen, SensorChannel};
use super::od::{ObjectDictionary, OdDefaults, OdError, abort_connection, consumer_entry};
use crate::fixed::Fifo;
use sdo::UploadTransfer;
use sead_od::index;

/// Frames the node can hold for the runner between two `pop` drains.
pub const OUTBOX_CAPACITY: usize = 64;
/// Sensor frames the delay fault can hold back.
pub const DELAY_CAPACITY: usize = 64;
/// EMCY codes (CiA 301): "PDO not processed due to length error" (too short) and "PDO length exceeded".
const EMCY_PDO_LENGTH: u16 = 0x8210;
const EMCY_PDO_LENGTH_EXCEEDED: u16 = 0x8220;
/// EMCY codes (CiA 301): "life guard error or heartbeat error" (a consumer heartbeat timed out) and
/// "recovered from bus off".
pub const EMCY_HEARTBEAT: u16 = 0x8130;
pub const EMCY_BUS_OFF_RECOVERED: u16 = 0x8140;
/// Error register 0x1001 bits: generic error, communication error.
const ERR_GENERIC: u8 = 0x01;
const ERR_COMMUNICATION: u8 = 0x10;
/// The sensor board's frame id unless told otherwise (`config/sensor_board.dbc`).
pub const DEFAULT_SENSOR_FRAME_ID: u32 = 0x120;
/// The longest the plant catches up on the node's clock in one go; a runner that stalled longer skips the
/// rest.
const MAX_CATCH_UP_NS: u64 = 1_000_000_000;
/// Bytes RPDO1 maps: controlword + target torque.
const RPDO1_LEN: usize = 4;
/// The highest synchronous PDO transmission type (CiA 301: 1..=240 every n-th SYNC, 0 acyclic on SYNC).
const SYNC_TYPE_MAX: u8 = 240;
/// The visible strings (0x1008 device name, 0x100A software version): longer than 4 bytes, so a master
/// reads them with a segmented upload.
const DEVICE_NAME: &[u8] = b"sead sea-sim CiA 402 drive";
const SOFTWARE_VERSION: &[u8] = concat!("sead ", env!("CARGO_PKG_VERSION")).as_bytes();

/// What advances the plant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Timing {
    /// One period per SYNC: deterministic.
    #[default]
    Lockstep,
    /// On the node's own clock (time passed to `poll`).
    FreeRun,
}

/// Everything a simulator needs; `SimBus::new` and `sea-sim run` take this.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimParams {
    pub sea: SeaParams,
    pub sensors: SensorParams,
    pub human: HumanMotion,
    /// Seeds the sensor noise and the fault noise bursts.
    pub seed: u64,
    /// CANopen node id of the drive, 1..=127.
    pub node_id: u8,
    /// SYNC period the plant advances by in lockstep, and its step in free-run (s).
    pub period_s: f64,
    pub timing: Timing,
    /// Heartbeat producer time 0x1017 at power-up (ms; 0 = off).
    pub heartbeat_ms: u16,
    /// Motor rated torque 0x6076 (Nm); target and actual torque are per mille of it.
    pub rated_torque_nm: f64,
    /// CAN id of the sensor board's frame (standard id; must not be one of the drive's COB-IDs, NMT or
    /// SYNC). The daemon's `sensor.frame_id`.
    pub sensor_frame_id: u32,
    pub faults: FaultsConfig,
}

impl Default for SimParams {
    fn default() -> Self {
        Self {
            sea: SeaParams::default(),
            sensors: SensorParams::default(),
            human: HumanMotion::Fixed,
            seed: 1,
            node_id: 1,
            period_s: 1e-3,
            timing: Timing::Lockstep,
            heartbeat_ms: 100,
            rated_torque_nm: 0.05,
            sensor_frame_id: DEFAULT_SENSOR_FRAME_ID,
            faults: FaultsConfig::default(),
        }
    }
}

/// Why a simulator could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    #[error(transparent)]
    NodeId(#[from] BadNodeId),
    #[error("faults: {0}")]
    Faults(#[from] FaultConfigError),
    #[error("sensor board layout: {0}")]
    Layout(#[from] LayoutError),
    #[error("period_s must be within 100 µs..=100 ms, got {0}")]
    Period(f64),
    #[error("rated_torque_nm must be finite, positive and below 4294 Nm, got {0}")]
    RatedTorque(f64),
    #[error("a simulated bus needs at least one node")]
    NoNodes,
    #[error("delay_sensor.delay_s holds back more than {DELAY_CAPACITY} sensor frames")]
    DelayTooLong,
    #[error(
        "sensor_frame_id {0:#x} must be a standard id other than NMT (0x000), SYNC (0x080) and the \
         drive's own COB-IDs"
    )]
    SensorFrameId(u32),
}

/// What the node puts on the bus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SimOutput {
    Frame(CanFrame),
    /// An injected error frame; a SocketCAN runner sends it with CAN_ERR_FLAG, the in-process bus reports
    /// it as `BusEvent::Error`.
    Error(CanErrorKind),
}

/// Counters for the runner's log and for tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimStats {
    pub syncs: u64,
    pub plant_steps: u64,
    pub sensor_frames: u64,
    pub sensor_dropped: u64,
    pub sensor_delayed: u64,
    pub heartbeats: u64,
    pub sdo_requests: u64,
    pub emcys: u64,
    pub error_frames: u64,
    /// Outputs lost because the runner did not drain the outbox.
    pub outbox_overflow: u64,
    /// Heartbeats received from the producer 0x1016:1 watches.
    pub master_heartbeats: u64,
    /// Consumer heartbeat timeouts (each one an EMCY 0x8130 and the 0x6007 reaction).
    pub consumer_timeouts: u64,
    /// Plant steps taken on the node's clock in lockstep because the master was lost.
    pub unsynced_steps: u64,
    /// Drive frames not sent because the drive was off the bus (bus-off, rebooting).
    pub drive_frames_suppressed: u64,
    pub tpdo_suppressed: u64,
}

/// The emulated drive + sensor board.
pub struct SimNode {
    sea: Sea,
    layout: SensorLayout,
    node: NodeId,
    timing: Timing,
    period_ns: u64,
    period_s: f64,
    k_m: f64,
    rated_torque_nm: f64,
    rated_current_a: f64,
    /// The power stage's own current limit (A): it caps the current whatever 0x6072 / 0x6073 allow.
    current_limit_a: f64,
    sensor_frame_id: u32,
    od_defaults: OdDefaults,
    od: ObjectDictionary,
    drive: Drive402,
    nmt: NmtState,
    faults: Faults,
    noise: NoiseGen,
    start_ns: Option<u64>,
    now_ns: u64,
    next_heartbeat_ns: Option<u64>,
    next_step_ns: u64,
    sensor_counter: u8,
    sensor_seq: u64,
    frozen: Option<SensorSample>,
    drive_fault_raised: bool,
    error_burst_sent: bool,
    internal_limit: bool,
    /// The 402 state `refresh_status` last saw: entering a state starts (or ends) its ramp.
    last_state: PowerState,
    /// Torque demand (per mille) while a quick stop or a fault reaction ramps it to zero at 0x6087.
    ramp_pm: Option<f64>,
    /// Torque the last plant step applied (per mille): where a ramp starts.
    applied_pm: f64,
    /// Node-clock time of what is being processed: `now_ns`, or the grid time of a plant step taken on the
    /// node's clock, or the consumer heartbeat's deadline.
    event_ns: u64,
    /// When the present 402 state was entered (node clock).
    state_since_ns: u64,
    consumer: HeartbeatConsumer,
    /// Node-clock time of the last SYNC.
    last_sync_ns: Option<u64>,
    /// Lockstep only: the master is lost and no SYNC has come since, so the plant runs on the node's clock.
    unsynced: bool,
    /// A synchronous RPDO1 received since the last SYNC: actuated at the next one.
    pending_rpdo: Option<Rpdo1>,
    /// Every RPDO1 acts at the next SYNC whatever 0x1400:2 says (behind an ESC: EtherCAT outputs).
    outputs_on_sync: bool,
    /// The 0x6007 "fault" reaction fired; the fault is present while the master stays lost.
    master_fault: bool,
    /// Injected faults in force.
    bus_off: bool,
    sto: bool,
    quick_stop_input: bool,
    drive_rebooted: bool,
    drive_down: bool,
    sensor_rebooted: bool,
    sensor_down: bool,
    /// The next sample sets the encoder's zero (the board's, after its reboot; the drive's, after its boot).
    sensor_zero_pending: bool,
    sensor_encoder_zero: i32,
    drive_zero_pending: bool,
    drive_encoder_zero: i32,
    last_sdo_addr: ObjAddr,
    upload: Option<UploadTransfer>,
    outbox: Fifo<SimOutput, OUTBOX_CAPACITY>,
    delayed: Fifo<(u64, CanFrame), DELAY_CAPACITY>,
    stats: SimStats,
}

impl SimNode {
    /// Validates `p`, builds the plant at rest and the drive in pre-operational, with its boot-up message
    /// already in the outbox.
    pub fn new(p: &SimParams) -> Result<Self, SimError> {
        let node = NodeId::new(p.node_id)?;
        if !(1e-4..=0.1).contains(&p.period_s) {
            return Err(SimError::Period(p.period_s));
        }
        if !(p.rated_torque_nm > 0.0 && p.rated_torque_nm < 4294.0) {
            return Err(SimError::RatedTorque(p.rated_torque_nm));
        }
        let faults = p.faults.validate()?;
        let period_ns = (p.period_s * 1e9).round() as u64;
        if let Some(d) = faults.delay_sensor
            && d.delay_ns / period_ns >= DELAY_CAPACITY as u64
        {
            return Err(SimError::DelayTooLong);
        }
        let id = u32::from(p.node_id);
        let drive_ids = [
            cob::EMCY,
            cob::TPDO1,
            cob::RPDO1,
            cob::SDO_TX,
            cob::SDO_RX,
            cob::HEARTBEAT,
        ]
        .map(|base| base + id);
        if p.sensor_frame_id > crate::io::can::frame::STD_ID_MAX
            || p.sensor_frame_id == cob::NMT
            || p.sensor_frame_id == cob::SYNC
            || drive_ids.contains(&p.sensor_frame_id)
        {
            return Err(SimError::SensorFrameId(p.sensor_frame_id));
        }
        let sea = Sea::try_new(p.sea, p.sensors, p.human, p.seed)?;
        let layout = SensorLayout::from_dbc(SHIPPED_DBC)?;
        let k_m = p.sea.torque_constant_nm_per_a;
        let rated_current_a = p.rated_torque_nm / k_m;
        // The drive's torque limit is what its current limit allows.
        let max_torque_nm = p.sea.drive.current_limit_a * k_m;
        let od_defaults = OdDefaults {
            node_id: p.node_id,
            heartbeat_ms: p.heartbeat_ms,
            rated_torque_mnm: (p.rated_torque_nm * 1e3).round() as u32,
            rated_current_ma: (rated_current_a * 1e3).round() as u32,
            max_torque_permille: torque_to_per_mille(max_torque_nm, p.rated_torque_nm).max(1)
                as u16,
            max_current_permille: (p.sea.drive.current_limit_a / rated_current_a * 1000.0)
                .round()
                .clamp(1.0, f64::from(u16::MAX)) as u16,
        };
        let mut n = Self {
            sea,
            layout,
            node,
            timing: p.timing,
            period_ns,
            period_s: period_ns as f64 * 1e-9,
            k_m,
            rated_torque_nm: f64::from(od_defaults.rated_torque_mnm) * 1e-3,
            rated_current_a: f64::from(od_defaults.rated_current_ma) * 1e-3,
            current_limit_a: p.sea.drive.current_limit_a,
            sensor_frame_id: p.sensor_frame_id,
            od: ObjectDictionary::new(&od_defaults),
            od_defaults,
            drive: Drive402::new(),
            nmt: NmtState::BootUp,
            faults,
            noise: NoiseGen::new(p.seed),
            start_ns: None,
            now_ns: 0,
            next_heartbeat_ns: None,
            next_step_ns: 0,
            sensor_counter: 0,
            sensor_seq: 0,
            frozen: None,
            drive_fault_raised: false,
            error_burst_sent: false,
            internal_limit: false,
            last_state: PowerState::NotReadyToSwitchOn,
            ramp_pm: None,
            applied_pm: 0.0,
            event_ns: 0,
            state_since_ns: 0,
            consumer: HeartbeatConsumer::off(),
            last_sync_ns: None,
            unsynced: false,
            pending_rpdo: None,
            outputs_on_sync: false,
            master_fault: false,
            bus_off: false,
            sto: false,
            quick_stop_input: false,
            drive_rebooted: false,
            drive_down: false,
            sensor_rebooted: false,
            sensor_down: false,
            sensor_zero_pending: false,
            sensor_encoder_zero: 0,
            drive_zero_pending: false,
            drive_encoder_zero: 0,
            last_sdo_addr: ObjAddr::new(0, 0),
            upload: None,
            outbox: Fifo::new(),
            delayed: Fifo::new(),
            stats: SimStats::default(),
        };
        n.boot(false);
        Ok(n)
    }

    /// Act on every RPDO1 at the next SYNC, as EtherCAT outputs are (latched on SYNC0, or on the frame's
    /// SYNC without DC), whatever 0x1400:2 says. Kept across resets.
    pub fn actuate_outputs_on_sync(&mut self) {
        self.outputs_on_sync = true;
    }

    pub fn nmt_state(&self) -> NmtState {
        self.nmt
    }

    pub fn power_state(&self) -> PowerState {
        self.drive.state()
    }

    pub fn plant(&self) -> &Sea {
        &self.sea
    }

    pub fn stats(&self) -> SimStats {
        self.stats
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The motor current the drive commands now (A): in CST, the target torque in operation enabled, the
    /// ramp while a quick stop or a fault reaction brings it to zero, else 0; always within the drive's own
    /// limits 0x6072 (torque) and 0x6073 (current), whatever the master sent.
    pub fn current_command_a(&self) -> f64 {
        self.drive_output().0
    }

    /// The torque demand a quick stop or fault reaction is ramping (per mille), if one is.
    pub fn ramp_permille(&self) -> Option<f64> {
        self.ramp_pm
    }

    /// The drive's consumer heartbeat has timed out and no heartbeat of the master came since.
    pub fn master_lost(&self) -> bool {
        self.consumer.timed_out()
    }

    /// Where the consumer heartbeat (0x1016:1) stands, in node-clock ns.
    pub fn consumer(&self) -> ConsumerState {
        self.consumer.state()
    }

    /// When the drive entered its present 402 state, on the node's clock (ns): the exact time of the step or
    /// deadline that caused it, even when the runner processed it late.
    pub fn state_since_ns(&self) -> u64 {
        self.state_since_ns
    }

    /// Torque actual 0x6077 (per mille of rated torque), as the drive reports it.
    pub fn torque_actual_permille(&self) -> i16 {
        self.od.get(index::TORQUE_ACTUAL, 0) as u16 as i16
    }

    /// The node's clock: the latest time passed to `handle` / `poll`.
    pub fn now_ns(&self) -> u64 {
        self.now_ns
    }

    /// (current A, whether a limit clamped it).
    fn drive_output(&self) -> (f64, bool) {
        let mode = self.od.get(index::MODES_OF_OPERATION_DISPLAY, 0) as u8 as i8;
        let demand_pm = match self.drive.state() {
            _ if mode != MODE_CST || self.drive_down || self.sto => 0.0,
            PowerState::OperationEnabled => {
                f64::from(self.od.get(index::TARGET_TORQUE, 0) as u16 as i16)
            }
            PowerState::QuickStopActive | PowerState::FaultReactionActive => {
                self.ramp_pm.unwrap_or(0.0)
            }
            _ => 0.0,
        };
        let max_t = f64::from(self.od.get(index::MAX_TORQUE, 0) as u16);
        let torque_pm = demand_pm.clamp(-max_t, max_t);
        let current = torque_pm * self.rated_torque_nm / 1000.0 / self.k_m;
        let max_i = (f64::from(self.od.get(index::MAX_CURRENT, 0) as u16) * self.rated_current_a
            / 1000.0)
            .min(self.current_limit_a);
        let i = current.clamp(-max_i, max_i);
        (i, torque_pm != demand_pm || i != current)
    }

    /// Simulated time (ns) the fault schedule runs on: SYNC periods in lockstep, elapsed time in free-run.
    pub fn sim_time_ns(&self) -> u64 {
        match self.timing {
            Timing::Lockstep => self.stats.syncs * self.period_ns,
            Timing::FreeRun => self.now_ns - self.start_ns.unwrap_or(self.now_ns),
        }
    }

    /// The next thing to put on the bus.
    pub fn pop(&mut self) -> Option<SimOutput> {
        self.outbox.pop()
    }

    /// A frame arrived at `now_ns`. What came due before it (plant steps on the node's clock, a consumer
    /// heartbeat timeout) is processed first.
    pub fn handle(&mut self, frame: &CanFrame, now_ns: u64) {
        self.advance_to(now_ns);
        let online = self.drive_online();
        if online && self.is_master_heartbeat(frame) {
            self.on_master_heartbeat();
        }
        match classify(frame, self.node) {
            CobKind::Nmt if online => self.on_nmt(frame),
            // A SYNC carries no data or a 1-byte counter; anything longer on 0x080 is not one.
            CobKind::Sync if is_sync(frame) => self.on_sync(),
            CobKind::Rpdo1 if online && self.nmt == NmtState::Operational => self.on_rpdo(frame),
            CobKind::SdoRequest
                if online
                    && matches!(self.nmt, NmtState::PreOperational | NmtState::Operational) =>
            {
                self.on_sdo(frame)
            }
            _ => {}
        }
        self.service();
    }

    /// Time passes without a frame: plant steps on the node's clock (free-run, or a lost master in
    /// lockstep), the consumer heartbeat, heartbeats, delayed frames, scheduled faults. A runner calls it at
    /// least once a period whether or not frames arrive.
    pub fn poll(&mut self, now_ns: u64) {
        self.advance_to(now_ns);
        self.service();
    }

    fn clock(&mut self, now_ns: u64) {
        if self.start_ns.is_none() {
            self.start_ns = Some(now_ns);
            self.next_step_ns = now_ns;
        }
        self.now_ns = now_ns.max(self.now_ns);
        self.event_ns = self.now_ns;
    }

    fn plant_on_node_clock(&self) -> bool {
        self.timing == Timing::FreeRun || self.unsynced
    }

    /// Runs the node's own clock up to `now_ns`: plant steps on its grid (when the plant is on it) and the
    /// consumer heartbeat's deadline, in time order.
    fn advance_to(&mut self, now_ns: u64) {
        self.clock(now_ns);
        let now = self.now_ns;
        if self.plant_on_node_clock() && now.saturating_sub(self.next_step_ns) > MAX_CATCH_UP_NS {
            self.next_step_ns = now;
        }
        loop {
            let step = Some(self.next_step_ns).filter(|&t| self.plant_on_node_clock() && t <= now);
            let deadline = self.consumer.deadline_ns().filter(|&t| t <= now);
            match (step, deadline) {
                (s, Some(d)) if s.is_none_or(|s| d <= s) => self.on_consumer_timeout(d),
                (Some(s), _) => {
                    if self.timing == Timing::Lockstep {
                        self.stats.unsynced_steps += 1;
                    }
                    self.event_ns = s;
                    self.step_plant();
                    self.next_step_ns = s + self.period_ns;
                }
                _ => break,
            }
        }
        self.event_ns = now;
    }

    fn drive_online(&self) -> bool {
        !self.drive_down && !self.bus_off
    }

    fn push(&mut self, out: SimOutput) {
        if self.outbox.push(out).is_err() {
            self.stats.outbox_overflow += 1;
        }
    }

    /// A frame of the drive: not sent while the drive is off the bus.
    fn push_frame(&mut self, f: CanFrame) {
        if self.drive_online() {
            self.push(SimOutput::Frame(f));
        } else {
            self.stats.drive_frames_suppressed += 1;
        }
    }

    fn on_sync(&mut self) {
        self.stats.syncs += 1;
        self.last_sync_ns = Some(self.now_ns);
        self.service_faults();
        if self.timing == Timing::Lockstep {
            if self.unsynced {
                // The master's clock is back; the plant has been stepped up to now already.
                self.unsynced = false;
            } else {
                self.step_plant();
            }
        }
        // What arrived in the last period acts from this SYNC on: the plant just ran the period on the
        // command before it, as a drive with a synchronous RPDO does.
        if let Some(r) = self.pending_rpdo.take() {
            self.actuate(r);
        }
        self.release_delayed();
        let sample = self.sea.sample();
        self.emit_sensor(sample);
        if self.drive_zero_pending {
            self.drive_zero_pending = false;
            self.drive_encoder_zero = sample.encoder_counts;
        }
        self.refresh_actuals(sample.encoder_counts.wrapping_sub(self.drive_encoder_zero));
        let t = self.sim_time_ns();
        if self.faults.tpdo_stop.is_some_and(|w| w.contains(t)) {
            self.stats.tpdo_suppressed += 1;
            return;
        }
        if self.nmt == NmtState::Operational && self.tpdo_due() {
            let tpdo = Tpdo1 {
                statusword: self.od.get(index::STATUSWORD, 0) as u16,
                torque_actual: self.od.get(index::TORQUE_ACTUAL, 0) as u16 as i16,
                position_actual: self.od.get(index::POSITION_ACTUAL, 0) as i32,
            };
            self.push_frame(tpdo.encode(self.node));
        }
    }

    fn tpdo_due(&self) -> bool {
        if !self.od.pdo_enabled(index::TPDO1_COMM, index::TPDO1_MAP) {
            return false;
        }
        // Types 1..=240: every n-th SYNC. Acyclic (0) and event-driven (254, 255) are sent every SYNC.
        match self.od.get(index::TPDO1_COMM, 2) as u64 {
            n @ 1..=240 => self.stats.syncs.is_multiple_of(n),
            _ => true,
        }
    }

    fn step_plant(&mut self) {
        self.advance_ramp();
        let (cmd, limited) = self.drive_output();
        self.internal_limit = limited;
        self.applied_pm = cmd * self.k_m / self.rated_torque_nm * 1000.0;
        self.sea.step(cmd, self.period_s);
        // The drive measures its current continuously: torque and current actual follow every step, also
        // the steps no SYNC clocked (read by SDO then).
        self.refresh_current_actuals();
        if self.drive.state() == PowerState::FaultReactionActive && self.ramp_pm.is_none() {
            // "Disable drive function": torque is off after this period.
            self.drive.fault_reaction_done();
        }
        self.stats.plant_steps += 1;
        self.refresh_status();
    }

    /// One period of a quick-stop or fault-reaction ramp at the torque slope 0x6087; at zero torque the
    /// state machine moves on (quick stop options 1 and 2: switch on disabled; 5 and 6: stay; fault reaction:
    /// fault).
    fn advance_ramp(&mut self) {
        let Some(r) = self.ramp_pm else {
            return;
        };
        let d = f64::from(self.od.get(index::TORQUE_SLOPE, 0)) * self.period_s;
        let r = if r > 0.0 {
            (r - d).max(0.0)
        } else {
            (r + d).min(0.0)
        };
        self.ramp_pm = Some(r);
        if r == 0.0 {
            match self.drive.state() {
                PowerState::QuickStopActive
                    if matches!(
                        self.od.get(index::QUICK_STOP_OPTION, 0) as u16 as i16,
                        1 | 2
                    ) =>
                {
                    self.drive.quick_stop_done()
                }
                PowerState::FaultReactionActive => self.drive.fault_reaction_done(),
                _ => {}
            }
        }
    }

    fn refresh_status(&mut self) {
        while self.drive.state() != self.last_state {
            let (from, to) = (self.last_state, self.drive.state());
            self.last_state = to;
            self.entered(from, to);
        }
        let word = self.drive.statusword(self.internal_limit);
        self.od.set(index::STATUSWORD, 0, u32::from(word));
    }

    /// The 402 state changed: a quick stop or a fault reaction takes over the torque applied so far as the
    /// start of its ramp, or (option 0) switches torque off at once.
    fn entered(&mut self, from: PowerState, to: PowerState) {
        self.state_since_ns = self.event_ns;
        let carried = match from {
            PowerState::OperationEnabled => self.applied_pm,
            PowerState::QuickStopActive | PowerState::FaultReactionActive => {
                self.ramp_pm.unwrap_or(0.0)
            }
            _ => 0.0,
        };
        self.ramp_pm = match to {
            PowerState::QuickStopActive => {
                if self.od.get(index::QUICK_STOP_OPTION, 0) == 0 {
                    self.drive.quick_stop_done();
                    None
                } else {
                    Some(carried)
                }
            }
            PowerState::FaultReactionActive => {
                (self.od.get(index::FAULT_REACTION_OPTION, 0) != 0).then_some(carried)
            }
            _ => None,
        };
    }

    /// After a SYNC's sample (torque and current actual are fresh from the last plant step).
    fn refresh_actuals(&mut self, encoder_counts: i32) {
        self.od
            .set(index::POSITION_ACTUAL, 0, encoder_counts as u32);
        self.refresh_status();
    }

    fn refresh_current_actuals(&mut self) {
        let current_a = self.sea.state().current_a;
        let torque_pm = torque_to_per_mille(current_a * self.k_m, self.rated_torque_nm);
        let rated_current_a = self.rated_torque_nm / self.k_m;
        let current_pm = torque_to_per_mille(current_a, rated_current_a);
        self.od
            .set(index::TORQUE_ACTUAL, 0, u32::from(torque_pm as u16));
        self.od
            .set(index::CURRENT_ACTUAL, 0, u32::from(current_pm as u16));
    }

    /// The sensor board's frame for this SYNC, shaped by the sensor faults.
    fn emit_sensor(&mut self, mut s: SensorSample) {
        let t = self.sim_time_ns();
        if self.sensor_down {
            self.stats.sensor_dropped += 1;
            return;
        }
        if self.sensor_zero_pending {
            // The board counts the encoder from where the motor stands at its power-up.
            self.sensor_zero_pending = false;
            self.sensor_encoder_zero = s.encoder_counts;
        }
        s.encoder_counts = s.encoder_counts.wrapping_sub(self.sensor_encoder_zero);
        if let Some(f) = self.faults.freeze_sensor {
            if f.window.contains(t) {
                let held = *self.frozen.get_or_insert(s);
                match f.channel {
                    SensorChannel::Encoder => s.encoder_counts = held.encoder_counts,
                    SensorChannel::Spring => s.spring_adc = held.spring_adc,
                    SensorChannel::Joint => s.joint_adc = held.joint_adc,
                }
            } else {
                self.frozen = None;
            }
        }
        if let Some(n) = self.faults.noise_burst
            && n.window.contains(t)
        {
            let d = self.noise.offset(n.amplitude);
            let adc = |v: u16| (i64::from(v) + d).clamp(0, i64::from(ADC_MAX)) as u16;
            match n.channel {
                SensorChannel::Encoder => {
                    s.encoder_counts = s.encoder_counts.wrapping_add(d as i32);
                }
                SensorChannel::Spring => s.spring_adc = adc(s.spring_adc),
                SensorChannel::Joint => s.joint_adc = adc(s.joint_adc),
            }
        }
        let raw = RawSample {
            encoder_counts: s.encoder_counts,
            spring_adc: s.spring_adc,
            joint_adc: s.joint_adc,
            counter: self.sensor_counter,
        };
        let modulus = self.layout.counter_modulus();
        self.sensor_counter = ((u16::from(self.sensor_counter) + 1) % modulus) as u8;
        self.sensor_seq += 1;
        let frame = self.layout.encode(self.sensor_frame_id, &raw);
        if let Some(d) = self.faults.drop_sensor
            && d.window.contains(t)
            && self.sensor_seq.is_multiple_of(u64::from(d.every))
        {
            self.stats.sensor_dropped += 1;
            return;
        }
        if let Some(d) = self.faults.delay_sensor
            && d.window.contains(t)
        {
            if self.delayed.push((t + d.delay_ns, frame)).is_err() {
                self.stats.sensor_dropped += 1;
            }
            self.stats.sensor_delayed += 1;
            return;
        }
        self.stats.sensor_frames += 1;
        self.push(SimOutput::Frame(frame));
    }

    fn release_delayed(&mut self) {
        let t = self.sim_time_ns();
        while let Some(&(due, frame)) = self.delayed.peek() {
            if due > t {
                break;
            }
            self.delayed.pop();
            self.stats.sensor_frames += 1;
            self.push(SimOutput::Frame(frame));
        }
    }

    fn service(&mut self) {
        self.service_faults();
        self.release_delayed();
        self.heartbeat();
    }
}
