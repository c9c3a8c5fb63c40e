//! Service side. The `[ethercat]` table (`bus.kind = "ethercat"`): the interface, which SubDevice is the
//! drive, the SyncManager watchdog, the PDU timeout of the cyclic exchange and the CiA 402 objects written
//! in PRE-OP. Validated into [`EthercatSettings`]; names no ethercrab type.

use std::time::Duration;

use serde::Deserialize;

use super::{Checker, ConfigError, file};

/// The table as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct File {
    pub iface: String,
    pub position: Option<i64>,
    pub alias: Option<i64>,
    pub sm_watchdog_ms: Option<f64>,
    pub pdu_timeout_us: Option<i64>,
    pub lost_cycles: Option<i64>,
    pub abort_connection_option: Option<i64>,
    pub quick_stop_option: Option<i64>,
    pub fault_reaction_option: Option<i64>,
    pub state_timeout_ms: Option<f64>,
    pub dc_sync0: Option<bool>,
}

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
    pub subdevice: SubDeviceAddress,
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
        table: Option<&File>,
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
            subdevice,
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
        assert_eq!(e.subdevice, SubDeviceAddress::Position(0));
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
}
