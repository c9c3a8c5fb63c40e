//! Not real-time. sead's raw frames as the Foxglove face serves them, pure: the topics and JSON schemas
//! (sead's MCAP ones: `/sead/can<N>/frames`, `/sead/ethercat/process_data`, `sead.CanFrame`,
//! `sead.ProcessData`; a copy of sead's `service::mcap_frames`, checked against sead's frame lines here and
//! by scripts/bridge-tests.sh), the frame line split into its channel and message, and [`FrameDemand`]:
//! who is subscribed to a frame channel, so that the bridge asks sead for frames only while someone is.

use std::collections::HashSet;

use serde::Deserialize;

pub const CAN_FRAME_SCHEMA_NAME: &str = "sead.CanFrame";
pub const PROCESS_DATA_SCHEMA_NAME: &str = "sead.ProcessData";
pub const PROCESS_DATA_TOPIC: &str = "/sead/ethercat/process_data";

/// JSON schema of a CAN frame message (sead's `can_frame_schema()`).
pub const CAN_FRAME_SCHEMA: &str = r#"{"title":"sead.CanFrame","description":"one CAN frame sent or received by sead's loop, or an error event of the interface","type":"object","properties":{
"cycle":{"type":"integer","description":"the loop cycle the frame belongs to"},
"t_s":{"type":"number","description":"loop time (s) when the loop sent or read it"},
"mono_ns":{"type":"integer","description":"CLOCK_MONOTONIC (ns) when the loop sent or read it"},
"dir":{"type":"string","enum":["tx","rx"],"description":"tx: sent by sead; rx: received"},
"data":{"type":"string","description":"data bytes, lowercase hex"},
"stamp_ns":{"type":["integer","null"],"description":"kernel receive stamp (SocketCAN: CLOCK_REALTIME ns)"},
"bus":{"type":"integer","description":"bus index ([[bus]] order)"},
"id":{"type":["integer","null"],"description":"CAN identifier; null for an error event"},
"extended":{"type":"boolean","description":"29-bit identifier"},
"error":{"type":["string","null"],"description":"the error event (e.g. bus-off)"}}}"#;

/// JSON schema of an EtherCAT process-data message (sead's `process_data_schema()`).
pub const PROCESS_DATA_SCHEMA: &str = r#"{"title":"sead.ProcessData","description":"one EtherCAT drive's process data of one exchange: tx = outputs, rx = inputs","type":"object","properties":{
"cycle":{"type":"integer","description":"the loop cycle the frame belongs to"},
"t_s":{"type":"number","description":"loop time (s) when the loop sent or read it"},
"mono_ns":{"type":"integer","description":"CLOCK_MONOTONIC (ns) when the loop sent or read it"},
"dir":{"type":"string","enum":["tx","rx"],"description":"tx: sent by sead; rx: received"},
"data":{"type":"string","description":"data bytes, lowercase hex"},
"axis":{"type":"integer","description":"axis index"},
"working_counter":{"type":["integer","null"],"description":"the exchange's working counter (inputs)"},
"dc_system_time_ns":{"type":["integer","null"],"description":"the exchange's DC system time, ns since 2000 (inputs)"}}}"#;

/// The frames topic of CAN bus `bus` (its index in sead's `[[bus]]` order).
pub fn can_frames_topic(bus: u8) -> String {
    format!("/sead/can{bus}/frames")
}

/// A topic the bridge serves sead's frames on (subscribing to one asks sead for frames).
pub fn is_frame_topic(topic: &str) -> bool {
    topic == PROCESS_DATA_TOPIC
        || topic
            .strip_prefix("/sead/can")
            .and_then(|t| t.strip_suffix("/frames"))
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// One frame line of sead's `subscribe-frames`, split: where it goes and its message (the inner object,
/// forwarded as sead wrote it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameLine<'a> {
    Can { bus: u8, message: &'a str },
    ProcessData { message: &'a str },
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("not a frame line of sead ({why}): {line}")]
pub struct FrameLineError {
    why: String,
    line: String,
}

#[derive(Deserialize)]
struct CanHead {
    bus: u8,
}

#[derive(Deserialize)]
struct ProcessDataHead {
    #[allow(dead_code)] // read only to check the message is one
    axis: u8,
}

impl<'a> FrameLine<'a> {
    /// sead writes each line as compact JSON, `{"can":{...}}` or `{"process_data":{...}}`
    /// (docs/control-socket.md): the message is the text between the tag and the closing brace, read
    /// once to check it and to learn its bus.
    pub fn parse(line: &'a str) -> Result<Self, FrameLineError> {
        let inner = |tag: &str| {
            line.strip_prefix(tag)
                .and_then(|rest| rest.strip_suffix('}'))
        };
        let error = |why: String| FrameLineError {
            why,
            line: line.to_string(),
        };
        if let Some(message) = inner(r#"{"can":"#) {
            let head: CanHead = serde_json::from_str(message).map_err(|e| error(e.to_string()))?;
            Ok(Self::Can {
                bus: head.bus,
                message,
            })
        } else if let Some(message) = inner(r#"{"process_data":"#) {
            serde_json::from_str::<ProcessDataHead>(message).map_err(|e| error(e.to_string()))?;
            Ok(Self::ProcessData { message })
        } else {
            Err(error("neither can nor process_data".into()))
        }
    }

    pub fn message(&self) -> &'a str {
        match *self {
            Self::Can { message, .. } | Self::ProcessData { message } => message,
        }
    }
}

/// What a subscription change does to the frames connection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Change {
    /// The first subscriber: open it.
    Open,
    /// The last one left: close it.
    Close,
    Unchanged,
}

/// The Foxglove clients' subscriptions to frame channels, by (client id, channel id).
#[derive(Clone, Debug, Default)]
pub struct FrameDemand {
    subscriptions: HashSet<(u32, u64)>,
}

impl FrameDemand {
    pub fn subscribe(&mut self, client: u32, channel: u64) -> Change {
        let was = self.wanted();
        self.subscriptions.insert((client, channel));
        if was { Change::Unchanged } else { Change::Open }
    }

    /// An unsubscription, or a subscriber's disconnect (the server reports each channel it had).
    pub fn unsubscribe(&mut self, client: u32, channel: u64) -> Change {
        if self.subscriptions.remove(&(client, channel)) && !self.wanted() {
            Change::Close
        } else {
            Change::Unchanged
        }
    }

    /// Someone wants frames.
    pub fn wanted(&self) -> bool {
        !self.subscriptions.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;

    /// Lines as sead wrote them (`subscribe-frames` on config/sim.toml: a SYNC sent, the sensor board's
    /// 0x120 received with its stamp); the process-data line in `ProcessDataMessage`'s field order.
    const SYNC: &str = r#"{"can":{"cycle":3105,"t_s":3.109023268,"mono_ns":2387616118618,"stamp_ns":null,"bus":0,"dir":"tx","id":128,"extended":false,"data":"","error":null}}"#;
    const SENSOR: &str = r#"{"can":{"cycle":3105,"t_s":3.1090254620000004,"mono_ns":2387616120812,"stamp_ns":3106000000,"bus":2,"dir":"rx","id":288,"extended":false,"data":"fbfdffffe0f77f21","error":null}}"#;
    const PROCESS_DATA: &str = r#"{"process_data":{"cycle":12,"t_s":0.012,"mono_ns":5002000000,"axis":3,"dir":"rx","data":"01a0","working_counter":18,"dc_system_time_ns":123}}"#;

    fn keys(json: &str) -> BTreeSet<String> {
        let v: serde_json::Value = serde_json::from_str(json).expect("json");
        v.as_object().expect("object").keys().cloned().collect()
    }

    fn properties(schema: &str) -> BTreeSet<String> {
        let v: serde_json::Value = serde_json::from_str(schema).expect("schema json");
        v["properties"]
            .as_object()
            .expect("properties")
            .keys()
            .cloned()
            .collect()
    }

    #[test]
    fn the_schemas_name_exactly_the_fields_of_seads_frame_lines() {
        let sync = FrameLine::parse(SYNC).expect("can line");
        assert_eq!(properties(CAN_FRAME_SCHEMA), keys(sync.message()));
        let pd = FrameLine::parse(PROCESS_DATA).expect("process data line");
        assert_eq!(properties(PROCESS_DATA_SCHEMA), keys(pd.message()));
        for (schema, title) in [
            (CAN_FRAME_SCHEMA, CAN_FRAME_SCHEMA_NAME),
            (PROCESS_DATA_SCHEMA, PROCESS_DATA_SCHEMA_NAME),
        ] {
            let v: serde_json::Value = serde_json::from_str(schema).expect("schema");
            assert_eq!(v["title"], title);
        }
    }

    #[test]
    fn a_line_splits_into_its_bus_and_the_message_sead_wrote() {
        let expect_inner = |line: &str, tag: &str| line[tag.len()..line.len() - 1].to_string();
        assert_eq!(
            FrameLine::parse(SENSOR),
            Ok(FrameLine::Can {
                bus: 2,
                message: &expect_inner(SENSOR, r#"{"can":"#)
            })
        );
        let FrameLine::Can { bus: 0, message } = FrameLine::parse(SYNC).expect("sync") else {
            panic!("bus 0's CAN line")
        };
        let v: serde_json::Value = serde_json::from_str(message).expect("message json");
        assert_eq!(
            (v["id"].as_u64(), v["dir"].as_str()),
            (Some(128), Some("tx"))
        );
        assert!(matches!(
            FrameLine::parse(PROCESS_DATA),
            Ok(FrameLine::ProcessData { message }) if message.starts_with(r#"{"cycle":12,"#)
        ));
    }

    #[test]
    fn what_is_not_a_frame_line_is_refused() {
        for line in [
            r#"{"ok":true}"#,
            r#"{"can":{"cycle":1}}"#,
            r#"{"can":{"bus":0}"#,
            r#"{"can":{"bus":300}}"#,
            r#"{"process_data":{"cycle":1}}"#,
            "",
        ] {
            assert!(FrameLine::parse(line).is_err(), "{line}");
        }
    }

    #[test]
    fn frame_topics_are_the_can_buses_and_process_data_only() {
        assert!(is_frame_topic(&can_frames_topic(0)));
        assert!(is_frame_topic("/sead/can12/frames"));
        assert!(is_frame_topic(PROCESS_DATA_TOPIC));
        for t in [
            "/sead/can/frames",
            "/sead/canx/frames",
            "/sead/can0/frames/x",
            "/sead/axis0/telemetry",
            "/sead/status",
            "/sead/events",
        ] {
            assert!(!is_frame_topic(t), "{t}");
        }
    }

    #[test]
    fn the_first_subscriber_opens_and_the_last_one_closes() {
        let mut d = FrameDemand::default();
        assert!(!d.wanted());
        assert_eq!(d.subscribe(1, 10), Change::Open);
        assert_eq!(d.subscribe(2, 10), Change::Unchanged);
        assert_eq!(d.subscribe(1, 11), Change::Unchanged);
        assert_eq!(d.unsubscribe(1, 10), Change::Unchanged);
        assert_eq!(
            d.unsubscribe(2, 10),
            Change::Unchanged,
            "client 1 still on 11"
        );
        assert!(d.wanted());
        assert_eq!(d.unsubscribe(1, 11), Change::Close);
        assert!(!d.wanted());
        // An unsubscription never subscribed (or reported twice) changes nothing.
        assert_eq!(d.unsubscribe(1, 11), Change::Unchanged);
        assert_eq!(d.unsubscribe(7, 3), Change::Unchanged);
        assert_eq!(d.subscribe(3, 10), Change::Open, "asked again: open again");
        // The same subscription reported twice needs one unsubscription.
        assert_eq!(d.subscribe(3, 10), Change::Unchanged);
        assert_eq!(d.unsubscribe(3, 10), Change::Close);
    }
}
