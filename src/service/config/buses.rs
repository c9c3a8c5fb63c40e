//! Service side. The buses of a configuration: the single `[bus]` table (as ever), or `[[bus]]` tables —
//! several CAN buses of one kind ("sim" or "socketcan"), each named, with its own bit rate and collect
//! deadline; every `[[axis]]` then says its bus (`bus = "NAME"`).

use std::time::Duration;

use super::check::Checker;
use super::{BusLine, BusSettings, ConfigError, DEFAULT_BITRATE, LoopSettings, MAX_BUSES, file};

impl Checker<'_> {
    pub(super) fn buses(
        &self,
        f: &file::File,
        cycle: &LoopSettings,
    ) -> Result<Vec<BusLine>, ConfigError> {
        let all = f.bus.all();
        let Some(first) = all.first() else {
            return Err(self.invalid("bus", "[]", "at least one [[bus]] table"));
        };
        if all.len() > MAX_BUSES {
            return Err(self.invalid(
                "bus",
                all.len(),
                format!("at most {MAX_BUSES} [[bus]] tables"),
            ));
        }
        let many = matches!(f.bus, file::Buses::Many(_));
        if let Some(e) = self.ethercat(first, f.ethercat.as_ref())? {
            if all.len() > 1 {
                return Err(self.invalid(
                    "bus.kind",
                    "ethercat",
                    "several buses are CAN only (\"sim\" or \"socketcan\"); one EtherCAT segment carries every drive",
                ));
            }
            let line = self.bus_line(first, BusSettings::Ethercat(e), cycle, many)?;
            return Ok(vec![line]);
        }
        let mut lines: Vec<BusLine> = Vec::with_capacity(all.len());
        for b in all {
            if b.kind != first.kind {
                return Err(self.invalid(
                    "bus.kind",
                    &b.kind,
                    format!(
                        "every [[bus]] is of one kind: the first is \"{}\"",
                        first.kind
                    ),
                ));
            }
            let line = self.bus_line(b, self.bus(b)?, cycle, many)?;
            if let Some(other) = lines.iter().find(|l| l.name == line.name) {
                return Err(self.invalid(
                    "bus.name",
                    &line.name,
                    format!("duplicate: {} is named twice", other.name),
                ));
            }
            if let BusSettings::SocketCan { iface } = &line.transport
                && let Some(other) = lines.iter().find(|l| l.transport == line.transport)
            {
                return Err(self.invalid(
                    "bus.iface",
                    iface,
                    format!("bus {} is on {iface} already", other.name),
                ));
            }
            lines.push(line);
        }
        Ok(lines)
    }

    fn bus_line(
        &self,
        b: &file::Bus,
        transport: BusSettings,
        cycle: &LoopSettings,
        many: bool,
    ) -> Result<BusLine, ConfigError> {
        let name = match (&b.name, &transport) {
            (Some(n), _)
                if !n.is_empty()
                    && n.len() <= 32
                    && n.bytes()
                        .all(|c| c.is_ascii_alphanumeric() || c == b'_' || c == b'-') =>
            {
                n.clone()
            }
            (Some(n), _) => {
                return Err(self.invalid(
                    "bus.name",
                    n,
                    "must be 1 to 32 letters, digits, '_' or '-'",
                ));
            }
            (None, _) if many => {
                return Err(self.invalid(
                    "bus.name",
                    "(missing)",
                    "every [[bus]] needs a name (what [[axis]] bus names)",
                ));
            }
            (None, BusSettings::SocketCan { iface }) => iface.clone(),
            (None, BusSettings::Sim { .. }) => "sim".into(),
            (None, BusSettings::Ethercat(_)) => "ethercat".into(),
        };
        let collect_deadline = match b.collect_deadline_us {
            None => cycle.collect_deadline,
            Some(us) => {
                let us = self.count("bus.collect_deadline_us", us, 1, 100_000)?;
                let d = Duration::from_micros(u64::from(us));
                if d >= cycle.period {
                    return Err(self.invalid(
                        "bus.collect_deadline_us",
                        us,
                        format!(
                            "bus {name}: must be shorter than loop.period_us (compute needs the rest)"
                        ),
                    ));
                }
                d
            }
        };
        Ok(BusLine {
            name,
            transport,
            bitrate: match b.bitrate {
                None => DEFAULT_BITRATE,
                Some(r) => self.count("bus.bitrate", r, 10_000, 1_000_000)?,
            },
            collect_deadline,
        })
    }

    /// The bus an `[[axis]]` names (`bus = "NAME"`): required with several buses, the first otherwise.
    pub(super) fn axis_bus(
        &self,
        buses: &[BusLine],
        table: &toml::Table,
    ) -> Result<usize, ConfigError> {
        match table.get("bus") {
            None if buses.len() == 1 => Ok(0),
            None => Err(self.invalid(
                "axis.bus",
                "(missing)",
                format!(
                    "with several [[bus]] tables every [[axis]] names its bus: one of {:?}",
                    names(buses)
                ),
            )),
            Some(toml::Value::String(n)) => {
                buses.iter().position(|b| &b.name == n).ok_or_else(|| {
                    self.invalid(
                        "axis.bus",
                        n,
                        format!("no such bus: one of {:?}", names(buses)),
                    )
                })
            }
            Some(v) => Err(self.invalid("axis.bus", v, "must be a bus name (a string)")),
        }
    }
}

fn names(buses: &[BusLine]) -> Vec<&str> {
    buses.iter().map(|b| b.name.as_str()).collect()
}
