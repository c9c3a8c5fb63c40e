//! Service side. The daemon's `status` as sead fills it: the wire crate's shapes (`sead_wire::Status`)
//! with sead's own gain keys and latency percentiles in them (the same JSON; the tests below hold that).
//! Read by the control socket (`service::protocol`, `service::server`) and by MCAP recordings
//! (`service::mcap_messages`) alike, so neither imports the other.

use crate::rt::histogram::Percentiles;
use crate::service::config::GainKeys;

pub use sead_wire::LeaseView;

/// Everything `status` reports.
pub type Status = sead_wire::Status<GainKeys, Percentiles>;

/// One axis in `status`.
pub type AxisView = sead_wire::AxisView<GainKeys>;

/// sead's gain keys as the wire crate's (a `gains` request's body; same fields).
pub fn wire_keys(k: &GainKeys) -> sead_wire::GainKeys {
    sead_wire::GainKeys {
        wc: k.wc,
        wo: k.wo,
        alpha0: k.alpha0,
        kp: k.kp,
        ki: k.ki,
        kd: k.kd,
    }
}

/// The wire crate's gain keys as sead's (what the loop applies).
pub fn gain_keys(k: &sead_wire::GainKeys) -> GainKeys {
    GainKeys {
        wc: k.wc,
        wo: k.wo,
        alpha0: k.alpha0,
        kp: k.kp,
        ki: k.ki,
        kd: k.kd,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// sead's gain keys and percentiles write what the wire crate's write, and read what it reads: a status
    /// sead fills is the wire's status, byte for byte (tests/data/wire/replies.jsonl, a568a54's bytes).
    #[test]
    fn seads_status_is_the_wire_status_byte_for_byte() {
        let fixture = include_str!("../../tests/data/wire/replies.jsonl");
        for line in fixture.lines() {
            let ours: sead_wire::Reply<Status, GainKeys> = serde_json::from_str(line).expect(line);
            assert_eq!(serde_json::to_string(&ours).expect("json"), line);
            let wire: sead_wire::Reply = serde_json::from_str(line).expect(line);
            assert_eq!(
                serde_json::to_string(&wire).expect("json"),
                serde_json::to_string(&ours).expect("json")
            );
        }
        let keys = GainKeys {
            wc: Some(12.0),
            alpha0: Some(1e6),
            kd: Some(0.0),
            ..GainKeys::default()
        };
        assert_eq!(gain_keys(&wire_keys(&keys)), keys);
        assert_eq!(
            serde_json::to_string(&keys).expect("json"),
            serde_json::to_string(&wire_keys(&keys)).expect("json")
        );
        let p = Percentiles {
            p50: 1.5,
            p99: 2.0,
            p999: 3.25,
            max: 9.0,
        };
        let w = sead_wire::Percentiles {
            p50: 1.5,
            p99: 2.0,
            p999: 3.25,
            max: 9.0,
        };
        assert_eq!(
            serde_json::to_string(&p).expect("json"),
            serde_json::to_string(&w).expect("json")
        );
    }

    /// Both refuse a key no law has (`deny_unknown_fields` on either side).
    #[test]
    fn unknown_gain_keys_are_refused_by_both() {
        assert!(serde_json::from_str::<GainKeys>(r#"{"wc":1,"x":2}"#).is_err());
        assert!(serde_json::from_str::<sead_wire::GainKeys>(r#"{"wc":1,"x":2}"#).is_err());
    }
}
