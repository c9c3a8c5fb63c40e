//! Service side. The loop's telemetry sample as the wire crate's records: the socket's telemetry line
//! (and from it a CSV row) and the MCAP telemetry message. The values are copied by name from the wire
//! crate's one list (`sead_wire::telemetry_values!`): a value added there is a field of the loop's
//! `Sample` of the same name, and nothing here changes.

use sead_wire::{TelemetryLine, TelemetryMessage};

use crate::rt::channels::Sample;
use crate::rt::supervisor::State;

macro_rules! conversions {
    (
        first { $($f:ident: $ft:ty, $fu:literal, $fd:literal;)* }
        added { $($a:ident: $at:ty, $au:literal, $ad:literal;)* }
    ) => {
        /// One telemetry line of a sample of the axis named `axis`.
        pub fn line(s: &Sample, axis: &str) -> TelemetryLine {
            TelemetryLine {
                axis: axis.to_string(),
                axis_index: s.axis.index(),
                cycle: s.cycle,
                t_s: s.t_s,
                $($f: s.$f,)*
                $($a: s.$a,)*
                state: s.state.name().to_string(),
                fault: s.state.fault().map(|f| f.name().to_string()),
                mode: s.mode.name().to_string(),
                wake_latency_us: s.wake_latency_ns as f64 / 1e3,
                compute_us: s.compute_ns as f64 / 1e3,
            }
        }

        /// One MCAP telemetry message: every field of the sample.
        pub fn message(s: &Sample) -> TelemetryMessage<'static> {
            TelemetryMessage {
                axis: s.axis.index() as u8,
                cycle: s.cycle,
                t_s: s.t_s,
                $($f: s.$f,)*
                $($a: s.$a,)*
                state: s.state.name(),
                fault: s.state.fault().map(|f| f.name()),
                drive_off: matches!(s.state, State::Fault { drive_off: true, .. }),
                mode: s.mode.name(),
                wake_latency_ns: s.wake_latency_ns,
                compute_ns: s.compute_ns,
                sensor_fresh: s.sensor_fresh,
                at_limit: s.at_limit,
                voltage_enabled: s.voltage_enabled,
            }
        }
    };
}

sead_wire::telemetry_values!(conversions);

/// One CSV row of a sample (`sead_wire::CSV_HEADER`'s columns).
pub fn write_csv_row(w: &mut impl std::io::Write, s: &Sample) -> std::io::Result<()> {
    line(s, "").write_csv(w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ModeKind;
    use crate::io::actuator::Axis;
    use crate::rt::supervisor::Fault;

    /// The samples tests/data/wire was captured from (a568a54's `server::telemetry_line`,
    /// `TelemetryMessage::of` and `recorder::write_row`).
    fn samples() -> [(Sample, &'static str); 3] {
        [
            (
                Sample {
                    axis: Axis::FIRST,
                    cycle: 12476,
                    t_s: 12.476,
                    ref_n: 19.9,
                    force_n: 19.812345678901234,
                    cmd_nm: 0.012,
                    d_hat: -0.5,
                    alpha_hat: 1.2e6,
                    force_rate_hat: -42.5,
                    state: State::Enabled,
                    mode: ModeKind::Tracking,
                    wake_latency_ns: 49_213,
                    compute_ns: 10_801,
                    sensor_fresh: true,
                    at_limit: false,
                    voltage_enabled: true,
                    ..Sample::IDLE
                },
                "sea",
            ),
            (
                Sample {
                    axis: Axis::new(1).expect("axis 1"),
                    cycle: 3,
                    t_s: 0.003,
                    ref_n: 0.0,
                    force_n: 1.25,
                    cmd_nm: -0.0,
                    d_hat: f64::NAN,
                    alpha_hat: 1e-300,
                    force_rate_hat: f64::INFINITY,
                    state: State::Fault {
                        cause: Fault::SensorStale,
                        drive_off: true,
                    },
                    mode: ModeKind::Impedance,
                    wake_latency_ns: 12_345,
                    compute_ns: 2_500,
                    sensor_fresh: false,
                    at_limit: true,
                    voltage_enabled: false,
                    ..Sample::IDLE
                },
                "knee_l",
            ),
            (Sample::IDLE, "sea"),
        ]
    }

    #[test]
    fn lines_messages_and_rows_are_the_bytes_of_before() {
        let lines = include_str!("../../tests/data/wire/telemetry_lines.jsonl");
        let messages = include_str!("../../tests/data/wire/mcap_telemetry.jsonl");
        let csv = include_str!("../../tests/data/wire/recording.csv");
        use sead_wire::compat::{csv_as_of, json_as_of};
        let mut rows = csv.lines();
        let header = rows.next().expect("header");
        assert_eq!(csv_as_of(header, sead_wire::CSV_HEADER), header);
        for (((s, name), l), (m, r)) in samples()
            .iter()
            .zip(lines.lines())
            .zip(messages.lines().zip(rows))
        {
            // Values added to the wire list since the capture aside (`sead_wire::compat`).
            let json = serde_json::to_string(&line(s, name)).expect("json");
            assert_eq!(json_as_of(l, &json), l);
            let json = serde_json::to_string(&message(s)).expect("json");
            assert_eq!(json_as_of(m, &json), m);
            let mut row = Vec::new();
            write_csv_row(&mut row, s).expect("row");
            let row = String::from_utf8(row).expect("utf8");
            assert_eq!(csv_as_of(header, row.trim_end()), r);
        }
    }
}
