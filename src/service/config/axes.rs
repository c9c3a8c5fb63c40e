//! Service side. `[[axis]]` tables: each is merged over the top-level `[drive]`, `[sensor]`, `[actuator]`,
//! `[limits]`, `[controller]`, `[reference]` (the defaults every axis shares) and validated as one whole
//! file; then the group is checked across axes (names, node ids, frame ids, every COB-ID on the bus). A file
//! without `[[axis]]` is one axis, `SINGLE_AXIS_NAME`.

use super::check::Checker;
use super::{BusSettings, ConfigError, SINGLE_AXIS_NAME, Settings, file};
use crate::io::actuator::MAX_AXES;

/// Tables an `[[axis]]` may override, key by key.
const AXIS_TABLES: [&str; 6] = [
    "drive",
    "sensor",
    "actuator",
    "limits",
    "controller",
    "reference",
];
/// Keys of `[drive]` that are the bus's, not an axis's: sead has one heartbeat.
const BUS_WIDE_DRIVE_KEYS: [&str; 2] = ["master_node_id", "master_heartbeat_ms"];

/// SYNC (CiA 301): the one frame the whole bus shares.
const SYNC_ID: u32 = 0x080;

impl Checker<'_> {
    pub(super) fn axes(&self, raw: file::File) -> Result<Settings, ConfigError> {
        if raw.axis.is_empty() {
            let axis = self.axis_settings(&raw, SINGLE_AXIS_NAME.to_string())?;
            let settings = self.settings(&raw, vec![axis])?;
            self.every_bus_used(&settings)?;
            return Ok(settings);
        }
        if raw.axis.len() > MAX_AXES {
            return Err(self.invalid(
                "axis",
                raw.axis.len(),
                format!("at most {MAX_AXES} [[axis]] tables"),
            ));
        }
        let mut root: toml::Table = toml::from_str(self.text).map_err(|e| ConfigError::Syntax {
            line: None,
            message: e.message().to_string(),
        })?;
        root.remove("axis");
        let mut axes = Vec::with_capacity(raw.axis.len());
        for (i, table) in raw.axis.iter().enumerate() {
            let checker = Checker {
                axis: Some(i),
                ..*self
            };
            let name = checker.axis_name(i, table)?;
            let merged = checker
                .merged(&root, table)
                .map_err(|e| ConfigError::for_axis(&name, e))?;
            let axis = checker
                .axis_settings(&merged, name.clone())
                .map_err(|e| ConfigError::for_axis(&name, e))?;
            axes.push(axis);
        }
        let mut settings = self.settings(&raw, axes)?;
        self.ethercat_axes(&raw, &mut settings)?;
        for (i, table) in raw.axis.iter().enumerate() {
            let checker = Checker {
                axis: Some(i),
                ..*self
            };
            let bus = checker
                .axis_bus(&settings.buses, table)
                .map_err(|e| ConfigError::for_axis(&settings.axes[i].name, e))?;
            settings.axes[i].bus = bus;
        }
        self.every_bus_used(&settings)?;
        self.group_fits(&settings)?;
        Ok(settings)
    }

    /// A bus without an axis is a mistake in the file (an axis named the wrong bus).
    fn every_bus_used(&self, s: &Settings) -> Result<(), ConfigError> {
        match (0..s.buses.len()).find(|&b| s.axes_on(b).next().is_none()) {
            Some(b) => Err(self.invalid(
                "bus.name",
                &s.buses[b].name,
                "no [[axis]] is on this bus (bus = \"NAME\" in an [[axis]])",
            )),
            None => Ok(()),
        }
    }

    fn axis_name(&self, i: usize, t: &toml::Table) -> Result<String, ConfigError> {
        match t.get("name") {
            Some(toml::Value::String(n))
                if !n.is_empty()
                    && n.len() <= 32
                    && n.bytes()
                        .all(|c| c.is_ascii_alphanumeric() || c == b'_' || c == b'-') =>
            {
                Ok(n.clone())
            }
            Some(v) => Err(self.invalid(
                "axis.name",
                v,
                "must be 1 to 32 letters, digits, '_' or '-'",
            )),
            None => Err(self.invalid(
                "axis.name",
                format!("(missing in [[axis]] number {})", i + 1),
                "every [[axis]] needs a name",
            )),
        }
    }

    /// The top-level tables with this axis' keys over them, read as a whole file.
    fn merged(&self, root: &toml::Table, axis: &toml::Table) -> Result<file::File, ConfigError> {
        let mut merged = root.clone();
        for (key, value) in axis {
            match (key.as_str(), value) {
                ("name" | "bus", _) => {}
                // The axis' SubDevice: read by `ethercat_axes`.
                (k, _) if file::ETHERCAT_AXIS_KEYS.contains(&k) => {}
                ("node_id", v) => set(&mut merged, "drive", "node_id", v.clone()),
                ("sensor_frame_id", v) => set(&mut merged, "sensor", "frame_id", v.clone()),
                (table, toml::Value::Table(keys)) if AXIS_TABLES.contains(&table) => {
                    for (k, v) in keys {
                        if table == "drive" && BUS_WIDE_DRIVE_KEYS.contains(&k.as_str()) {
                            return Err(ConfigError::Syntax {
                                line: self.line_of(&format!("{table}.{k}")),
                                message: format!(
                                    "drive.{k} is the bus's (sead has one heartbeat): set it in the top-level [drive], not in an [[axis]]"
                                ),
                            });
                        }
                        set(&mut merged, table, k, v.clone());
                    }
                }
                (other, _) => {
                    return Err(ConfigError::Syntax {
                        line: None,
                        message: format!(
                            "unknown key `{other}` in [[axis]]: expected name, bus, node_id, sensor_frame_id, ethercat_position, ethercat_alias or one of the tables {AXIS_TABLES:?}"
                        ),
                    });
                }
            }
        }
        toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Syntax {
                line: None,
                message: e.message().to_string(),
            })
    }

    /// Across axes: unique names, node ids and sensor frames, no two users of one COB-ID (the master's
    /// heartbeat and SYNC included; CAN only: EtherCAT's SubDevices are checked by `ethercat_axes`).
    fn group_fits(&self, s: &Settings) -> Result<(), ConfigError> {
        for (i, a) in s.axes.iter().enumerate() {
            if let Some(b) = s.axes[..i].iter().find(|b| b.name == a.name) {
                return Err(self.invalid(
                    "axis.name",
                    &a.name,
                    format!("duplicate: {} is named twice", b.name),
                ));
            }
        }
        if matches!(s.bus, BusSettings::Ethercat(_)) {
            return Ok(());
        }
        // Every COB-ID on each bus and who uses it (the same node id on two buses is two drives).
        for bus in 0..s.buses.len() {
            self.cob_ids_unique(s, bus)?;
        }
        Ok(())
    }

    /// No two users of one COB-ID on bus `bus` (its SYNC and sead's heartbeat included).
    fn cob_ids_unique(&self, s: &Settings, bus: usize) -> Result<(), ConfigError> {
        let master = s.first().drive.master_node_id;
        let mut ids: Vec<(u32, String)> = vec![
            (SYNC_ID, "the SYNC".into()),
            (
                0x700 + u32::from(master),
                format!("sead's own heartbeat (drive.master_node_id = {master})"),
            ),
        ];
        for a in s.axes_on(bus).map(|i| &s.axes[i]) {
            let n = u32::from(a.drive.node_id);
            for (base, what) in [
                (0x080, "EMCY"),
                (0x180, "TPDO1"),
                (0x200, "RPDO1"),
                (0x580, "SDO response"),
                (0x600, "SDO request"),
                (0x700, "heartbeat"),
            ] {
                ids.push((
                    base + n,
                    format!("axis {}'s drive {what} (node id {n})", a.name),
                ));
            }
            ids.push((
                a.sensor.params.can_id,
                format!("axis {}'s sensor frame", a.name),
            ));
        }
        let on = if s.buses.len() > 1 {
            format!(" on bus {}", s.buses[bus].name)
        } else {
            String::new()
        };
        for (i, (id, who)) in ids.iter().enumerate() {
            if let Some((_, first)) = ids[..i].iter().find(|(other, _)| other == id) {
                let axis = s
                    .axes
                    .iter()
                    .position(|a| who.starts_with(&format!("axis {}'", a.name)));
                let key = if who.contains("sensor frame") {
                    "sensor.frame_id"
                } else {
                    "drive.node_id"
                };
                let checker = Checker { axis, ..*self };
                let e = checker.invalid(
                    key,
                    format!("0x{id:03X}"),
                    format!("COB-ID collision: {who} is also {first}{on}"),
                );
                return Err(match axis {
                    Some(a) => ConfigError::for_axis(&s.axes[a].name, e),
                    None => e,
                });
            }
        }
        Ok(())
    }
}

fn set(root: &mut toml::Table, table: &str, key: &str, value: toml::Value) {
    let entry = root
        .entry(table.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let toml::Value::Table(t) = entry {
        t.insert(key.to_string(), value);
    }
}
