//! 1 kHz path (cyclic part). The CANopen master for one CiA 402 drive, sans-IO. Start-up: NMT pre-operational → device type check →
//! heartbeat producer time → PDO communication and mapping (configured or verified) → mode of operation 10
//! (checked via 0x6061) → rated torque 0x6076 → NMT start. Then, cyclically, one RPDO1 per `poll` carrying
//! the controlword (the 402 enable / disable / quick-stop / fault-reset sequencing) and the target torque,
//! while `handle` digests TPDO1, heartbeat, EMCY, SDO responses and bus errors.
//!
//! Architecture invariant: reads no clock and owns no socket; `poll` and `handle` allocate nothing. On any
//! fault the torque sent is zero and the drive is asked to disable.

mod config;
mod startup;

use super::emcy::Emcy;
use super::heartbeat::HeartbeatConsumer;
use super::nmt::{NmtCommand, NmtState, NmtTarget, decode_heartbeat, encode_heartbeat, encode_nmt};
use super::pdo::{Rpdo1, Tpdo1};
use super::sdo::ObjAddr;
use super::sdo_client::{SdoClient, SdoDone, SdoError};
use super::{CobKind, classify};
use crate::io::actuator::DriveIdentity;
use crate::io::can::{BusEvent, CanErrorKind, CanFrame, Outbox};
use crate::io::cia402::sequencer::{Sequencer, StatusEvent, gated_torque_per_mille};
use crate::io::cia402::{Cia402State, per_mille_to_torque};
use sead_od::index;

pub use config::{
    DriveConfig, DriveConfigError, FAULT_REACTION_OPTION, OnMasterLoss, PdoSetup,
    QUICK_STOP_OPTION, Supervision,
};
use startup::{COB_ID_MASK, PROFILE_402, STEPS, Step, addr, startup_steps};

/// Why the master stopped trusting the drive. The first cause is latched until a fault reset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DriveFault {
    #[error("start-up SDO failed: {0}")]
    Sdo(SdoError),
    #[error("object {index:#06x}:{sub} is {got:#x}, expected {expected:#x}", index = .addr.index, sub = .addr.sub)]
    Mismatch {
        addr: ObjAddr,
        expected: u32,
        got: u32,
    },
    #[error("device type {0:#010x} is not a CiA 402 drive")]
    NotCia402(u32),
    #[error("motor rated torque 0x6076 is zero")]
    NoRatedTorque,
    #[error(
        "motor rated torque 0x6076 is {got_mnm} mNm, the configuration says {expected_mnm} mNm"
    )]
    RatedTorqueMismatch { got_mnm: u32, expected_mnm: u32 },
    #[error("drive heartbeat lost")]
    HeartbeatLost,
    #[error("drive left NMT operational (now {0:?})")]
    NmtChanged(NmtState),
    #[error("drive reports a fault (statusword {0:#06x})")]
    Drive(u16),
    #[error("drive emergency {:#06x}", .0.code)]
    Emcy(Emcy),
    #[error("enable sequence stuck in {0:?}")]
    EnableTimeout(Cia402State),
    #[error("CAN bus error: {0:?}")]
    Bus(CanErrorKind),
    /// A boot-up message: the drive rebooted (power, NMT reset) and lost its configuration.
    #[error("drive rebooted (boot-up message)")]
    Rebooted,
    /// The drive left operation enabled on its own (its quick-stop input, STO, a panel) while asked to be
    /// there.
    #[error("drive left operation enabled by itself (statusword {0:#06x})")]
    LeftOperationEnabled(u16),
    #[error("undefined statusword {0:#06x}")]
    UndefinedStatusword(u16),
    /// No TPDO1 for the configured number of cycles while the drive runs.
    #[error("no TPDO1 for {0} cycles")]
    TpdoMissing(u32),
}

/// Where the master is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MasterPhase {
    Starting,
    Running,
    Failed,
}

/// A snapshot for the control loop and telemetry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveStatus {
    pub phase: MasterPhase,
    pub state: Option<Cia402State>,
    pub statusword: u16,
    pub nmt: Option<NmtState>,
    pub heartbeat_alive: bool,
    pub last_emcy: Option<Emcy>,
    pub torque_actual_nm: f64,
    pub position_actual_counts: i32,
    /// Receive time of the last TPDO1 and how many have come.
    pub last_tpdo_ns: Option<u64>,
    pub tpdo_count: u64,
    pub rated_torque_nm: Option<f64>,
    pub fault: Option<DriveFault>,
    /// The drive is in operation enabled, asked to be, and nothing is latched: torque commands pass.
    pub torque_enabled: bool,
    /// Error-passive / warning / other non-fatal bus error events seen.
    pub bus_warnings: u64,
    /// 0x1018 vendor id and product code, once start-up has read them.
    pub identity: Option<DriveIdentity>,
    /// The master's own heartbeat is being produced.
    pub master_heartbeat: bool,
    /// Where a clean stop's release of the drive's supervision (0x1016:1 = 0) is.
    pub release: Release,
}

/// A clean stop's release of the drive's supervision of the master: once the drive is off, 0x1016:1 = 0,
/// then the master's heartbeat stops, so a clean stop trips nothing on the drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Release {
    /// Not asked.
    No,
    /// Waiting for the drive to be off, then for the SDO.
    Pending,
    /// Done: `written` when the drive confirmed 0x1016:1 = 0 (else its reaction will run, at zero torque).
    Done { written: bool },
}

fn le_u32(data: &[u8]) -> u32 {
    let mut b = [0u8; 4];
    let n = data.len().min(4);
    b[..n].copy_from_slice(&data[..n]);
    u32::from_le_bytes(b)
}

pub struct DriveMaster {
    cfg: DriveConfig,
    steps: [Step; STEPS],
    phase: MasterPhase,
    step: usize,
    sdo: SdoClient,
    hb: HeartbeatConsumer,
    seen_operational: bool,
    running_since_ns: u64,
    hb_alive_cached: bool,
    /// The CiA 402 power sequencing (statusword → state, controlword, torque gate).
    seq: Sequencer,
    tpdo: Tpdo1,
    last_tpdo_ns: Option<u64>,
    tpdo_count: u64,
    last_emcy: Option<Emcy>,
    rated_torque_nm: Option<f64>,
    fault: Option<DriveFault>,
    bus_warnings: u64,
    target_torque_nm: f64,
    identity: DriveIdentity,
    identity_read: bool,
    /// When the master's next heartbeat is due (grid time); `None` before the first poll.
    next_master_hb_ns: Option<u64>,
    release: Release,
    /// TPDO1 count at the previous poll, and polls in a row without a new one (while running).
    tpdo_count_at_poll: u64,
    polls_without_tpdo: u32,
    /// After a reboot or an NMT change mid-run: SDO writes still to do that take the torque off a drive
    /// that no longer listens to PDOs (target torque 0, then controlword 0 = disable voltage).
    safe_off_left: u8,
}

/// Drive-off writes by SDO after a reboot or an NMT change is seen mid-run.
const SAFE_OFF_WRITES: [(u16, u32); 2] = [(index::TARGET_TORQUE, 0), (index::CONTROLWORD, 0)];

impl DriveMaster {
    pub fn new(cfg: DriveConfig) -> Self {
        Self {
            steps: startup_steps(&cfg),
            phase: MasterPhase::Starting,
            step: 0,
            sdo: SdoClient::new(cfg.node, cfg.sdo_timeout_ns),
            hb: HeartbeatConsumer::new(cfg.heartbeat_timeout_ns),
            seen_operational: false,
            running_since_ns: 0,
            hb_alive_cached: true,
            seq: Sequencer::new(cfg.transition_timeout_ns, cfg.enable_on_start),
            tpdo: Tpdo1::default(),
            last_tpdo_ns: None,
            tpdo_count: 0,
            last_emcy: None,
            rated_torque_nm: None,
            fault: None,
            bus_warnings: 0,
            target_torque_nm: 0.0,
            identity: DriveIdentity::default(),
            identity_read: false,
            next_master_hb_ns: None,
            release: Release::No,
            tpdo_count_at_poll: 0,
            polls_without_tpdo: 0,
            safe_off_left: 0,
            cfg,
        }
    }

    /// Clean stop: once the drive is off, write 0x1016:1 = 0 (the drive stops watching the master), then
    /// stop the master's heartbeat. Without supervision there is nothing to release.
    pub fn request_release(&mut self) {
        self.seq.request_disable();
        if self.release == Release::No {
            self.release = if self.cfg.supervision.is_some() {
                Release::Pending
            } else {
                Release::Done { written: true }
            };
        }
    }

    /// Restart the start-up from its first step (a lifecycle fault, or a failed start-up, is reset).
    fn restart_startup(&mut self) {
        self.seq.force_off();
        self.phase = MasterPhase::Starting;
        self.step = 0;
        self.fault = None;
        self.safe_off_left = 0;
        self.identity_read = false;
        self.polls_without_tpdo = 0;
        // Silence is not a fault again until the restarted sequence sets the producer time.
        self.hb = HeartbeatConsumer::new(self.cfg.heartbeat_timeout_ns);
    }

    pub fn config(&self) -> &DriveConfig {
        &self.cfg
    }

    /// The SDO client, free for the caller's own transfers once the master is running.
    pub fn sdo_mut(&mut self) -> Option<&mut SdoClient> {
        (self.phase == MasterPhase::Running).then_some(&mut self.sdo)
    }

    /// The motor torque to command (Nm); non-finite values command zero. Sent only while torque-enabled.
    pub fn set_target_torque_nm(&mut self, torque_nm: f64) {
        self.target_torque_nm = if torque_nm.is_finite() {
            torque_nm
        } else {
            0.0
        };
    }

    pub fn request_enable(&mut self) {
        self.seq.request_enable();
    }

    pub fn request_disable(&mut self) {
        self.seq.request_disable();
    }

    pub fn quick_stop(&mut self) {
        self.seq.quick_stop();
    }

    /// Clears the latched fault (it re-latches if its cause persists) and resets a faulted drive with a
    /// rising edge of controlword bit 7. After a failed start-up, starts over. Does not re-enable.
    pub fn request_fault_reset(&mut self) {
        if self.phase == MasterPhase::Failed || self.needs_restart() {
            self.restart_startup();
            return;
        }
        // Drive-side faults stay latched until the drive has left the fault state.
        if !self.seq.request_fault_reset() || !self.is_drive_side_fault() {
            self.fault = None;
        }
    }

    /// A latched fault after which the drive's configuration cannot be trusted (it may have rebooted or
    /// lost its communication state): a reset re-runs the whole start-up.
    fn needs_restart(&self) -> bool {
        self.cfg.supervision.is_some()
            && matches!(
                self.fault,
                Some(
                    DriveFault::HeartbeatLost
                        | DriveFault::NmtChanged(_)
                        | DriveFault::Rebooted
                        | DriveFault::Bus(_)
                        | DriveFault::TpdoMissing(_)
                )
            )
    }

    fn is_drive_side_fault(&self) -> bool {
        matches!(self.fault, Some(DriveFault::Drive(_) | DriveFault::Emcy(_)))
    }

    /// The drive has left the fault state after a reset request.
    fn finish_reset(&mut self) {
        if self.is_drive_side_fault() {
            self.fault = None;
        }
    }

    pub fn status(&self) -> DriveStatus {
        let rated = self.rated_torque_nm;
        DriveStatus {
            phase: self.phase,
            state: self.seq.state(),
            statusword: self.seq.statusword(),
            nmt: self.hb.state(),
            heartbeat_alive: self.hb_alive_cached,
            last_emcy: self.last_emcy,
            torque_actual_nm: rated
                .map_or(0.0, |r| per_mille_to_torque(self.tpdo.torque_actual, r)),
            position_actual_counts: self.tpdo.position_actual,
            last_tpdo_ns: self.last_tpdo_ns,
            tpdo_count: self.tpdo_count,
            rated_torque_nm: rated,
            fault: self.fault,
            torque_enabled: self.torque_enabled(),
            bus_warnings: self.bus_warnings,
            identity: self.identity_read.then_some(self.identity),
            master_heartbeat: self.cfg.supervision.is_some()
                && !matches!(self.release, Release::Done { .. }),
            release: self.release,
        }
    }

    fn torque_enabled(&self) -> bool {
        self.phase == MasterPhase::Running && self.fault.is_none() && self.seq.operation_enabled()
    }

    fn latch(&mut self, fault: DriveFault) {
        if self.fault.is_none() {
            self.fault = Some(fault);
        }
        self.seq.force_off();
    }

    fn fail_startup(&mut self, fault: DriveFault) {
        self.latch(fault);
        self.phase = MasterPhase::Failed;
    }

    /// A received frame or bus error.
    pub fn handle(&mut self, event: &BusEvent, now_ns: u64) {
        match event {
            BusEvent::Frame(f) => self.handle_frame(f, now_ns),
            BusEvent::Error(CanErrorKind::BusOff) => {
                self.latch(DriveFault::Bus(CanErrorKind::BusOff))
            }
            BusEvent::Error(_) => self.bus_warnings += 1,
        }
    }

    fn handle_frame(&mut self, f: &CanFrame, now_ns: u64) {
        match classify(f, self.cfg.node) {
            CobKind::SdoResponse => self.sdo.handle(f.data(), now_ns),
            CobKind::Tpdo1 => {
                if let Ok(t) = Tpdo1::decode(f) {
                    self.on_tpdo(t, now_ns);
                }
            }
            CobKind::Heartbeat => {
                if let Ok(s) = decode_heartbeat(f) {
                    self.on_heartbeat(s, now_ns);
                }
            }
            CobKind::Emcy => {
                if let Ok(e) = Emcy::decode(f) {
                    self.last_emcy = Some(e);
                    if !e.is_reset() && !self.seq.reset_pending() {
                        self.latch(DriveFault::Emcy(e));
                    }
                }
            }
            _ => {}
        }
    }

    fn on_tpdo(&mut self, t: Tpdo1, now_ns: u64) {
        self.tpdo = t;
        self.last_tpdo_ns = Some(now_ns);
        self.tpdo_count += 1;
        let was_enabled = self.seq.operation_enabled();
        match self.seq.on_statusword(t.statusword) {
            Some(StatusEvent::Faulted { statusword }) => self.latch(DriveFault::Drive(statusword)),
            Some(StatusEvent::ResetDone) => self.finish_reset(),
            None => {}
        }
        if self.phase != MasterPhase::Running || self.cfg.supervision.is_none() {
            return;
        }
        match Cia402State::from_statusword(t.statusword) {
            None => self.latch(DriveFault::UndefinedStatusword(t.statusword)),
            // Asked to be enabled and there, now elsewhere but not faulted: the drive did it (quick-stop
            // input, STO, panel). The master does not walk it back up; an explicit enable does.
            Some(s) if was_enabled && s != Cia402State::OperationEnabled && !s.is_fault() => {
                self.latch(DriveFault::LeftOperationEnabled(t.statusword))
            }
            _ => {}
        }
    }

    fn on_heartbeat(&mut self, s: NmtState, now_ns: u64) {
        self.hb.on_heartbeat(s, now_ns);
        if self.phase != MasterPhase::Running {
            return;
        }
        // A heartbeat sent just before NMT start may still say pre-operational: tolerated until the first
        // operational one or for one heartbeat timeout. A boot-up is always a reboot.
        let grace_over =
            now_ns.saturating_sub(self.running_since_ns) > self.cfg.heartbeat_timeout_ns;
        if s == NmtState::Operational {
            self.seen_operational = true;
        } else if self.seen_operational || grace_over || s == NmtState::BootUp {
            if s == NmtState::BootUp {
                // Whatever was latched before (its feedback or heartbeat stopped while it was down), the
                // boot-up says more: its configuration is gone.
                self.fault = Some(DriveFault::Rebooted);
                self.seq.force_off();
            } else {
                self.latch(DriveFault::NmtChanged(s));
            }
            if self.cfg.supervision.is_some() {
                // The drive no longer takes PDOs: take its torque off by SDO, and configure it again on reset.
                self.phase = MasterPhase::Failed;
                self.safe_off_left = SAFE_OFF_WRITES.len() as u8;
            }
        }
    }

    /// Produces the frames to send now: start-up traffic, then one RPDO1 per call.
    pub fn poll<const N: usize>(&mut self, now_ns: u64, out: &mut Outbox<N>) {
        self.master_heartbeat(now_ns, out);
        self.sdo.poll(now_ns, out);
        if self.phase == MasterPhase::Failed {
            self.safe_off(now_ns, out);
        }
        if self.phase == MasterPhase::Starting {
            if let Some(r) = self.sdo.take_result() {
                self.on_step_result(r, now_ns);
            }
            if self.phase == MasterPhase::Starting && !self.sdo.is_busy() {
                self.run_step(now_ns, out);
            }
            self.sdo.poll(now_ns, out);
        }
        self.hb_alive_cached = self.hb.is_alive(now_ns);
        if !self.hb_alive_cached {
            self.latch(DriveFault::HeartbeatLost);
        }
        if self.phase == MasterPhase::Running {
            self.check_tpdo();
            self.cyclic(now_ns, out);
            self.step_release(now_ns, out);
        }
    }

    /// The master's heartbeat, on the time passed to `poll`: due every period from the first poll on, one
    /// frame at most per poll (a late poll does not send a burst), none after a release.
    fn master_heartbeat<const N: usize>(&mut self, now_ns: u64, out: &mut Outbox<N>) {
        let Some(sup) = self.cfg.supervision else {
            return;
        };
        if matches!(self.release, Release::Done { .. }) {
            return;
        }
        let due = self.next_master_hb_ns.unwrap_or(now_ns);
        if now_ns >= due {
            out.push(encode_heartbeat(sup.master_node, NmtState::Operational));
            let period = sup.heartbeat_period_ns;
            // Stay on the period's grid; skip what a stall missed.
            let mut next = due + period;
            if next <= now_ns {
                next = now_ns + period;
            }
            self.next_master_hb_ns = Some(next);
        }
    }

    fn safe_off<const N: usize>(&mut self, now_ns: u64, out: &mut Outbox<N>) {
        // Best effort: a drive that does not answer is not reached any other way either.
        let _ = self.sdo.take_result();
        if self.safe_off_left == 0 || self.sdo.is_busy() {
            return;
        }
        let (index, value) =
            SAFE_OFF_WRITES[SAFE_OFF_WRITES.len() - usize::from(self.safe_off_left)];
        self.safe_off_left -= 1;
        let _ = self.download(addr(index, 0), value, 2, now_ns);
        self.sdo.poll(now_ns, out);
    }

    fn check_tpdo(&mut self) {
        if self.tpdo_count != self.tpdo_count_at_poll {
            self.tpdo_count_at_poll = self.tpdo_count;
            self.polls_without_tpdo = 0;
            return;
        }
        self.polls_without_tpdo = self.polls_without_tpdo.saturating_add(1);
        let limit = self.cfg.tpdo_missing_cycles;
        if limit > 0 && self.polls_without_tpdo >= limit {
            self.latch(DriveFault::TpdoMissing(limit));
        }
    }

    fn step_release<const N: usize>(&mut self, now_ns: u64, out: &mut Outbox<N>) {
        if self.release != Release::Pending {
            return;
        }
        if self.sdo.is_busy() {
            if let Some(r) = self.sdo.take_result() {
                self.release = Release::Done {
                    written: matches!(r, Ok(SdoDone::Downloaded { .. })),
                };
            }
            return;
        }
        if let Some(r) = self.sdo.take_result() {
            self.release = Release::Done {
                written: matches!(r, Ok(SdoDone::Downloaded { .. })),
            };
            return;
        }
        let off = !matches!(
            self.seq.state(),
            Some(Cia402State::OperationEnabled | Cia402State::QuickStopActive)
        );
        if off {
            if self
                .download(addr(index::CONSUMER_HEARTBEAT, 1), 0, 4, now_ns)
                .is_err()
            {
                self.release = Release::Done { written: false };
            }
            self.sdo.poll(now_ns, out);
        }
    }

    fn run_step<const N: usize>(&mut self, now_ns: u64, out: &mut Outbox<N>) {
        while self.step < STEPS {
            let verify = self.cfg.pdo_setup == PdoSetup::Verify;
            let started = match self.steps[self.step] {
                Step::Nmt(cmd) => {
                    out.push(encode_nmt(cmd, NmtTarget::Node(self.cfg.node)));
                    if cmd == NmtCommand::Start {
                        self.phase = MasterPhase::Running;
                        self.tpdo_count_at_poll = self.tpdo_count;
                        self.polls_without_tpdo = 0;
                        self.running_since_ns = now_ns;
                        self.seen_operational = false;
                        self.seq.restart_timing();
                    }
                    self.step += 1;
                    // One NMT command per poll, so that the node sees it before the next request.
                    return;
                }
                Step::Write { addr, value, len } => self.download(addr, value, len, now_ns),
                Step::PdoWrite {
                    intermediate: true, ..
                } if verify => {
                    self.step += 1;
                    continue;
                }
                Step::PdoWrite { addr, .. } if verify => self.sdo.start_upload(addr, now_ns),
                Step::PdoWrite {
                    addr, value, len, ..
                } => self.download(addr, value, len, now_ns),
                Step::Expect { addr, .. } => self.sdo.start_upload(addr, now_ns),
                Step::DeviceType => self.sdo.start_upload(addr(0x1000, 0), now_ns),
                Step::Identity(sub) => self.sdo.start_upload(addr(index::IDENTITY, sub), now_ns),
                Step::Skip => {
                    self.step += 1;
                    continue;
                }
                Step::RatedTorque => self.sdo.start_upload(addr(index::RATED_TORQUE, 0), now_ns),
            };
            if let Err(e) = started {
                self.fail_startup(DriveFault::Sdo(e));
            }
            return;
        }
    }

    fn download(&mut self, a: ObjAddr, value: u32, len: u8, now_ns: u64) -> Result<(), SdoError> {
        let bytes = value.to_le_bytes();
        self.sdo
            .start_download(a, &bytes[..usize::from(len.clamp(1, 4))], now_ns)
    }

    fn on_step_result(&mut self, r: Result<SdoDone, SdoError>, now_ns: u64) {
        let done = match r {
            Ok(d) => d,
            Err(e) => return self.fail_startup(DriveFault::Sdo(e)),
        };
        let got = le_u32(self.sdo.data());
        let check = |addr, expected: u32, mask: u32| {
            if got & mask == expected & mask {
                Ok(())
            } else {
                Err(DriveFault::Mismatch {
                    addr,
                    expected,
                    got,
                })
            }
        };
        let outcome = match (self.steps[self.step], done) {
            (Step::Write { addr, .. }, SdoDone::Downloaded { .. }) => {
                if addr.index == 0x1017 {
                    // The producer time is set: from now on silence is a fault.
                    self.hb.arm(now_ns);
                }
                Ok(())
            }
            (Step::PdoWrite { .. }, SdoDone::Downloaded { .. }) => Ok(()),
            (Step::PdoWrite { addr, value, .. }, SdoDone::Uploaded { .. }) => {
                let mask = if addr.sub == 1 && matches!(addr.index, 0x1400 | 0x1800) {
                    COB_ID_MASK
                } else {
                    u32::MAX
                };
                check(addr, value, mask)
            }
            (Step::Expect { addr, value, mask }, SdoDone::Uploaded { .. }) => {
                check(addr, value, mask)
            }
            (Step::DeviceType, SdoDone::Uploaded { .. }) => {
                if got & 0xFFFF == PROFILE_402 {
                    Ok(())
                } else {
                    Err(DriveFault::NotCia402(got))
                }
            }
            (Step::Identity(sub), SdoDone::Uploaded { .. }) => {
                if sub == 1 {
                    self.identity.vendor_id = got;
                } else {
                    self.identity.product_code = got;
                    self.identity_read = true;
                }
                Ok(())
            }
            (Step::RatedTorque, SdoDone::Uploaded { .. }) => {
                // 0x6076 is in mNm.
                let expected_mnm = self
                    .cfg
                    .expected_rated_torque_nm
                    .map(|nm| (nm * 1000.0).round() as u32);
                if got == 0 {
                    Err(DriveFault::NoRatedTorque)
                } else if let Some(expected_mnm) = expected_mnm.filter(|&e| e != got) {
                    Err(DriveFault::RatedTorqueMismatch {
                        got_mnm: got,
                        expected_mnm,
                    })
                } else {
                    // 0x6076 is in mNm.
                    self.rated_torque_nm = Some(f64::from(got) / 1000.0);
                    Ok(())
                }
            }
            _ => Ok(()),
        };
        match outcome {
            Ok(()) => self.step += 1,
            Err(f) => self.fail_startup(f),
        }
    }

    fn cyclic<const N: usize>(&mut self, now_ns: u64, out: &mut Outbox<N>) {
        let d = self.seq.next_controlword(now_ns);
        if d.reset_done {
            self.finish_reset();
        }
        if let Some(stuck) = d.enable_timeout {
            self.latch(DriveFault::EnableTimeout(stuck));
        }
        let target_torque = gated_torque_per_mille(
            self.torque_enabled(),
            self.target_torque_nm,
            self.rated_torque_nm,
        );
        out.push(
            Rpdo1 {
                controlword: d.controlword,
                target_torque,
            }
            .encode(self.cfg.node),
        );
    }
}
