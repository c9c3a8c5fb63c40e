//! Service side. The `[ethercat]` table (`bus.kind = "ethercat"`): the interface, which SubDevice is the
//! drive, the SyncManager watchdog, the PDU timeout of the cyclic exchange and the CiA 402 objects written
//! in PRE-OP; with `[[axis]]` tables each axis' SubDevice (`ethercat_position` or `ethercat_alias`, unique
//! across axes). Validated into [`EthercatSettings`]; names no ethercrab type.

use std::time::Duration;

use super::check::Checker;
use super::{ConfigError, file};

/// Which SubDevice on the segment is the drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SubDeviceAddress {
    /// Its position on the segment, 0 = the first after the MainDevice.
    Position(u16),
    /// Its configured station alias (0x0012, from its SII).
    Alias(u16),
}

/// A validated `[ethercat]` table.
#[derive(Clone, Debug, PartialEq)]
pub struct EthercatSettings {
    pub iface: String,
    /// Each axis' drive, in the order of the axes (one for a file without `[[axis]]`).
    pub subdevices: Vec<SubDeviceAddress>,
    /// Process-data watchdog of the SubDevice (SM2): no outputs for this long and it leaves OP with zero
    /// torque on its own.
    pub sm_watchdog: Duration,
    /// Longest the loop thread waits for one process-data frame to come back.
    pub pdu_timeout: Duration,
    /// Frames lost in a row (no reply within `pdu_timeout`) before the link-lost fault.
    pub lost_cycles: u32,
    /// 0x6007: what the drive does when the communication is lost.
    pub abort_connection_option: i16,
    /// 0x605A quick stop option code.
    pub quick_stop_option: i16,
    /// 0x605E fault reaction option code.
    pub fault_reaction_option: i16,
    /// Longest one EtherCAT state change (INIT → PRE-OP → SAFE-OP → OP) may take at start-up.
    pub state_timeout: Duration,
    /// Distributed clocks: the drive's SYNC0 at `loop.period_us` (its outputs applied and inputs sampled
    /// on it); `false`: SM-synchronous (on each frame's outputs).
    pub dc_sync0: bool,
}

impl Checker<'_> {
    /// `Some` for `bus.kind = "ethercat"`; the table is refused with any other kind.
    pub(super) fn ethercat(
        &self,
        bus: &file::Bus,
        table: Option<&file::Ethercat>,
    ) -> Result<Option<EthercatSettings>, ConfigError> {
        if bus.kind != "ethercat" {
            return match table {
                Some(_) => Err(self.invalid(
                    "bus.kind",
                    &bus.kind,
                    "an [ethercat] table is given: set bus.kind = \"ethercat\" or remove the table",
                )),
                None => Ok(None),
            };
        }
        if let Some(i) = &bus.iface {
            return Err(self.invalid(
                "bus.iface",
                i,
                "is for bus.kind = \"socketcan\"; the EtherCAT interface is ethercat.iface",
            ));
        }
        let Some(t) = table else {
            return Err(self.invalid(
                "ethercat",
                "(missing)",
                "the [ethercat] table is required when bus.kind = \"ethercat\"",
            ));
        };
        if t.iface.is_empty()
            || t.iface.len() > 15
            || !t.iface.bytes().all(|c| c.is_ascii_graphic())
        {
            return Err(self.invalid(
                "ethercat.iface",
                &t.iface,
                "must be an interface name of 1 to 15 characters",
            ));
        }
        let subdevice = match (t.position, t.alias) {
            (Some(_), Some(_)) => {
                return Err(self.invalid(
                    "ethercat.alias",
                    t.alias.unwrap_or_default(),
                    "give either ethercat.position or ethercat.alias, not both",
                ));
            }
            (None, Some(a)) => {
                SubDeviceAddress::Alias(self.count("ethercat.alias", a, 1, 0xFFFF)? as u16)
            }
            (p, None) => SubDeviceAddress::Position(self.count(
                "ethercat.position",
                p.unwrap_or(0),
                0,
                0xFFFE,
            )? as u16),
        };
        let wd_ms = self.positive("ethercat.sm_watchdog_ms", t.sm_watchdog_ms.unwrap_or(100.0))?;
        // 0x0420 counts 100 µs ticks in a u16.
        if !(0.1..=6553.5).contains(&wd_ms) {
            return Err(self.invalid(
                "ethercat.sm_watchdog_ms",
                wd_ms,
                "must be from 0.1 to 6553.5 (the ESC counts it in 100 µs steps in 16 bits)",
            ));
        }
        let pdu_us = self.count(
            "ethercat.pdu_timeout_us",
            t.pdu_timeout_us.unwrap_or(500),
            50,
            100_000,
        )?;
        if Duration::from_secs_f64(wd_ms / 1e3) < Duration::from_micros(u64::from(pdu_us)) * 2 {
            return Err(self.invalid(
                "ethercat.sm_watchdog_ms",
                wd_ms,
                "must be at least twice ethercat.pdu_timeout_us (one late frame must not trip it)",
            ));
        }
        let option = |key: &'static str, v: Option<i64>, default: i64, allowed: &[i64]| {
            let v = v.unwrap_or(default);
            if allowed.contains(&v) {
                Ok(v as i16)
            } else {
                Err(self.invalid(key, v, format!("must be one of {allowed:?}")))
            }
        };
        let state_ms = self.positive(
            "ethercat.state_timeout_ms",
            t.state_timeout_ms.unwrap_or(5000.0),
        )?;
        Ok(Some(EthercatSettings {
            iface: t.iface.clone(),
            subdevices: vec![subdevice],
            sm_watchdog: Duration::from_secs_f64(wd_ms / 1e3),
            pdu_timeout: Duration::from_micros(u64::from(pdu_us)),
            lost_cycles: self.count("ethercat.lost_cycles", t.lost_cycles.unwrap_or(2), 1, 100)?,
            // CiA 402: 0 no action, 1 fault, 2 disable voltage, 3 quick stop.
            abort_connection_option: option(
                "ethercat.abort_connection_option",
                t.abort_connection_option,
                2,
                &[0, 1, 2, 3],
            )?,
            // 0 disable drive function (torque off at once), 1/2 ramp then switch on disabled, 5/6 ramp
            // then stay in quick stop active.
            quick_stop_option: option(
                "ethercat.quick_stop_option",
                t.quick_stop_option,
                0,
                &[0, 1, 2, 5, 6],
            )?,
            // 0 disable drive function, 1/2 ramp then fault.
            fault_reaction_option: option(
                "ethercat.fault_reaction_option",
                t.fault_reaction_option,
                0,
                &[0, 1, 2],
            )?,
            state_timeout: Duration::from_secs_f64(state_ms / 1e3),
            dc_sync0: t.dc_sync0.unwrap_or(true),
        }))
    }
}

impl Checker<'_> {
    /// With `[[axis]]` tables on EtherCAT: each axis' SubDevice (its `ethercat_position` or
    /// `ethercat_alias`; a single `[[axis]]` may use the `[ethercat]` table's), none twice. On another bus
    /// the keys are refused.
    pub(super) fn ethercat_axes(
        &self,
        raw: &file::File,
        settings: &mut super::Settings,
    ) -> Result<(), ConfigError> {
        let names: Vec<String> = settings.axes.iter().map(|a| a.name.clone()).collect();
        let super::BusSettings::Ethercat(e) = &mut settings.bus else {
            for (i, t) in raw.axis.iter().enumerate() {
                if let Some(key) = file::ETHERCAT_AXIS_KEYS
                    .iter()
                    .find(|k| t.contains_key(**k))
                {
                    let c = Checker {
                        axis: Some(i),
                        ..*self
                    };
                    return Err(ConfigError::for_axis(
                        &names[i],
                        c.invalid(
                            key,
                            t[*key].clone(),
                            "is for bus.kind = \"ethercat\" (the drive's SubDevice on the segment)",
                        ),
                    ));
                }
            }
            return Ok(());
        };
        if raw.axis.is_empty() {
            return Ok(());
        }
        let top = raw.ethercat.as_ref();
        let top_given = top.is_some_and(|t| t.position.is_some() || t.alias.is_some());
        if top_given && raw.axis.len() > 1 {
            let key = if top.is_some_and(|t| t.alias.is_some()) {
                "ethercat.alias"
            } else {
                "ethercat.position"
            };
            return Err(self.invalid(
                key,
                "(given)",
                format!(
                    "is the drive of a one-axis file; with {} [[axis]] tables give each its ethercat_position or ethercat_alias",
                    raw.axis.len()
                ),
            ));
        }
        let mut subdevices = Vec::with_capacity(raw.axis.len());
        for (i, t) in raw.axis.iter().enumerate() {
            let c = Checker {
                axis: Some(i),
                ..*self
            };
            let int = |key: &'static str| -> Result<Option<i64>, ConfigError> {
                match t.get(key) {
                    None => Ok(None),
                    Some(toml::Value::Integer(v)) => Ok(Some(*v)),
                    Some(v) => Err(c.invalid(key, v, "must be an integer")),
                }
            };
            let address = match (int("ethercat_position"), int("ethercat_alias")) {
                (Err(e), _) | (_, Err(e)) => Err(e),
                (Ok(Some(_)), Ok(Some(a))) => Err(c.invalid(
                    "ethercat_alias",
                    a,
                    "give either ethercat_position or ethercat_alias, not both",
                )),
                (Ok(Some(p)), Ok(None)) => c
                    .count("ethercat_position", p, 0, 0xFFFE)
                    .map(|p| SubDeviceAddress::Position(p as u16)),
                (Ok(None), Ok(Some(a))) => c
                    .count("ethercat_alias", a, 1, 0xFFFF)
                    .map(|a| SubDeviceAddress::Alias(a as u16)),
                (Ok(None), Ok(None)) if raw.axis.len() == 1 => Ok(e.subdevices[0]),
                (Ok(None), Ok(None)) => Err(c.invalid(
                    "ethercat_position",
                    "(missing)",
                    format!(
                        "every [[axis]] needs its ethercat_position or ethercat_alias ({} axes share the segment)",
                        raw.axis.len()
                    ),
                )),
            }
            .map_err(|e| ConfigError::for_axis(&names[i], e))?;
            if let Some(j) = subdevices.iter().position(|s| *s == address) {
                let (key, value) = match address {
                    SubDeviceAddress::Position(p) => ("ethercat_position", p),
                    SubDeviceAddress::Alias(a) => ("ethercat_alias", a),
                };
                return Err(ConfigError::for_axis(
                    &names[i],
                    c.invalid(
                        key,
                        value,
                        format!("duplicate: axis {} is that SubDevice already", names[j]),
                    ),
                ));
            }
            subdevices.push(address);
        }
        e.subdevices = subdevices;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::config::{BusSettings, Settings};

    const ECAT: &str = include_str!("../../../config/ethercat.toml");

    fn error(text: &str) -> String {
        Settings::parse(text)
            .expect_err("config should be refused")
            .to_string()
    }

    fn replaced(from: &str, to: &str) -> String {
        assert!(ECAT.contains(from), "{from}");
        ECAT.replacen(from, to, 1)
    }

    #[test]
    fn shipped_file_is_valid() {
        let s = Settings::parse(ECAT).expect("ethercat.toml");
        let BusSettings::Ethercat(e) = s.bus else {
            panic!("{:?}", s.bus)
        };
        assert_eq!(e.iface, "ecA");
        assert_eq!(e.subdevices, [SubDeviceAddress::Position(0)]);
        assert_eq!(e.sm_watchdog, Duration::from_millis(100));
        assert_eq!(e.pdu_timeout, Duration::from_micros(500));
        assert_eq!(e.abort_connection_option, 2);
    }

    #[test]
    fn errors_name_key_value_and_problem() {
        let e = error(&replaced("position = 0", "position = 0\nalias = 7"));
        assert!(
            e.contains("ethercat.alias = 7: give either ethercat.position or ethercat.alias"),
            "{e}"
        );
        let e = error(&replaced("sm_watchdog_ms = 100", "sm_watchdog_ms = 0.9"));
        assert!(
            e.contains("ethercat.sm_watchdog_ms = 0.9: must be at least twice"),
            "{e}"
        );
        let e = error(&replaced("sm_watchdog_ms = 100", "sm_watchdog_ms = 7000"));
        assert!(e.contains("from 0.1 to 6553.5"), "{e}");
        let e = error(&replaced("quick_stop_option = 0", "quick_stop_option = 3"));
        assert!(
            e.contains("ethercat.quick_stop_option = 3: must be one of [0, 1, 2, 5, 6]"),
            "{e}"
        );
        let e = error(&replaced("iface = \"ecA\"", "iface = \"\""));
        assert!(
            e.contains("ethercat.iface = : must be an interface name"),
            "{e}"
        );
        let e = error(&replaced("lost_cycles = 2", "lost_cycle = 2"));
        assert!(e.contains("lost_cycle"), "{e}");
        let e = error(&replaced("kind = \"ethercat\"", "kind = \"sim\""));
        assert!(e.contains("an [ethercat] table is given"), "{e}");
        let e = error(&replaced(
            "kind = \"ethercat\"",
            "kind = \"ethercat\"\niface = \"eth0\"",
        ));
        assert!(
            e.contains("bus.iface = eth0: is for bus.kind = \"socketcan\""),
            "{e}"
        );
        let start = ECAT.find("\n[ethercat]\n").unwrap();
        let end = ECAT.find("\n[drive]\n").unwrap();
        let e = error(&format!("{}{}", &ECAT[..start], &ECAT[end..]));
        assert!(e.contains("the [ethercat] table is required"), "{e}");
        let e = error(&replaced("position = 0", "position = -1"));
        assert!(
            e.contains("ethercat.position = -1: must be an integer from 0 to 65534"),
            "{e}"
        );
    }

    /// ethercat.toml without its `position` line, with `[[axis]]` tables appended.
    fn with_axes(axes: &str) -> String {
        format!("{}\n{axes}", replaced("position = 0\n", ""))
    }

    fn axis(name: &str, key: &str) -> String {
        format!("[[axis]]\nname = \"{name}\"\n{key}\n")
    }

    #[test]
    fn each_axis_gets_its_subdevice() {
        let text = with_axes(&format!(
            "{}{}{}",
            axis("hip_l", "ethercat_position = 0"),
            axis("hip_r", "ethercat_position = 2"),
            axis("knee_l", "ethercat_alias = 0x5EA"),
        ));
        let s = Settings::parse(&text).expect("three axes on EtherCAT");
        let BusSettings::Ethercat(e) = &s.bus else {
            panic!("{:?}", s.bus)
        };
        assert_eq!(
            e.subdevices,
            [
                SubDeviceAddress::Position(0),
                SubDeviceAddress::Position(2),
                SubDeviceAddress::Alias(0x5EA)
            ]
        );
        assert_eq!(s.axes.len(), 3);
        // The CAN node id every axis inherits is no collision here.
        assert!(s.axes.iter().all(|a| a.drive.node_id == 1));
        // One [[axis]] without an address keeps the [ethercat] table's.
        let s = Settings::parse(&format!("{ECAT}\n{}", axis("hip", ""))).expect("one axis");
        let BusSettings::Ethercat(e) = &s.bus else {
            panic!("{:?}", s.bus)
        };
        assert_eq!(e.subdevices, [SubDeviceAddress::Position(0)]);
    }

    #[test]
    fn axis_subdevice_errors_name_the_axis() {
        let e = error(&with_axes(&format!(
            "{}{}",
            axis("hip_l", "ethercat_position = 1"),
            axis("hip_r", "ethercat_position = 1"),
        )));
        assert!(
            e.starts_with("axis hip_r: ")
                && e.contains("ethercat_position = 1: duplicate: axis hip_l"),
            "{e}"
        );
        let e = error(&with_axes(&format!(
            "{}{}",
            axis("hip_l", "ethercat_alias = 7"),
            axis("hip_r", "ethercat_alias = 7"),
        )));
        assert!(
            e.starts_with("axis hip_r: ") && e.contains("ethercat_alias = 7: duplicate"),
            "{e}"
        );
        let e = error(&with_axes(&format!(
            "{}{}",
            axis("hip_l", "ethercat_position = 0"),
            axis("hip_r", ""),
        )));
        assert!(
            e.starts_with("axis hip_r: ") && e.contains("needs its ethercat_position"),
            "{e}"
        );
        let e = error(&with_axes(&axis(
            "hip_l",
            "ethercat_position = 0\nethercat_alias = 3",
        )));
        assert!(
            e.starts_with("axis hip_l: ") && e.contains("not both"),
            "{e}"
        );
        let e = error(&with_axes(&axis("hip_l", "ethercat_position = -2")));
        assert!(
            e.contains("axis hip_l: ") && e.contains("ethercat_position = -2"),
            "{e}"
        );
        let e = error(&with_axes(&axis("hip_l", "ethercat_position = \"one\"")));
        assert!(e.contains("must be an integer"), "{e}");
        // On a CAN bus the key is refused.
        let sim = include_str!("../../../config/sim.toml");
        let e = error(&format!(
            "{sim}\n[[axis]]\nname = \"a\"\nethercat_position = 0\n"
        ));
        assert!(
            e.starts_with("axis a: ") && e.contains("is for bus.kind = \"ethercat\""),
            "{e}"
        );
    }

    #[test]
    fn the_six_axis_file_is_valid() {
        let s = Settings::parse(include_str!("../../../config/exo-ethercat.toml"))
            .expect("exo-ethercat.toml");
        let BusSettings::Ethercat(e) = &s.bus else {
            panic!("{:?}", s.bus)
        };
        assert_eq!(s.axes.len(), 6);
        assert_eq!(
            e.subdevices,
            (0..6).map(SubDeviceAddress::Position).collect::<Vec<_>>()
        );
    }
}
