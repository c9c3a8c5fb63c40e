//! Service side (recorder thread; not the 1 kHz loop). The raw frames of an MCAP recording, as the loop's
//! transports tapped them (`io::frame_tap`): their topics, JSON messages and JSON Schemas. One channel per
//! CAN bus (`/sead/can<N>/frames`, N in `[[bus]]` order: every frame both ways, SYNCs included, and the
//! interface's error events) and one for EtherCAT (`/sead/ethercat/process_data`: each drive's outputs as
//! written into the image and its inputs as they came back, with the exchange's working counter and DC
//! system time). Data bytes are lowercase hex, as candump prints them.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::io::can::{BusEvent, CanErrorKind, CanFrame};
use crate::io::frame_tap::{TappedFrame, Wire};

pub const CAN_FRAME_SCHEMA: &str = "sead.CanFrame";
pub const PROCESS_DATA_SCHEMA: &str = "sead.ProcessData";
pub const PROCESS_DATA_TOPIC: &str = "/sead/ethercat/process_data";

/// The frames topic of CAN bus `bus` (its index in `[[bus]]` order).
pub fn can_frames_topic(bus: u8) -> String {
    format!("/sead/can{bus}/frames")
}

/// One CAN frame or interface event.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CanFrameMessage {
    pub cycle: u64,
    /// Loop time (s) when the loop sent or read it.
    pub t_s: f64,
    pub mono_ns: u64,
    /// Kernel receive stamp (received frames on SocketCAN: CLOCK_REALTIME ns).
    pub stamp_ns: Option<u64>,
    pub bus: u8,
    /// "tx" or "rx".
    pub dir: String,
    /// The identifier (`None` for an error event).
    pub id: Option<u32>,
    pub extended: bool,
    /// Data bytes, hex.
    pub data: String,
    /// The error the interface reported (an error event), e.g. "bus-off".
    pub error: Option<String>,
}

impl CanFrameMessage {
    /// The bus event it records (`None` for a message no tap wrote: bad hex, an id out of range, an
    /// unknown error name).
    pub fn event(&self) -> Option<BusEvent> {
        if let Some(name) = &self.error {
            return CanErrorKind::ALL
                .into_iter()
                .find(|&k| k.name() == name)
                .map(BusEvent::Error);
        }
        let data = unhex(&self.data)?;
        let frame = match (self.id?, self.extended) {
            (id, true) => CanFrame::new_extended(id, &data),
            (id, false) => CanFrame::new(id, &data),
        };
        frame.ok().map(BusEvent::Frame)
    }
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

/// One drive's process data of one exchange.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ProcessDataMessage {
    pub cycle: u64,
    pub t_s: f64,
    pub mono_ns: u64,
    pub axis: u8,
    /// "tx" (outputs) or "rx" (inputs).
    pub dir: String,
    pub data: String,
    /// The exchange's working counter (inputs).
    pub working_counter: Option<u16>,
    /// The exchange's DC system time, ns since 2000-01-01 (inputs).
    pub dc_system_time_ns: Option<u64>,
}

/// A tapped frame as its message: the CAN one or the process-data one. On the control socket (after
/// `subscribe-frames`) each frame is one line of this, tagged: `{"can":{...}}` or `{"process_data":{...}}`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum FrameMessage {
    Can(CanFrameMessage),
    ProcessData(ProcessDataMessage),
}

impl FrameMessage {
    /// `origin_ns`: the monotonic time of the loop's time 0.
    pub fn of(f: &TappedFrame, origin_ns: u64) -> Self {
        let t_s = f.mono_ns.saturating_sub(origin_ns) as f64 * 1e-9;
        let dir = f.direction.name().to_string();
        let can = |id, extended, data: &[u8], error: Option<CanErrorKind>| CanFrameMessage {
            cycle: f.cycle,
            t_s,
            mono_ns: f.mono_ns,
            stamp_ns: f.stamp_ns,
            bus: f.bus,
            dir: dir.clone(),
            id,
            extended,
            data: hex(data),
            error: error.map(|e| e.name().to_string()),
        };
        match f.wire {
            Wire::Can(c) => Self::Can(can(Some(c.id()), c.is_extended(), c.data(), None)),
            Wire::CanError(e) => Self::Can(can(None, false, &[], Some(e))),
            Wire::ProcessData(p) => Self::ProcessData(ProcessDataMessage {
                cycle: f.cycle,
                t_s,
                mono_ns: f.mono_ns,
                axis: p.axis,
                dir,
                data: hex(p.data()),
                working_counter: p.dc_system_time_ns.map(|_| p.working_counter),
                dc_system_time_ns: p.dc_system_time_ns,
            }),
        }
    }
}

pub fn hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(2 * bytes.len());
    for b in bytes {
        let _ = write!(s, "{b:02x}");
    }
    s
}

fn common(
    title: &str,
    description: &str,
    extra: serde_json::Value,
) -> serde_json::Map<String, serde_json::Value> {
    let int = |d: &str| serde_json::json!({"type": "integer", "description": d});
    let mut props = serde_json::json!({
        "cycle": int("the loop cycle the frame belongs to"),
        "t_s": {"type": "number", "description": "loop time (s) when the loop sent or read it"},
        "mono_ns": int("CLOCK_MONOTONIC (ns) when the loop sent or read it"),
        "dir": {"type": "string", "enum": ["tx", "rx"], "description": "tx: sent by sead; rx: received"},
        "data": {"type": "string", "description": "data bytes, lowercase hex"},
    });
    if let (Some(p), serde_json::Value::Object(e)) = (props.as_object_mut(), extra) {
        p.extend(e);
    }
    let mut m = serde_json::Map::new();
    m.insert("title".into(), title.into());
    m.insert("description".into(), description.into());
    m.insert("type".into(), "object".into());
    m.insert("properties".into(), props);
    m
}

pub fn can_frame_schema() -> serde_json::Value {
    let opt_int = |d: &str| serde_json::json!({"type": ["integer", "null"], "description": d});
    serde_json::Value::Object(common(
        CAN_FRAME_SCHEMA,
        "one CAN frame sent or received by sead's loop, or an error event of the interface",
        serde_json::json!({
            "stamp_ns": opt_int("kernel receive stamp (SocketCAN: CLOCK_REALTIME ns)"),
            "bus": {"type": "integer", "description": "bus index ([[bus]] order)"},
            "id": opt_int("CAN identifier; null for an error event"),
            "extended": {"type": "boolean", "description": "29-bit identifier"},
            "error": {"type": ["string", "null"], "description": "the error event (e.g. bus-off)"},
        }),
    ))
}

pub fn process_data_schema() -> serde_json::Value {
    let opt_int = |d: &str| serde_json::json!({"type": ["integer", "null"], "description": d});
    serde_json::Value::Object(common(
        PROCESS_DATA_SCHEMA,
        "one EtherCAT drive's process data of one exchange: tx = outputs, rx = inputs",
        serde_json::json!({
            "axis": {"type": "integer", "description": "axis index"},
            "working_counter": opt_int("the exchange's working counter (inputs)"),
            "dc_system_time_ns": opt_int("the exchange's DC system time, ns since 2000 (inputs)"),
        }),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::can::CanFrame;
    use crate::io::frame_tap::{Direction, ProcessData};

    fn tapped(wire: Wire, direction: Direction) -> TappedFrame {
        TappedFrame {
            cycle: 12,
            mono_ns: 5_002_000_000,
            stamp_ns: Some(77),
            bus: 1,
            direction,
            wire,
        }
    }

    #[test]
    fn a_can_frame_keeps_its_id_bytes_direction_and_times() {
        let f = CanFrame::new(0x181, &[0x37, 0x02, 0xff]).expect("frame");
        let FrameMessage::Can(m) =
            FrameMessage::of(&tapped(Wire::Can(f), Direction::Rx), 2e9 as u64)
        else {
            panic!("a CAN message")
        };
        assert_eq!(
            (m.cycle, m.bus, m.dir.as_str(), m.id, m.data.as_str()),
            (12, 1, "rx", Some(0x181), "3702ff")
        );
        assert!((m.t_s - 3.002).abs() < 1e-9, "{}", m.t_s);
        assert_eq!((m.stamp_ns, m.error), (Some(77), None));
    }

    #[test]
    fn a_message_gives_back_the_event_it_records() {
        let frame = CanFrame::new_extended(0x18FF_0001, &[0xde, 0xad]).expect("frame");
        for (wire, event) in [
            (Wire::Can(frame), BusEvent::Frame(frame)),
            (
                Wire::CanError(CanErrorKind::NoAck),
                BusEvent::Error(CanErrorKind::NoAck),
            ),
        ] {
            let FrameMessage::Can(m) = FrameMessage::of(&tapped(wire, Direction::Rx), 0) else {
                panic!("a CAN message")
            };
            assert_eq!(m.event(), Some(event));
        }
        for k in CanErrorKind::ALL {
            assert!(
                CanErrorKind::ALL
                    .iter()
                    .filter(|&&o| o.name() == k.name())
                    .count()
                    == 1
            );
        }
    }

    #[test]
    fn an_error_event_has_no_id_and_names_the_error() {
        let w = Wire::CanError(CanErrorKind::BusOff);
        let FrameMessage::Can(m) = FrameMessage::of(&tapped(w, Direction::Rx), 0) else {
            panic!("a CAN message")
        };
        assert_eq!((m.id, m.error.as_deref()), (None, Some("bus-off")));
    }

    #[test]
    fn process_data_inputs_carry_the_working_counter_and_dc_time_outputs_do_not() {
        let inputs = ProcessData::new(3, &[1, 0xa0], 18, Some(123));
        let FrameMessage::ProcessData(m) =
            FrameMessage::of(&tapped(Wire::ProcessData(inputs), Direction::Rx), 0)
        else {
            panic!("process data")
        };
        assert_eq!(
            (
                m.axis,
                m.data.as_str(),
                m.working_counter,
                m.dc_system_time_ns
            ),
            (3, "01a0", Some(18), Some(123))
        );
        let outputs = ProcessData::new(3, &[0x0f, 0], 0, None);
        let FrameMessage::ProcessData(m) =
            FrameMessage::of(&tapped(Wire::ProcessData(outputs), Direction::Tx), 0)
        else {
            panic!("process data")
        };
        assert_eq!((m.dir.as_str(), m.working_counter), ("tx", None));
    }

    #[test]
    fn the_schemas_name_every_field_the_messages_have() {
        let f = CanFrame::new(0x80, &[]).expect("frame");
        let FrameMessage::Can(can) = FrameMessage::of(&tapped(Wire::Can(f), Direction::Tx), 0)
        else {
            panic!()
        };
        let pd = ProcessData::new(0, &[1], 3, Some(1));
        let FrameMessage::ProcessData(pd) =
            FrameMessage::of(&tapped(Wire::ProcessData(pd), Direction::Rx), 0)
        else {
            panic!()
        };
        for (schema, msg) in [
            (
                can_frame_schema(),
                serde_json::to_value(&can).expect("json"),
            ),
            (
                process_data_schema(),
                serde_json::to_value(&pd).expect("json"),
            ),
        ] {
            let props = schema["properties"].as_object().expect("properties");
            let fields = msg.as_object().expect("object");
            let mut a: Vec<_> = props.keys().collect();
            let mut b: Vec<_> = fields.keys().collect();
            a.sort();
            b.sort();
            assert_eq!(a, b);
        }
    }
}
