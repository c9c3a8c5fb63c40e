//! Start-up, on the service side before the loop (never on the loop thread): scan the segment, find each
//! axis' drive (position or station alias; two axes on one SubDevice or an axis without one is an error
//! naming the axis), configure each over CoE in PRE-OP (0x6060 = 10 CST checked through
//! 0x6061, 0x6076 read and checked against the configuration as the CAN path does, the torque and current
//! limits 0x6072 / 0x6073 written and read back, 0x6007 / 0x605A / 0x605E), set its SyncManager watchdog (0x0400 / 0x0420), check the process
//! data against sead's mapping, then distributed clocks (SYNC0 at sead's period, `dc_sync0`) and SAFE-OP →
//! OP.

use core::time::Duration;

use ethercrab::error::Error;
use ethercrab::subdevice_group::{DcConfiguration, PreOp};
use ethercrab::{DcSync, DefaultLock, MainDevice, SubDeviceGroup};

use super::link::{DriveLink, LinkConfig};
use super::pdo::{INPUT_BYTES, OUTPUT_BYTES};
use super::{MAX_PDI, MAX_SUBDEVICES, OpGroup};
use crate::io::cia402::MODE_CST;
use crate::io::sensor::{SensorDecoder, SensorLayout, SensorParamError, SensorScaling};
use sead_od::index;

/// The group as the scan leaves it.
type PreOpGroup = SubDeviceGroup<MAX_SUBDEVICES, MAX_PDI, DefaultLock, PreOp>;

/// Which SubDevice is the drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SubDeviceSelect {
    Position(u16),
    Alias(u16),
}

/// One axis' drive on the segment.
#[derive(Clone, Debug, PartialEq)]
pub struct DriveSetup {
    /// The axis' name, for the errors.
    pub axis: String,
    pub subdevice: SubDeviceSelect,
    /// The rated torque 0x6076 must be this (in whole mNm).
    pub expected_rated_torque_nm: f64,
    /// Written to 0x6072 in per mille of 0x6076 (rounded up): the drive's own clamp.
    pub torque_limit_nm: f64,
    pub transition_timeout_ns: u64,
    pub sensor_layout: SensorLayout,
    pub sensor_scaling: SensorScaling,
}

/// Everything the EtherCAT start-up needs, validated by the configuration layer.
#[derive(Clone, Debug, PartialEq)]
pub struct EthercatSetup {
    /// One per axis, in the axes' order (at most `MAX_AXES`).
    pub drives: Vec<DriveSetup>,
    pub sm_watchdog: Duration,
    pub abort_connection_option: i16,
    pub quick_stop_option: i16,
    pub fault_reaction_option: i16,
    pub lost_cycles: u32,
    /// `enable_on_start`: the drive's identity 0x1018:1/2 (vendor, product) must be this one, the
    /// project's simulator's; `None`: not checked.
    pub required_identity: Option<(u32, u32)>,
    /// Distributed clocks: SYNC0 at this period (sead's) on every DC-capable SubDevice; `None`:
    /// SM-synchronous. Either way the segment needs a DC reference clock (the group's typestate has one).
    pub dc_sync0: Option<Duration>,
}

/// Why the drives could not be brought to OP.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// A problem of one axis' drive.
    #[error("axis {axis}: {error}")]
    Axis {
        axis: String,
        error: Box<StartError>,
    },
    #[error("SubDevice {index} is axis {other}'s drive already")]
    SameSubDevice { index: usize, other: String },
    #[error("scanning the segment: {0}")]
    Scan(Error),
    #[error("no SubDevice at position {position} (the segment has {found})")]
    NoSuchPosition { position: u16, found: usize },
    #[error("no SubDevice with station alias {alias:#06x} on the segment")]
    NoSuchAlias { alias: u16 },
    #[error("SDO {index:#06x}:{sub}: {error}")]
    Sdo { index: u16, sub: u8, error: Error },
    #[error("{index:#06x} read back {got} after writing {wrote}")]
    ReadBack { index: u16, wrote: u16, got: u16 },
    #[error("mode of operation display 0x6061 is {0}, expected 10 (cyclic synchronous torque)")]
    Mode(i8),
    #[error(
        "motor rated torque 0x6076 is {got_mnm} mNm, the configuration says {expected_mnm} mNm"
    )]
    RatedTorque { got_mnm: u32, expected_mnm: u32 },
    #[error("SyncManager watchdog register {register:#06x}: {error}")]
    Watchdog { register: u16, error: Error },
    #[error(
        "process data: the drive maps {inputs} input and {outputs} output bytes, sead's mapping needs {INPUT_BYTES} and {OUTPUT_BYTES}"
    )]
    Mapping { inputs: usize, outputs: usize },
    #[error("PRE-OP → SAFE-OP → OP: {0}")]
    Op(Error),
    #[error("distributed clocks (SYNC0 every {period:?}): {error}")]
    Dc { period: Duration, error: Error },
    #[error(
        "SYNC0 is configured but the drive offers no distributed clocks: set ethercat.dc_sync0 = false"
    )]
    NoDcSupport,
    #[error("sensor board: {0}")]
    Sensor(#[from] SensorParamError),
    #[error("start-up did not finish")]
    Timeout,
    #[error(
        "enable_on_start is only for the project's simulated drive (vendor {want_vendor:#010x}, product {want_product:#010x}); this drive is vendor {vendor:#010x}, product {product:#010x}: set [loop] enable_on_start = false and enable it with seactl"
    )]
    NotSimulator {
        vendor: u32,
        product: u32,
        want_vendor: u32,
        want_product: u32,
    },
}

fn sdo(index: u16, sub: u8) -> impl FnOnce(Error) -> StartError {
    move |error| StartError::Sdo { index, sub, error }
}

/// The ESC's watchdog divider for 100 µs ticks ((2498 + 2) · 40 ns).
const WD_DIVIDER_100US: u16 = 2498;
/// System-time frames (FRMW) between PRE-OP with the PDI and SYNC0's configuration.
const DC_SETTLE_FRAMES: usize = 100;
/// SYNC0's first pulse, after its configuration (rounded to a whole period by ethercrab).
const SYNC0_START_DELAY: Duration = Duration::from_millis(100);

/// One axis' drive as start-up leaves it: its index in the group and its cyclic link (the rated torque
/// as read).
pub struct AxisDrive {
    pub index: usize,
    pub link: DriveLink,
}

fn for_axis(axis: &str) -> impl FnOnce(StartError) -> StartError + '_ {
    move |error| StartError::Axis {
        axis: axis.to_string(),
        error: Box::new(error),
    }
}

/// Scan, configure and take every axis' drive to OP. Returns the group in OP and, per axis, its drive.
pub async fn bring_up(
    md: &MainDevice<'_>,
    setup: &EthercatSetup,
    now: impl Fn() -> u64 + Copy,
) -> Result<(OpGroup, Vec<AxisDrive>), StartError> {
    let mut group = md
        .init_single_group::<MAX_SUBDEVICES, MAX_PDI>(now)
        .await
        .map_err(StartError::Scan)?;
    let mut found: Vec<(usize, f64)> = Vec::with_capacity(setup.drives.len());
    for d in &setup.drives {
        let index = find(md, &group, d).map_err(for_axis(&d.axis))?;
        if let Some(other) = found
            .iter()
            .position(|(i, _)| *i == index)
            .map(|k| setup.drives[k].axis.clone())
        {
            return Err(for_axis(&d.axis)(StartError::SameSubDevice {
                index,
                other,
            }));
        }
        let rated_nm = configure(md, &mut group, index, d, setup)
            .await
            .map_err(for_axis(&d.axis))?;
        found.push((index, rated_nm));
    }
    if setup.dc_sync0.is_some() {
        for (d, (index, _)) in setup.drives.iter().zip(&found) {
            let drive = group.subdevice(md, *index).map_err(StartError::Scan)?;
            if !drive.dc_support().any() {
                return Err(for_axis(&d.axis)(StartError::NoDcSupport));
            }
        }
        for mut sd in group.iter_mut(md) {
            if sd.dc_support().any() {
                sd.set_dc_sync(DcSync::Sync0);
            }
        }
    }
    let period = setup.dc_sync0.unwrap_or(Duration::from_millis(1));
    let dc = |error| StartError::Dc { period, error };
    let group = group.into_pre_op_pdi(md).await.map_err(StartError::Op)?;
    // Let the clocks settle before SYNC0 starts (ethercrab's static sync ran at init).
    for _ in 0..DC_SETTLE_FRAMES {
        group.tx_rx_sync_system_time(md).await.map_err(dc)?;
    }
    // Without SYNC0 (no SubDevice asked for it) this writes nothing: only the typestate.
    let group = group
        .configure_dc_sync(
            md,
            DcConfiguration {
                start_delay: SYNC0_START_DELAY,
                sync0_period: period,
                sync0_shift: Duration::ZERO,
            },
        )
        .await
        .map_err(dc)?;
    let group = group.into_safe_op(md).await.map_err(StartError::Op)?;
    let group = group.into_op(md).await.map_err(StartError::Op)?;
    // The whole segment's count: every SubDevice in the one LRW, ours or not.
    let mut expected_wkc = 0u16;
    for sd in group.iter(md) {
        let io = sd.io_raw();
        expected_wkc += if io.outputs().is_empty() { 0 } else { 2 };
        expected_wkc += if io.inputs().is_empty() { 0 } else { 1 };
    }
    let mut drives = Vec::with_capacity(found.len());
    for (d, (index, rated_torque_nm)) in setup.drives.iter().zip(found) {
        {
            let sd = group.subdevice(md, index).map_err(StartError::Op)?;
            let io = sd.io_raw();
            let (inputs, outputs) = (io.inputs().len(), io.outputs().len());
            if inputs < INPUT_BYTES || outputs < OUTPUT_BYTES {
                return Err(for_axis(&d.axis)(StartError::Mapping { inputs, outputs }));
            }
        }
        let sensors = SensorDecoder::new(d.sensor_layout, d.sensor_scaling)
            .map_err(|e| for_axis(&d.axis)(e.into()))?;
        let link = DriveLink::new(
            LinkConfig {
                rated_torque_nm,
                expected_wkc,
                lost_cycles: setup.lost_cycles,
                transition_timeout_ns: d.transition_timeout_ns,
            },
            sensors,
        );
        drives.push(AxisDrive { index, link });
    }
    Ok((group, drives))
}

/// The group index of an axis' drive.
fn find(md: &MainDevice<'_>, group: &PreOpGroup, d: &DriveSetup) -> Result<usize, StartError> {
    match d.subdevice {
        SubDeviceSelect::Position(p) if usize::from(p) < group.len() => Ok(usize::from(p)),
        SubDeviceSelect::Position(position) => Err(StartError::NoSuchPosition {
            position,
            found: group.len(),
        }),
        SubDeviceSelect::Alias(alias) => group
            .iter(md)
            .position(|sd| sd.alias_address() == alias)
            .ok_or(StartError::NoSuchAlias { alias }),
    }
}

/// One drive's CoE configuration in PRE-OP and its SM watchdog; returns its rated torque (Nm).
async fn configure(
    md: &MainDevice<'_>,
    group: &mut PreOpGroup,
    index: usize,
    d: &DriveSetup,
    setup: &EthercatSetup,
) -> Result<f64, StartError> {
    let rated_nm;
    {
        let sd = group.subdevice(md, index).map_err(StartError::Scan)?;
        if let Some((want_vendor, want_product)) = setup.required_identity {
            let vendor: u32 = sd
                .sdo_read(index::IDENTITY, 1)
                .await
                .map_err(sdo(index::IDENTITY, 1))?;
            let product: u32 = sd
                .sdo_read(index::IDENTITY, 2)
                .await
                .map_err(sdo(index::IDENTITY, 2))?;
            if (vendor, product) != (want_vendor, want_product) {
                return Err(StartError::NotSimulator {
                    vendor,
                    product,
                    want_vendor,
                    want_product,
                });
            }
        }
        sd.sdo_write(index::MODES_OF_OPERATION, 0, MODE_CST)
            .await
            .map_err(sdo(index::MODES_OF_OPERATION, 0))?;
        let mode: i8 = sd
            .sdo_read(index::MODES_OF_OPERATION_DISPLAY, 0)
            .await
            .map_err(sdo(index::MODES_OF_OPERATION_DISPLAY, 0))?;
        if mode != MODE_CST {
            return Err(StartError::Mode(mode));
        }
        let got_mnm: u32 = sd
            .sdo_read(index::RATED_TORQUE, 0)
            .await
            .map_err(sdo(index::RATED_TORQUE, 0))?;
        let expected_mnm = (d.expected_rated_torque_nm * 1000.0).round() as u32;
        if got_mnm == 0 || got_mnm != expected_mnm {
            return Err(StartError::RatedTorque {
                got_mnm,
                expected_mnm,
            });
        }
        rated_nm = f64::from(got_mnm) / 1000.0;
        let max_torque = (d.torque_limit_nm / rated_nm * 1000.0)
            .ceil()
            .clamp(1.0, f64::from(u16::MAX)) as u16;
        // The drive's own clamps, as the CAN path sets them: max torque 0x6072 and max current 0x6073,
        // both the torque limit in per mille (of rated torque / rated current), each read back.
        for object in [index::MAX_TORQUE, index::MAX_CURRENT] {
            sd.sdo_write(object, 0, max_torque)
                .await
                .map_err(sdo(object, 0))?;
            let got: u16 = sd.sdo_read(object, 0).await.map_err(sdo(object, 0))?;
            if got != max_torque {
                return Err(StartError::ReadBack {
                    index: object,
                    wrote: max_torque,
                    got,
                });
            }
        }
        for (object, value) in [
            (
                index::ABORT_CONNECTION_OPTION,
                setup.abort_connection_option,
            ),
            (index::QUICK_STOP_OPTION, setup.quick_stop_option),
            (index::FAULT_REACTION_OPTION, setup.fault_reaction_option),
        ] {
            sd.sdo_write(object, 0, value)
                .await
                .map_err(sdo(object, 0))?;
        }
        let ticks = (setup.sm_watchdog.as_micros() / 100).clamp(1, u128::from(u16::MAX)) as u16;
        for (register, value) in [(0x0400u16, WD_DIVIDER_100US), (0x0420, ticks)] {
            sd.register_write(register, value)
                .await
                .map_err(|error| StartError::Watchdog { register, error })?;
        }
    }
    Ok(rated_nm)
}
