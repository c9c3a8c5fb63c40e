//! Property tests for the bus codecs: every encoder round-trips through its decoder, and no decoder (nor the
//! master or the SDO client) panics on arbitrary frames. Deterministic: fixed RNG seed.

use sead_test_support::bus as bus_support;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

use sead::io::can::{BusEvent, CanErrorKind, CanFrame, Outbox, candump};
use sead::io::canopen::emcy::Emcy;
use sead::io::canopen::master::{DriveConfig, DriveMaster};
use sead::io::canopen::nmt::{
    NmtCommand, NmtState, NmtTarget, decode_heartbeat, decode_nmt, encode_heartbeat, encode_nmt,
};
use sead::io::canopen::pdo::{Rpdo1, Tpdo1};
use sead::io::canopen::sdo::{
    Expedited, Initiate, ObjAddr, SdoAbort, SdoRequest, SdoResponse, Segment,
};
use sead::io::canopen::sdo_client::SdoClient;
use sead::io::canopen::{NodeId, classify};
use sead::io::cia402::{Cia402State, Command};
use sead::io::cia402::{per_mille_to_torque, torque_to_per_mille};
use sead::io::sensor::{RawSample, SHIPPED_DBC, SensorDecoder, SensorLayout};

fn config() -> Config {
    Config {
        cases: 512,
        rng_seed: RngSeed::Fixed(0x5EAD),
        failure_persistence: None,
        ..Config::default()
    }
}

fn any_frame() -> impl Strategy<Value = CanFrame> {
    (
        any::<bool>(),
        any::<u32>(),
        proptest::collection::vec(any::<u8>(), 0..=8),
    )
        .prop_map(|(ext, id, data)| {
            if ext {
                CanFrame::new_extended(id & 0x1FFF_FFFF, &data).unwrap()
            } else {
                CanFrame::new(id & 0x7FF, &data).unwrap()
            }
        })
}

fn any_error_kind() -> impl Strategy<Value = CanErrorKind> {
    prop_oneof![
        Just(CanErrorKind::BusOff),
        Just(CanErrorKind::ErrorPassive),
        Just(CanErrorKind::ErrorWarning),
        Just(CanErrorKind::LostArbitration),
        Just(CanErrorKind::NoAck),
        Just(CanErrorKind::Protocol),
        Just(CanErrorKind::ControllerRestarted),
        Just(CanErrorKind::Other),
    ]
}

fn any_event() -> impl Strategy<Value = BusEvent> {
    prop_oneof![
        4 => any_frame().prop_map(BusEvent::Frame),
        1 => any_error_kind().prop_map(BusEvent::Error),
    ]
}

fn addr() -> impl Strategy<Value = ObjAddr> {
    (any::<u16>(), any::<u8>()).prop_map(|(i, s)| ObjAddr::new(i, s))
}

fn abort() -> impl Strategy<Value = SdoAbort> {
    any::<u32>().prop_map(SdoAbort::from_code)
}

fn initiate() -> impl Strategy<Value = Initiate> {
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 1..=4)
            .prop_map(|d| Initiate::Expedited(Expedited::new(&d).unwrap())),
        proptest::option::of(any::<u32>()).prop_map(|size| Initiate::Segmented { size }),
    ]
}

fn segment() -> impl Strategy<Value = Segment> {
    proptest::collection::vec(any::<u8>(), 0..=7).prop_map(|d| Segment::new(&d).unwrap())
}

fn request() -> impl Strategy<Value = SdoRequest> {
    prop_oneof![
        (addr(), initiate()).prop_map(|(addr, init)| SdoRequest::InitiateDownload { addr, init }),
        (any::<bool>(), segment(), any::<bool>())
            .prop_map(|(toggle, seg, last)| SdoRequest::DownloadSegment { toggle, seg, last }),
        addr().prop_map(|addr| SdoRequest::InitiateUpload { addr }),
        any::<bool>().prop_map(|toggle| SdoRequest::UploadSegment { toggle }),
        (addr(), abort()).prop_map(|(addr, abort)| SdoRequest::Abort { addr, abort }),
    ]
}

fn response() -> impl Strategy<Value = SdoResponse> {
    prop_oneof![
        addr().prop_map(|addr| SdoResponse::InitiateDownload { addr }),
        any::<bool>().prop_map(|toggle| SdoResponse::DownloadSegment { toggle }),
        (addr(), initiate()).prop_map(|(addr, init)| SdoResponse::InitiateUpload { addr, init }),
        (any::<bool>(), segment(), any::<bool>())
            .prop_map(|(toggle, seg, last)| SdoResponse::UploadSegment { toggle, seg, last }),
        (addr(), abort()).prop_map(|(addr, abort)| SdoResponse::Abort { addr, abort }),
    ]
}

fn node() -> impl Strategy<Value = NodeId> {
    (1u8..=127).prop_map(|n| NodeId::new(n).unwrap())
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn sdo_round_trips(req in request(), resp in response(), n in node()) {
        prop_assert_eq!(SdoRequest::from_bytes(&req.to_bytes()), Ok(req));
        prop_assert_eq!(SdoResponse::from_bytes(&resp.to_bytes()), Ok(resp));
        let f = req.to_frame(n);
        prop_assert_eq!(f.id(), 0x600 + u32::from(n.get()));
        prop_assert_eq!(resp.to_frame(n).id(), 0x580 + u32::from(n.get()));
    }

    #[test]
    fn sdo_decoders_never_panic_and_are_stable(data in proptest::collection::vec(any::<u8>(), 0..=12)) {
        // Whatever decodes re-encodes to something that decodes to the same value.
        if let Ok(r) = SdoRequest::from_bytes(&data) {
            prop_assert_eq!(SdoRequest::from_bytes(&r.to_bytes()), Ok(r));
        }
        if let Ok(r) = SdoResponse::from_bytes(&data) {
            prop_assert_eq!(SdoResponse::from_bytes(&r.to_bytes()), Ok(r));
        }
    }

    #[test]
    fn canopen_objects_round_trip(
        n in node(),
        sw in any::<u16>(), tq in any::<i16>(), pos in any::<i32>(), cw in any::<u16>(),
        code in any::<u16>(), reg in any::<u8>(), mfr in any::<[u8; 5]>(),
        cmd in 0usize..5, all in any::<bool>(), st in 0usize..4,
    ) {
        let t = Tpdo1 { statusword: sw, torque_actual: tq, position_actual: pos };
        prop_assert_eq!(Tpdo1::decode(&t.encode(n)), Ok(t));
        let r = Rpdo1 { controlword: cw, target_torque: tq };
        prop_assert_eq!(Rpdo1::decode(&r.encode(n)), Ok(r));
        let e = Emcy { code, register: reg, manufacturer: mfr };
        prop_assert_eq!(Emcy::decode(&e.encode(n)), Ok(e));
        let cmds = [NmtCommand::Start, NmtCommand::Stop, NmtCommand::EnterPreOperational,
            NmtCommand::ResetNode, NmtCommand::ResetCommunication];
        let target = if all { NmtTarget::All } else { NmtTarget::Node(n) };
        prop_assert_eq!(decode_nmt(&encode_nmt(cmds[cmd], target)), Ok((cmds[cmd], target)));
        let states = [NmtState::BootUp, NmtState::Stopped, NmtState::Operational, NmtState::PreOperational];
        prop_assert_eq!(decode_heartbeat(&encode_heartbeat(n, states[st])), Ok(states[st]));
    }

    #[test]
    fn frame_decoders_never_panic(f in any_frame(), n in node()) {
        let _ = classify(&f, n);
        let _ = Tpdo1::decode(&f);
        let _ = Rpdo1::decode(&f);
        let _ = Emcy::decode(&f);
        let _ = decode_nmt(&f);
        let _ = decode_heartbeat(&f);
        let _ = Cia402State::from_statusword(u16::from_le_bytes([
            f.data().first().copied().unwrap_or(0),
            f.data().get(1).copied().unwrap_or(0),
        ]));
        let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
        let mut dec = SensorDecoder::new(layout, bus_support::sensor_params()).unwrap();
        if let Ok(s) = dec.decode(&f) {
            prop_assert!(s.motor_angle_rad.is_finite() && s.spring_force_n.is_finite());
        }
    }

    #[test]
    fn statusword_state_ignores_the_other_bits(s in 0usize..8, noise in any::<u16>()) {
        let all = [Cia402State::NotReadyToSwitchOn, Cia402State::SwitchOnDisabled,
            Cia402State::ReadyToSwitchOn, Cia402State::SwitchedOn, Cia402State::OperationEnabled,
            Cia402State::QuickStopActive, Cia402State::FaultReactionActive, Cia402State::Fault];
        let st = all[s];
        // Bits 4 and 7..15 carry no state; bit 5 is significant only for some states (masks 0x6F).
        let free = 0xFF90u16 | if matches!(st, Cia402State::NotReadyToSwitchOn
            | Cia402State::SwitchOnDisabled | Cia402State::FaultReactionActive | Cia402State::Fault)
            { 0x20 } else { 0 };
        prop_assert_eq!(Cia402State::from_statusword(st.statusword_bits() | (noise & free)), Some(st));
        let _ = Command::from_controlword(noise);
    }

    #[test]
    fn sensor_frames_round_trip(enc in any::<i32>(), spring in 0u16..4096, joint in 0u16..4096, counter in any::<u8>(), id in 0u32..0x800) {
        let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
        let raw = RawSample { encoder_counts: enc, spring_adc: spring, joint_adc: joint, counter };
        let f = layout.encode(id, &raw);
        prop_assert_eq!(f.len(), 8);
        prop_assert_eq!(f.id(), id);
        prop_assert_eq!(layout.decode_raw(f.data()), Some(raw));
        // Bytes 0-3 are the encoder LE, byte 7 the counter, as the brief fixes.
        prop_assert_eq!(&f.data()[..4], &enc.to_le_bytes()[..]);
        prop_assert_eq!(f.data()[7], counter);
    }

    #[test]
    fn sensor_counter_accounting(gaps in proptest::collection::vec(0u16..5, 1..200)) {
        // Gap 0 = repeat, 1 = next sample, k = k-1 lost.
        let layout = SensorLayout::from_dbc(SHIPPED_DBC).unwrap();
        let mut dec = SensorDecoder::new(layout, bus_support::sensor_params()).unwrap();
        let mut c: u16 = 0;
        dec.decode(&layout.encode(0x120, &RawSample { counter: 0, ..RawSample::default() })).unwrap();
        let (mut lost, mut repeated) = (0u64, 0u64);
        for g in gaps {
            c = (c + g) % 256;
            let r = dec.decode(&layout.encode(0x120, &RawSample { counter: c as u8, ..RawSample::default() }));
            if g == 0 { repeated += 1; prop_assert!(r.is_err()); }
            else { lost += u64::from(g - 1); prop_assert_eq!(r.unwrap().lost_before, g - 1); }
        }
        prop_assert_eq!(dec.stats().lost, lost);
        prop_assert_eq!(dec.stats().repeated, repeated);
    }

    #[test]
    fn candump_round_trips(ev in any_event(), secs in 0u64..4_000_000_000, micros in 0u64..1_000_000) {
        let ts = secs * 1_000_000_000 + micros * 1000;
        let mut buf = [0u8; candump::MAX_LINE];
        let n = candump::write_line(&mut buf, ts, "vcan0", &ev).unwrap();
        let line = std::str::from_utf8(&buf[..n]).unwrap();
        prop_assert!(line.ends_with('\n'));
        let rec = candump::parse_line(line.trim_end()).unwrap();
        prop_assert_eq!(rec.timestamp_ns, ts);
        prop_assert_eq!(rec.iface, "vcan0");
        prop_assert_eq!(rec.event, ev);
    }

    #[test]
    fn candump_parser_never_panics(s in "\\PC{0,60}", t in "\\([0-9]{1,3}\\.[0-9]{1,9}\\) [a-z0-9]{1,6} [0-9A-Fa-f#R]{0,20}") {
        let _ = candump::parse_line(&s);
        let _ = candump::parse_line(&t);
        let _ = candump::read_log(&s).count();
    }

    #[test]
    fn per_mille_is_within_half_a_step(t in -3.0f64..3.0, rated in 0.01f64..10.0) {
        let pm = torque_to_per_mille(t, rated);
        let back = per_mille_to_torque(pm, rated);
        if (t / rated * 1000.0).abs() < 32767.0 {
            prop_assert!((back - t).abs() <= rated / 2000.0 + 1e-12);
        }
    }

    #[test]
    fn master_and_sdo_client_survive_arbitrary_traffic(
        events in proptest::collection::vec(any_event(), 0..200),
        torque in any::<f64>(),
    ) {
        let mut m = DriveMaster::new(DriveConfig { enable_on_start: true, ..DriveConfig::default() });
        let mut sdo = SdoClient::new(NodeId::default(), 10_000_000);
        sdo.start_upload(ObjAddr::new(0x1008, 0), 0).unwrap();
        m.set_target_torque_nm(torque);
        let mut now = 0u64;
        for ev in &events {
            m.handle(ev, now);
            if let BusEvent::Frame(f) = ev {
                sdo.handle(f.data(), now);
            }
            let mut out = Outbox::<8>::new();
            m.poll(now, &mut out);
            sdo.poll(now, &mut out);
            let enabled = m.status().torque_enabled;
            for f in out.frames() {
                if f.id() == 0x201 {
                    let pm = i16::from_le_bytes([f.data()[2], f.data()[3]]);
                    prop_assert!(enabled || pm == 0, "torque {} while not enabled", pm);
                }
            }
            now += 1_000_000;
        }
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn hand_built_signal_specs_never_panic(start in any::<u8>(), bits in any::<u8>(), signed in any::<bool>(), payload in any::<u64>(), v in any::<i64>()) {
        let s = sead::io::sensor::SignalSpec { start_bit: start, bits, signed };
        let _ = s.extract(payload);
        let mut p = payload;
        s.insert(&mut p, v);
        if u32::from(start) + u32::from(bits) <= 64 && bits > 0 && bits < 64 {
            // In range: what is written reads back (modulo the width, sign-extended when signed).
            let m = (1i128 << bits) - 1;
            let want = i128::from(v) & m;
            let want = if signed && want >> (bits - 1) == 1 { want - (1i128 << bits) } else { want };
            prop_assert_eq!(i128::from(s.extract(p)), want);
        }
    }
}
