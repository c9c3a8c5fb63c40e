//! Service side. `bus.kind = "ethercat"`: the settings → [`EthercatSetup`] (one drive per axis), the MainDevice on the
//! interface (`io::ethercat::raw`, driven by the thread that waits: this one at start-up, the loop's
//! after), the start-up to OP before the loop starts, and the `sead-ecat-recovery` thread
//! (`io::ethercat::recovery`); the one place `EthercatActuators` is built from the settings.

use std::time::Duration;

use ethercrab::{MainDevice, MainDeviceConfig, PduStorage, RetryBehaviour, Timeouts};
use nix::sys::signal::{SigSet, Signal};

use crate::io::ethercat::clock::ethercat_now;
use crate::io::ethercat::raw::{PduLink, RawSocket};
use crate::io::ethercat::recovery::Recovery;
use crate::io::ethercat::start::bring_up;
use crate::io::ethercat::{
    DriveSetup, EthercatActuators, EthercatSetup, Segment, StartError, SubDeviceSelect,
};
use crate::service::config::{EthercatSettings, Settings, SubDeviceAddress};

/// Frames in flight at once (start-up has a few; the cycle one).
const FRAMES: usize = 16;
const FRAME_DATA: usize = PduStorage::element_size(1100);
/// ethercrab's own PDU timeout and resends: start-up and shut-down (mailbox, state changes), generous
/// because the service thread is not real-time. The loop's exchange is bounded by
/// `ethercat.pdu_timeout_us` on the loop thread instead (the frame is dropped then, never resent).
const STARTUP_PDU_TIMEOUT: Duration = Duration::from_millis(50);
const STARTUP_PDU_RETRIES: usize = 3;
const STARTUP_EEPROM_TIMEOUT: Duration = Duration::from_millis(200);
/// The mailbox's (CoE SDO) waits; ethercrab's 100 ms echo default timed out a start-up on this VM.
const STARTUP_MAILBOX_TIMEOUT: Duration = Duration::from_millis(1000);

/// Why sead could not reach the drive over EtherCAT.
#[derive(Debug, thiserror::Error)]
pub enum EthercatError {
    #[error("EtherCAT interface {iface}: {error} (needs CAP_NET_RAW)")]
    Open {
        iface: String,
        error: std::io::Error,
    },
    #[error("EtherCAT PDU storage: {0}")]
    Thread(std::io::Error),
    #[error("starting the EtherCAT recovery thread: {0}")]
    Recovery(std::io::Error),
    #[error("blocking signals before the EtherCAT start-up: {0}")]
    Signals(nix::Error),
    #[error("EtherCAT start-up on {iface}: {error}")]
    Start { iface: String, error: StartError },
}

/// What the EtherCAT start-up needs from the settings: each axis' drive (`e.subdevices` has one per
/// axis, in the same order).
pub fn ethercat_setup(e: &EthercatSettings, s: &Settings) -> EthercatSetup {
    EthercatSetup {
        drives: s
            .axes
            .iter()
            .zip(&e.subdevices)
            .map(|(a, sd)| DriveSetup {
                axis: a.name.clone(),
                subdevice: match *sd {
                    SubDeviceAddress::Position(p) => SubDeviceSelect::Position(p),
                    SubDeviceAddress::Alias(a) => SubDeviceSelect::Alias(a),
                },
                expected_rated_torque_nm: a.drive.rated_torque_nm,
                torque_limit_nm: a.limits.torque_nm,
                transition_timeout_ns: a.drive.state_timeout.as_nanos() as u64,
                sensor_layout: a.sensor.layout,
                sensor_scaling: a.sensor.params,
            })
            .collect(),
        sm_watchdog: e.sm_watchdog,
        abort_connection_option: e.abort_connection_option,
        quick_stop_option: e.quick_stop_option,
        fault_reaction_option: e.fault_reaction_option,
        lost_cycles: e.lost_cycles,
        dc_sync0: e.dc_sync0.then_some(s.cycle.period),
        required_identity: s.cycle.enable_on_start.then(|| {
            let sim = crate::service::identity::simulator_identity();
            (sim.vendor_id, sim.product_code)
        }),
    }
}

/// A MainDevice on `iface` whose frames a `sead-ecat-io` thread sends and receives (`io::ethercat::raw`). The PDU storage and the MainDevice live as long as the process.
pub fn main_device(
    iface: &str,
    state_timeout: Duration,
) -> Result<(&'static MainDevice<'static>, PduLink), EthercatError> {
    let storage: &'static PduStorage<FRAMES, FRAME_DATA> = Box::leak(Box::new(PduStorage::new()));
    let (tx, rx, pdu_loop) = storage
        .try_split()
        .map_err(|()| EthercatError::Thread(std::io::Error::other("PDU storage already split")))?;
    let socket = RawSocket::open(iface).map_err(|error| EthercatError::Open {
        iface: iface.to_string(),
        error,
    })?;
    let md = Box::leak(Box::new(MainDevice::new(
        pdu_loop,
        Timeouts {
            pdu: STARTUP_PDU_TIMEOUT,
            state_transition: state_timeout,
            // ethercrab's 10 ms default timed out a scan on this shared VM (the SII busy wait).
            eeprom: STARTUP_EEPROM_TIMEOUT,
            mailbox_echo: STARTUP_MAILBOX_TIMEOUT,
            mailbox_response: STARTUP_MAILBOX_TIMEOUT,
            ..Timeouts::default()
        },
        MainDeviceConfig {
            dc_static_sync_iterations: 1000,
            retry_behaviour: RetryBehaviour::Count(STARTUP_PDU_RETRIES),
        },
    )));
    Ok((md, PduLink::new(socket, tx, rx)))
}

/// Every axis' drive over EtherCAT, in OP and configured, ready for the loop; `now` (ns, monotonic)
/// times the round trip.
pub fn ethercat_actuators(
    e: &EthercatSettings,
    settings: &Settings,
    now: fn() -> u64,
) -> Result<EthercatActuators, EthercatError> {
    // The recovery thread started here must inherit the signal mask `app::run_with` gives every thread,
    // or SIGTERM lands there and kills the process before the safe stop. Block the same signals now
    // (run_with reads them from its signalfd).
    let mut mask = SigSet::empty();
    for s in [Signal::SIGINT, Signal::SIGTERM, Signal::SIGHUP] {
        mask.add(s);
    }
    mask.thread_block().map_err(EthercatError::Signals)?;
    let (md, mut pdu) = main_device(&e.iface, e.state_timeout)?;
    let setup = ethercat_setup(e, settings);
    let start_error = |error| EthercatError::Start {
        iface: e.iface.clone(),
        error,
    };
    let (group, drives) = pdu
        .run(bring_up(md, &setup, ethercat_now), None, now)
        .ok_or(StartError::Timeout)
        .and_then(|r| r)
        .map_err(start_error)?;
    let at: Vec<String> = settings
        .axes
        .iter()
        .zip(&drives)
        .map(|(a, d)| format!("{} = SubDevice {}", a.name, d.index))
        .collect();
    tracing::info!(
        "bus: EtherCAT on {} — {} in OP, cyclic synchronous torque",
        e.iface,
        at.join(", ")
    );
    let recovery = Recovery::spawn(md, e.state_timeout, now).map_err(EthercatError::Recovery)?;
    Ok(EthercatActuators::new(
        Segment {
            md,
            pdu,
            group,
            drives,
        },
        recovery,
        now,
        e.pdu_timeout,
        e.state_timeout,
    ))
}
