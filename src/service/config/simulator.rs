//! Service side (start-up). The `[simulator]` table, for `bus.kind = "sim"` only: a fault schedule for the
//! embedded simulator, on one axis (`faults_axis`, default the first). `[simulator.faults]` is `sea-sim
//! run`'s `[faults]` (the same `FaultsConfig`, keys and validation), in simulated time. Refused on any other
//! bus: there it would inject nothing.

use super::check::Checker;
use super::{AxisSettings, BusSettings, ConfigError, file, locate};
use crate::sim::faults::FaultsConfig;

/// What the embedded simulator injects; nothing unless a `[simulator]` table says so.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SimulatorSettings {
    /// The index in `Settings::axes` of the axis whose simulated drive and sensor board get `faults`.
    pub faults_axis: usize,
    /// Checked by `FaultsConfig::validate` here; the simulator reads this form (`SimParams::faults`).
    pub faults: FaultsConfig,
}

impl Checker<'_> {
    pub(super) fn simulator(
        &self,
        table: Option<&file::Simulator>,
        bus: &BusSettings,
        axes: &[AxisSettings],
    ) -> Result<SimulatorSettings, ConfigError> {
        let Some(t) = table else {
            return Ok(SimulatorSettings::default());
        };
        let kinds = t.faults.kinds();
        if !matches!(bus, BusSettings::Sim { .. }) {
            let kind = match bus {
                BusSettings::SocketCan { .. } => "socketcan",
                BusSettings::Ethercat(_) => "ethercat",
                BusSettings::Sim { .. } => "sim",
            };
            let value = if kinds.is_empty() {
                "(no faults)".to_string()
            } else {
                kinds.join(", ")
            };
            return Err(ConfigError::Invalid {
                key: "simulator",
                value,
                problem: format!(
                    "a fault schedule for sead's embedded simulator, but bus.kind = \"{kind}\": the actuators are not it, so it would inject nothing (sea-sim takes its own [faults]; remove the [simulator] table, or set bus.kind = \"sim\")"
                ),
                line: locate::line_of_table(self.text, "simulator"),
            });
        }
        let faults_axis = match &t.faults_axis {
            None => 0,
            Some(name) => axes.iter().position(|a| &a.name == name).ok_or_else(|| {
                let names: Vec<&str> = axes.iter().map(|a| a.name.as_str()).collect();
                self.invalid(
                    "simulator.faults_axis",
                    name,
                    format!("no axis has this name (the axes: {})", names.join(", ")),
                )
            })?,
        };
        t.faults.validate().map_err(|e| ConfigError::Invalid {
            key: "simulator.faults",
            value: kinds.join(", "),
            problem: e.to_string(),
            line: locate::line_of_table(self.text, "simulator.faults")
                .or_else(|| locate::line_of_key(self.text, "simulator.faults")),
        })?;
        Ok(SimulatorSettings {
            faults_axis,
            faults: t.faults,
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::service::config::{BusSettings, Settings, SimulatorSettings};
    use crate::sim::faults::{DriveFaultConfig, DropConfig};

    const SIM: &str = include_str!("../../../config/sim.toml");
    const EXO: &str = include_str!("../../../config/exo-sim.toml");
    const VCAN: &str = include_str!("../../../config/vcan.toml");

    /// `config/sim.toml` with its commented `[simulator]` example switched on.
    fn sim_with_example() -> String {
        let at = SIM
            .find("\n# [simulator]\n")
            .expect("the example in sim.toml")
            + 1;
        let example: String = SIM[at..]
            .lines()
            .map(|l| format!("{}\n", l.strip_prefix("# ").unwrap_or(l)))
            .collect();
        format!("{}{example}", &SIM[..at])
    }

    fn error(text: &str) -> String {
        Settings::parse(text)
            .expect_err("config should be refused")
            .to_string()
    }

    #[test]
    fn the_documented_example_schedules_a_sensor_drop_on_the_one_axis() {
        assert_eq!(
            Settings::parse(SIM).expect("sim.toml").simulator,
            SimulatorSettings::default(),
            "sim.toml as shipped injects nothing"
        );
        let s = Settings::parse(&sim_with_example()).expect("the example");
        assert_eq!(s.simulator.faults_axis, 0);
        assert_eq!(
            s.simulator.faults.drop_sensor,
            Some(DropConfig {
                from_s: 8.0,
                to_s: Some(8.01),
                every: 1
            })
        );
        assert_eq!(s.simulator.faults.kinds(), ["drop_sensor"]);
    }

    #[test]
    fn faults_axis_names_an_axis_of_the_group() {
        let text = format!(
            "{EXO}\n[simulator]\nfaults_axis = \"knee_l\"\n[simulator.faults]\ndrive_fault = {{ at_s = 3.0 }}\n"
        );
        let s = Settings::parse(&text).expect("exo-sim.toml + [simulator]");
        assert_eq!(s.axes[s.simulator.faults_axis].name, "knee_l");
        assert_eq!(s.simulator.faults_axis, 2);
        assert_eq!(
            s.simulator.faults.drive_fault,
            Some(DriveFaultConfig {
                at_s: 3.0,
                code: 0x2310,
                duration_s: None
            })
        );
        // Without faults_axis: the first axis.
        let text = format!("{EXO}\n[simulator.faults]\nsto = {{ from_s = 1.0 }}\n");
        let s = Settings::parse(&text).expect("default axis");
        assert_eq!(s.simulator.faults_axis, 0);
        assert!(s.simulator.faults.sto.is_some());
    }

    #[test]
    fn a_fault_schedule_for_a_real_bus_is_refused_naming_the_table_and_the_bus() {
        let text = format!("{VCAN}\n[simulator.faults]\ndrop_sensor = {{ from_s = 8.0 }}\n");
        assert!(matches!(
            Settings::parse(VCAN).expect("vcan.toml").bus,
            BusSettings::SocketCan { .. }
        ));
        let e = error(&text);
        let line = text
            .lines()
            .position(|l| l == "[simulator.faults]")
            .expect("header")
            + 1;
        assert!(
            e.starts_with(&format!("line {line}: simulator = drop_sensor: ")),
            "{e}"
        );
        assert!(e.contains("bus.kind = \"socketcan\""), "{e}");
        assert!(e.contains("inject nothing"), "{e}");
        // Even without faults: the table itself means nothing there.
        let e = error(&format!("{VCAN}\n[simulator]\nfaults_axis = \"sea\"\n"));
        assert!(e.contains("simulator = (no faults)"), "{e}");
    }

    #[test]
    fn an_unknown_axis_is_refused_listing_the_axes() {
        let e = error(&format!("{EXO}\n[simulator]\nfaults_axis = \"elbow\"\n"));
        assert!(e.contains("simulator.faults_axis = elbow"), "{e}");
        assert!(
            e.contains("hip_l, hip_r, knee_l, knee_r, ankle_l, ankle_r"),
            "{e}"
        );
        // A file without [[axis]] has the one axis "sea".
        let e = error(&format!("{SIM}\n[simulator]\nfaults_axis = \"knee_l\"\n"));
        assert!(e.contains("(the axes: sea)"), "{e}");
    }

    #[test]
    fn unknown_keys_and_bad_schedules_are_refused() {
        let e = error(&format!("{SIM}\n[simulator]\nfault_axis = \"sea\"\n"));
        assert!(e.contains("unknown field `fault_axis`"), "{e}");
        let e = error(&format!(
            "{SIM}\n[simulator.faults]\ndrop_sensors = {{ from_s = 1.0 }}\n"
        ));
        assert!(e.contains("unknown field `drop_sensors`"), "{e}");
        let e = error(&format!(
            "{SIM}\n[simulator.faults]\ndrop_sensor = {{ from_s = 1.0, evry = 2 }}\n"
        ));
        assert!(e.contains("unknown field `evry`"), "{e}");
        // The simulator's own validation, named by the key.
        let text =
            format!("{SIM}\n[simulator.faults]\nheartbeat_loss = {{ from_s = 2.0, to_s = 1.0 }}\n");
        let e = error(&text);
        let line = text
            .lines()
            .position(|l| l == "[simulator.faults]")
            .expect("header")
            + 1;
        assert_eq!(
            e,
            format!(
                "line {line}: simulator.faults = heartbeat_loss: heartbeat_loss: the window ends before it starts"
            )
        );
    }
}
