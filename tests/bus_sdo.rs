//! The SDO client against a scripted server: expedited and segmented both ways, aborts, timeout, toggles.

use sead_test_support::bus as bus_support;

use bus_support::TestDrive;
use sead::io::can::{CanFrame, Outbox};
use sead::io::canopen::NodeId;
use sead::io::canopen::sdo::{ObjAddr, SdoAbort, SdoRequest, SdoResponse, Segment};
use sead::io::canopen::sdo_client::{SdoClient, SdoDone, SdoError};

const MS: u64 = 1_000_000;

/// Runs the transfer to completion against `drive`, returning the result and every frame the client sent.
fn run(
    client: &mut SdoClient,
    drive: &mut TestDrive,
    mut now: u64,
) -> (Result<SdoDone, SdoError>, Vec<CanFrame>) {
    let mut sent = Vec::new();
    for _ in 0..1000 {
        let mut out = Outbox::<4>::new();
        client.poll(now, &mut out);
        for f in out.frames() {
            sent.push(*f);
            let mut resp = Vec::new();
            drive.handle(f, &mut resp);
            for r in resp {
                assert_eq!(r.id(), 0x581);
                client.handle(r.data(), now);
            }
        }
        if let Some(r) = client.take_result() {
            return (r, sent);
        }
        now += MS;
    }
    panic!("transfer never finished");
}

fn setup() -> (SdoClient, TestDrive) {
    let node = NodeId::default();
    (SdoClient::new(node, 50 * MS), TestDrive::new(node))
}

#[test]
fn expedited_upload_and_download() {
    let (mut c, mut d) = setup();
    c.start_upload(ObjAddr::new(0x1000, 0), 0).unwrap();
    let (r, sent) = run(&mut c, &mut d, 0);
    assert_eq!(
        r,
        Ok(SdoDone::Uploaded {
            addr: ObjAddr::new(0x1000, 0),
            len: 4
        })
    );
    assert_eq!(c.data(), &0x0002_0192u32.to_le_bytes());
    assert_eq!(sent[0].id(), 0x601);
    assert_eq!(sent[0].data(), &[0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]);

    c.start_download(ObjAddr::new(0x1017, 0), &[0x32, 0x00], 0)
        .unwrap();
    let (r, sent) = run(&mut c, &mut d, 0);
    assert!(matches!(r, Ok(SdoDone::Downloaded { .. })));
    assert_eq!(sent[0].data()[0], 0x2B);
    assert_eq!(d.od[&(0x1017, 0)], vec![0x32, 0x00]);
}

#[test]
fn segmented_upload_and_download() {
    let (mut c, mut d) = setup();
    c.start_upload(ObjAddr::new(0x1008, 0), 0).unwrap();
    let (r, sent) = run(&mut c, &mut d, 0);
    assert_eq!(
        r,
        Ok(SdoDone::Uploaded {
            addr: ObjAddr::new(0x1008, 0),
            len: 19
        })
    );
    assert_eq!(c.data(), b"sead test drive 402");
    // initiate + 3 segment requests (7 + 7 + 5 bytes), toggles 0, 1, 0.
    let cmds: Vec<u8> = sent.iter().map(|f| f.data()[0]).collect();
    assert_eq!(cmds, vec![0x40, 0x60, 0x70, 0x60]);

    let name = b"renamed drive, twenty-nine b";
    c.start_download(ObjAddr::new(0x2100, 0), name, 0).unwrap();
    let (r, sent) = run(&mut c, &mut d, 0);
    assert!(
        matches!(r, Ok(SdoDone::Downloaded { .. })),
        "{r:?} {sent:?}"
    );
    assert_eq!(d.od[&(0x2100, 0)], name.to_vec());
    // initiate (size indicated) then 4 segments: 7, 7, 7, 7 bytes; the last has c = 1.
    assert_eq!(sent[0].data()[0], 0x21);
    assert_eq!(
        u32::from_le_bytes(sent[0].data()[4..8].try_into().unwrap()),
        28
    );
    assert_eq!(sent.len(), 5);
    assert_eq!(sent[1].data()[0] & 0x10, 0);
    assert_eq!(sent[2].data()[0] & 0x10, 0x10);
    assert_eq!(sent[4].data()[0] & 1, 1);
}

#[test]
fn aborts_carry_the_standard_codes() {
    let (mut c, mut d) = setup();
    for (addr, want) in [
        (ObjAddr::new(0x2000, 0), SdoAbort::NoSuchObject),
        (ObjAddr::new(0x1000, 5), SdoAbort::NoSuchSubIndex),
    ] {
        c.start_upload(addr, 0).unwrap();
        let (r, _) = run(&mut c, &mut d, 0);
        assert_eq!(r, Err(SdoError::Aborted { addr, abort: want }));
    }
    let addr = ObjAddr::new(0x6076, 0);
    c.start_download(addr, &[1, 0, 0, 0], 0).unwrap();
    assert_eq!(
        run(&mut c, &mut d, 0).0,
        Err(SdoError::Aborted {
            addr,
            abort: SdoAbort::ReadOnly
        })
    );
    assert_eq!(SdoAbort::ReadOnly.code(), 0x0601_0002);
    let addr = ObjAddr::new(0x1017, 0);
    c.start_download(addr, &[1, 0, 0, 0], 0).unwrap();
    assert_eq!(
        run(&mut c, &mut d, 0).0,
        Err(SdoError::Aborted {
            addr,
            abort: SdoAbort::LengthMismatch
        })
    );
}

#[test]
fn timeout_aborts_the_transfer_on_the_wire() {
    let (mut c, mut d) = setup();
    d.sdo_mute = true;
    let addr = ObjAddr::new(0x1000, 0);
    c.start_upload(addr, 1000).unwrap();
    assert_eq!(c.start_upload(addr, 1000), Err(SdoError::Busy));
    let (r, sent) = run(&mut c, &mut d, 1000);
    assert_eq!(r, Err(SdoError::Timeout { addr }));
    let abort = sent.last().unwrap();
    assert_eq!(
        SdoRequest::from_bytes(abort.data()).unwrap(),
        SdoRequest::Abort {
            addr,
            abort: SdoAbort::Timeout
        }
    );
    // 50 ms timeout at 1 ms steps: the abort goes out on the first poll past the deadline.
    assert_eq!(sent.len(), 2);
    assert!(!c.is_busy());
}

#[test]
fn wrong_toggle_is_a_protocol_error() {
    let (mut c, _) = setup();
    let addr = ObjAddr::new(0x1008, 0);
    c.start_upload(addr, 0).unwrap();
    let mut out = Outbox::<4>::new();
    c.poll(0, &mut out);
    let init = SdoResponse::InitiateUpload {
        addr,
        init: sead::io::canopen::sdo::Initiate::Segmented { size: Some(20) },
    };
    c.handle(&init.to_bytes(), 0);
    c.poll(0, &mut out);
    let bad = SdoResponse::UploadSegment {
        toggle: true,
        seg: Segment::new(b"abcdefg").unwrap(),
        last: false,
    };
    c.handle(&bad.to_bytes(), 0);
    assert_eq!(
        c.take_result(),
        Some(Err(SdoError::Protocol {
            addr,
            abort: SdoAbort::ToggleNotAlternated
        }))
    );
    out.clear();
    c.poll(0, &mut out);
    assert_eq!(out.frames()[0].data()[0], 0x80);
    assert_eq!(&out.frames()[0].data()[4..8], &0x0503_0000u32.to_le_bytes());
}

#[test]
fn rejects_oversized_and_empty_values() {
    let (mut c, _) = setup();
    let addr = ObjAddr::new(0x1008, 0);
    assert_eq!(c.start_download(addr, &[], 0), Err(SdoError::BadLength(0)));
    assert_eq!(
        c.start_download(addr, &[0; 65], 0),
        Err(SdoError::BadLength(65))
    );
}
