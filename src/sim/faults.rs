//! Fault injection: what goes wrong, and when, in simulated time.
//!
//! `FaultsConfig` is the serde form (a `[faults]` TOML section, or built by `sea-sim run` from its flags);
//! `Faults` is the validated schedule the node consults each cycle. Times are seconds since the node started.

use serde::Deserialize;

use crate::io::can::CanErrorKind;
use crate::plant::SplitMix64;

/// Which sensor-board channel a fault acts on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorChannel {
    Encoder,
    Spring,
    Joint,
}

/// Error-frame kinds as the config names them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ErrorKindConfig {
    BusOff,
    ErrorPassive,
    ErrorWarning,
    LostArbitration,
    NoAck,
    #[default]
    Protocol,
}

impl From<ErrorKindConfig> for CanErrorKind {
    fn from(k: ErrorKindConfig) -> Self {
        match k {
            ErrorKindConfig::BusOff => CanErrorKind::BusOff,
            ErrorKindConfig::ErrorPassive => CanErrorKind::ErrorPassive,
            ErrorKindConfig::ErrorWarning => CanErrorKind::ErrorWarning,
            ErrorKindConfig::LostArbitration => CanErrorKind::LostArbitration,
            ErrorKindConfig::NoAck => CanErrorKind::NoAck,
            ErrorKindConfig::Protocol => CanErrorKind::Protocol,
        }
    }
}

/// `[faults.drop_sensor]`: drop every `every`-th sensor frame between `from_s` and `to_s`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DropConfig {
    pub from_s: f64,
    pub to_s: Option<f64>,
    #[serde(default = "one")]
    pub every: u32,
}

fn one() -> u32 {
    1
}

/// `[faults.delay_sensor]`: hold sensor frames back by `delay_s`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DelayConfig {
    pub from_s: f64,
    pub to_s: Option<f64>,
    pub delay_s: f64,
}

/// `[faults.freeze_sensor]`: one channel keeps the value it had when the window opened.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FreezeConfig {
    pub from_s: f64,
    pub to_s: Option<f64>,
    pub channel: SensorChannel,
}

/// `[faults.noise_burst]`: uniform noise of ± `amplitude` raw counts on one channel.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    pub from_s: f64,
    pub to_s: Option<f64>,
    pub channel: SensorChannel,
    pub amplitude: u32,
}

/// `[faults.drive_fault]`: the drive faults at `at_s` with error code `code` (default 0x2310, continuous
/// over-current); the fault condition lasts `duration_s` (default: until the first fault reset).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveFaultConfig {
    pub at_s: f64,
    #[serde(default = "overcurrent")]
    pub code: u16,
    pub duration_s: Option<f64>,
}

fn overcurrent() -> u16 {
    0x2310
}

/// `[faults.heartbeat_loss]`: the drive stops producing heartbeats.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindowConfig {
    pub from_s: f64,
    pub to_s: Option<f64>,
}

/// `[faults.error_frames]`: `count` error frames at `at_s`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ErrorFramesConfig {
    pub at_s: f64,
    pub count: u16,
    #[serde(default)]
    pub kind: ErrorKindConfig,
}

/// `[faults.drive_reboot]` and `[faults.sensor_reboot]`: the device loses power at `at_s`, stays silent for
/// `down_s` (default 0), then boots: the drive with its boot-up message and every object at its default,
/// the sensor board with its encoder count and frame counter back at 0.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RebootConfig {
    pub at_s: f64,
    #[serde(default)]
    pub down_s: f64,
}

/// The `[faults]` section. Each fault kind at most once.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultsConfig {
    pub drop_sensor: Option<DropConfig>,
    pub delay_sensor: Option<DelayConfig>,
    pub freeze_sensor: Option<FreezeConfig>,
    pub noise_burst: Option<NoiseConfig>,
    pub drive_fault: Option<DriveFaultConfig>,
    pub heartbeat_loss: Option<WindowConfig>,
    pub error_frames: Option<ErrorFramesConfig>,
    /// The drive power-cycles (its own reboot, not an NMT command).
    pub drive_reboot: Option<RebootConfig>,
    /// The drive's quick-stop input is active in the window: quick stop (0x605A), no operation meanwhile.
    pub quick_stop: Option<WindowConfig>,
    /// Safe torque off in the window: no torque, statusword bit 4 (voltage enabled) clear, no operation.
    pub sto: Option<WindowConfig>,
    pub sensor_reboot: Option<RebootConfig>,
    /// The drive sends no TPDO1 in the window (it keeps its heartbeat and answers SDO).
    pub tpdo_stop: Option<WindowConfig>,
    /// The drive's CAN controller is bus-off in the window: it sends and receives nothing, reacts as 0x6007
    /// says, and on recovery (`to_s`) sends EMCY 0x8140. The sensor board stays on the bus.
    pub bus_off: Option<WindowConfig>,
}

/// Why a fault schedule was rejected.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum FaultConfigError {
    #[error("{0}: times must be finite and non-negative")]
    BadTime(&'static str),
    #[error("{0}: the window ends before it starts")]
    EmptyWindow(&'static str),
    #[error("drop_sensor.every must be at least 1")]
    ZeroEvery,
    #[error("delay_sensor.delay_s must be finite and positive")]
    BadDelay,
    #[error("error_frames.count must be 1..=32")]
    BadCount,
    #[error("{0}.down_s must be within 0..=60 s")]
    BadDownTime(&'static str),
}

/// A half-open window [start, end) in ns of node time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub start_ns: u64,
    pub end_ns: u64,
}

impl Window {
    pub fn contains(&self, t_ns: u64) -> bool {
        (self.start_ns..self.end_ns).contains(&t_ns)
    }
}

/// Sensor faults that shape one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drop {
    pub window: Window,
    pub every: u32,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Delay {
    pub window: Window,
    pub delay_ns: u64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Freeze {
    pub window: Window,
    pub channel: SensorChannel,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noise {
    pub window: Window,
    pub channel: SensorChannel,
    pub amplitude: u32,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveFault {
    pub at_ns: u64,
    pub code: u16,
    /// When the fault condition goes away by itself; `None`: at the first fault reset.
    pub clears_at_ns: Option<u64>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorBurst {
    pub at_ns: u64,
    pub count: u16,
    pub kind: CanErrorKind,
}

/// A power cycle: off at `at_ns`, booted at `up_ns`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Reboot {
    pub at_ns: u64,
    pub up_ns: u64,
}

/// The validated schedule.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Faults {
    pub drop_sensor: Option<Drop>,
    pub delay_sensor: Option<Delay>,
    pub freeze_sensor: Option<Freeze>,
    pub noise_burst: Option<Noise>,
    pub drive_fault: Option<DriveFault>,
    pub heartbeat_loss: Option<Window>,
    pub error_frames: Option<ErrorBurst>,
    pub drive_reboot: Option<Reboot>,
    pub quick_stop: Option<Window>,
    pub sto: Option<Window>,
    pub sensor_reboot: Option<Reboot>,
    pub tpdo_stop: Option<Window>,
    pub bus_off: Option<Window>,
}

fn to_ns(what: &'static str, s: f64) -> Result<u64, FaultConfigError> {
    if !(0.0..=1.0e9).contains(&s) {
        return Err(FaultConfigError::BadTime(what));
    }
    Ok((s * 1e9).round() as u64)
}

fn window(what: &'static str, from_s: f64, to_s: Option<f64>) -> Result<Window, FaultConfigError> {
    let start_ns = to_ns(what, from_s)?;
    let end_ns = match to_s {
        Some(t) => to_ns(what, t)?,
        None => u64::MAX,
    };
    if end_ns <= start_ns {
        return Err(FaultConfigError::EmptyWindow(what));
    }
    Ok(Window { start_ns, end_ns })
}

fn reboot(what: &'static str, c: RebootConfig) -> Result<Reboot, FaultConfigError> {
    let at_ns = to_ns(what, c.at_s)?;
    if !(0.0..=60.0).contains(&c.down_s) {
        return Err(FaultConfigError::BadDownTime(what));
    }
    Ok(Reboot {
        at_ns,
        up_ns: at_ns + (c.down_s * 1e9).round() as u64,
    })
}

impl FaultsConfig {
    /// Adds (or replaces) one fault given on the command line: `kind` is its key in `[faults]`
    /// (`drop_sensor`), `fields` the inside of its inline table (`from_s = 2.0, every = 3`).
    pub fn with_flag(self, kind: &str, fields: &str) -> Result<Self, toml::de::Error> {
        let one: FaultsConfig = toml::from_str(&format!("{kind} = {{ {fields} }}"))?;
        Ok(Self {
            drop_sensor: one.drop_sensor.or(self.drop_sensor),
            delay_sensor: one.delay_sensor.or(self.delay_sensor),
            freeze_sensor: one.freeze_sensor.or(self.freeze_sensor),
            noise_burst: one.noise_burst.or(self.noise_burst),
            drive_fault: one.drive_fault.or(self.drive_fault),
            heartbeat_loss: one.heartbeat_loss.or(self.heartbeat_loss),
            error_frames: one.error_frames.or(self.error_frames),
            drive_reboot: one.drive_reboot.or(self.drive_reboot),
            quick_stop: one.quick_stop.or(self.quick_stop),
            sto: one.sto.or(self.sto),
            sensor_reboot: one.sensor_reboot.or(self.sensor_reboot),
            tpdo_stop: one.tpdo_stop.or(self.tpdo_stop),
            bus_off: one.bus_off.or(self.bus_off),
        })
    }

    /// The keys of the faults scheduled, in `[faults]` order (what `sead --check` lists).
    pub fn kinds(&self) -> Vec<&'static str> {
        [
            ("drop_sensor", self.drop_sensor.is_some()),
            ("delay_sensor", self.delay_sensor.is_some()),
            ("freeze_sensor", self.freeze_sensor.is_some()),
            ("noise_burst", self.noise_burst.is_some()),
            ("drive_fault", self.drive_fault.is_some()),
            ("heartbeat_loss", self.heartbeat_loss.is_some()),
            ("error_frames", self.error_frames.is_some()),
            ("drive_reboot", self.drive_reboot.is_some()),
            ("quick_stop", self.quick_stop.is_some()),
            ("sto", self.sto.is_some()),
            ("sensor_reboot", self.sensor_reboot.is_some()),
            ("tpdo_stop", self.tpdo_stop.is_some()),
            ("bus_off", self.bus_off.is_some()),
        ]
        .into_iter()
        .filter_map(|(name, set)| set.then_some(name))
        .collect()
    }

    pub fn validate(&self) -> Result<Faults, FaultConfigError> {
        let drop_sensor = self
            .drop_sensor
            .map(|c| {
                if c.every == 0 {
                    return Err(FaultConfigError::ZeroEvery);
                }
                Ok(Drop {
                    window: window("drop_sensor", c.from_s, c.to_s)?,
                    every: c.every,
                })
            })
            .transpose()?;
        let delay_sensor = self
            .delay_sensor
            .map(|c| {
                if !c.delay_s.is_finite() || c.delay_s <= 0.0 || c.delay_s > 10.0 {
                    return Err(FaultConfigError::BadDelay);
                }
                Ok(Delay {
                    window: window("delay_sensor", c.from_s, c.to_s)?,
                    delay_ns: to_ns("delay_sensor", c.delay_s)?,
                })
            })
            .transpose()?;
        let freeze_sensor = self
            .freeze_sensor
            .map(|c| {
                Ok(Freeze {
                    window: window("freeze_sensor", c.from_s, c.to_s)?,
                    channel: c.channel,
                })
            })
            .transpose()?;
        let noise_burst = self
            .noise_burst
            .map(|c| {
                Ok(Noise {
                    window: window("noise_burst", c.from_s, c.to_s)?,
                    channel: c.channel,
                    amplitude: c.amplitude,
                })
            })
            .transpose()?;
        let drive_fault = self
            .drive_fault
            .map(|c| {
                let at_ns = to_ns("drive_fault", c.at_s)?;
                let clears_at_ns = c
                    .duration_s
                    .map(|d| to_ns("drive_fault", d).map(|d| at_ns.saturating_add(d)))
                    .transpose()?;
                Ok(DriveFault {
                    at_ns,
                    code: c.code,
                    clears_at_ns,
                })
            })
            .transpose()?;
        let heartbeat_loss = self
            .heartbeat_loss
            .map(|c| window("heartbeat_loss", c.from_s, c.to_s))
            .transpose()?;
        let error_frames = self
            .error_frames
            .map(|c| {
                if !(1..=32).contains(&c.count) {
                    return Err(FaultConfigError::BadCount);
                }
                Ok(ErrorBurst {
                    at_ns: to_ns("error_frames", c.at_s)?,
                    count: c.count,
                    kind: c.kind.into(),
                })
            })
            .transpose()?;
        let win =
            |what, c: Option<WindowConfig>| c.map(|c| window(what, c.from_s, c.to_s)).transpose();
        Ok(Faults {
            drop_sensor,
            delay_sensor,
            freeze_sensor,
            noise_burst,
            drive_fault,
            heartbeat_loss,
            error_frames,
            drive_reboot: self
                .drive_reboot
                .map(|c| reboot("drive_reboot", c))
                .transpose()?,
            quick_stop: win("quick_stop", self.quick_stop)?,
            sto: win("sto", self.sto)?,
            sensor_reboot: self
                .sensor_reboot
                .map(|c| reboot("sensor_reboot", c))
                .transpose()?,
            tpdo_stop: win("tpdo_stop", self.tpdo_stop)?,
            bus_off: win("bus_off", self.bus_off)?,
        })
    }
}

/// A small deterministic generator for noise bursts (SplitMix64), seeded from the simulation seed.
#[derive(Clone, Copy, Debug)]
pub struct NoiseGen(SplitMix64);

impl NoiseGen {
    pub fn new(seed: u64) -> Self {
        // Its own stream, apart from the plant's sensor noise of the same seed.
        Self(SplitMix64::new(seed ^ 0x5EA5_1A7E_D00D_F00D))
    }

    /// Uniform in [-amplitude, amplitude].
    pub fn offset(&mut self, amplitude: u32) -> i64 {
        let span = 2 * u64::from(amplitude) + 1;
        (self.0.next_u64() % span) as i64 - i64::from(amplitude)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_section_validates_into_a_schedule() {
        let c: FaultsConfig = toml::from_str(
            r#"
            drop_sensor = { from_s = 1.0, to_s = 1.5, every = 2 }
            freeze_sensor = { from_s = 2.0, channel = "spring" }
            drive_fault = { at_s = 3.0, code = 0x3210, duration_s = 0.5 }
            error_frames = { at_s = 0.25, count = 4, kind = "bus-off" }
            "#,
        )
        .unwrap();
        let f = c.validate().unwrap();
        let d = f.drop_sensor.unwrap();
        assert_eq!(
            (d.window.start_ns, d.window.end_ns, d.every),
            (1_000_000_000, 1_500_000_000, 2)
        );
        assert_eq!(f.freeze_sensor.unwrap().window.end_ns, u64::MAX);
        assert_eq!(f.drive_fault.unwrap().clears_at_ns, Some(3_500_000_000));
        assert_eq!(f.error_frames.unwrap().kind, CanErrorKind::BusOff);
        assert_eq!(
            c.kinds(),
            [
                "drop_sensor",
                "freeze_sensor",
                "drive_fault",
                "error_frames"
            ]
        );
        assert!(FaultsConfig::default().kinds().is_empty());
        assert!(f.delay_sensor.is_none() && f.heartbeat_loss.is_none());
    }

    #[test]
    fn rejects_unknown_keys_and_bad_values() {
        assert!(
            toml::from_str::<FaultsConfig>("drop_sensor = { from_s = 1.0, evry = 2 }").is_err()
        );
        let bad = |s: &str| toml::from_str::<FaultsConfig>(s).unwrap().validate();
        assert_eq!(
            bad("heartbeat_loss = { from_s = 2.0, to_s = 1.0 }"),
            Err(FaultConfigError::EmptyWindow("heartbeat_loss"))
        );
        assert_eq!(
            bad("drop_sensor = { from_s = 0.0, every = 0 }"),
            Err(FaultConfigError::ZeroEvery)
        );
        assert_eq!(
            bad("delay_sensor = { from_s = 0.0, delay_s = -1.0 }"),
            Err(FaultConfigError::BadDelay)
        );
        assert_eq!(
            bad("drive_fault = { at_s = nan }"),
            Err(FaultConfigError::BadTime("drive_fault"))
        );
        assert_eq!(
            bad("sensor_reboot = { at_s = 1.0, down_s = -0.1 }"),
            Err(FaultConfigError::BadDownTime("sensor_reboot"))
        );
        assert_eq!(
            bad("sto = { from_s = 3.0, to_s = 3.0 }"),
            Err(FaultConfigError::EmptyWindow("sto"))
        );
        assert_eq!(
            bad("bus_off = { from_s = -1.0 }"),
            Err(FaultConfigError::BadTime("bus_off"))
        );
        assert!(toml::from_str::<FaultsConfig>("drive_reboot = { from_s = 1.0 }").is_err());
    }

    #[test]
    fn the_lifecycle_faults_validate() {
        let c: FaultsConfig = toml::from_str(
            r#"
            drive_reboot = { at_s = 1.0, down_s = 0.25 }
            quick_stop = { from_s = 2.0, to_s = 2.5 }
            sto = { from_s = 3.0 }
            sensor_reboot = { at_s = 4.0 }
            tpdo_stop = { from_s = 5.0, to_s = 6.0 }
            bus_off = { from_s = 7.0, to_s = 7.5 }
            "#,
        )
        .unwrap();
        let f = c.validate().unwrap();
        assert_eq!(
            f.drive_reboot,
            Some(Reboot {
                at_ns: 1_000_000_000,
                up_ns: 1_250_000_000
            })
        );
        assert_eq!(f.sensor_reboot.unwrap().up_ns, 4_000_000_000);
        assert_eq!(f.sto.unwrap().end_ns, u64::MAX);
        assert_eq!(f.quick_stop.unwrap().end_ns, 2_500_000_000);
        assert_eq!(f.tpdo_stop.unwrap().start_ns, 5_000_000_000);
        assert_eq!(f.bus_off.unwrap().end_ns, 7_500_000_000);
    }

    #[test]
    fn command_line_flags_add_to_the_file() {
        let base: FaultsConfig = toml::from_str("heartbeat_loss = { from_s = 1.0 }").unwrap();
        let c = base
            .with_flag("drop_sensor", "from_s = 2.0, every = 3")
            .unwrap()
            .with_flag("heartbeat_loss", "from_s = 5.0, to_s = 6.0")
            .unwrap();
        assert_eq!(c.drop_sensor.unwrap().every, 3);
        assert_eq!(c.heartbeat_loss.unwrap().from_s, 5.0);
        assert!(base.with_flag("drop_sensor", "from = 2.0").is_err());
        assert!(base.with_flag("no_such_fault", "at_s = 1.0").is_err());
    }

    #[test]
    fn noise_stays_within_amplitude_and_covers_it() {
        let mut g = NoiseGen::new(7);
        let xs: Vec<i64> = (0..2000).map(|_| g.offset(3)).collect();
        assert!(xs.iter().all(|x| (-3..=3).contains(x)));
        for v in -3..=3 {
            assert!(xs.contains(&v), "value {v} never drawn");
        }
    }
}
