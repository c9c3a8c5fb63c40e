//! The emulated ESC frame by frame: working counters of every command, auto-increment and configured
//! addressing, the AL state machine and its status codes, SII reads (4/8 bytes, busy), the mailbox and
//! CoE SDO (expedited, normal, segmented, aborts), DC latch and system time, the reply MAC.

use sead_test_support::esc as esc_support;

use esc_support::{
    ETHERCRAB_MAC, Returned, SOEM_MAC, ST, al, config, esc, exchange, frame, one, parse, phys, sm,
    to_op, to_pre_op,
};
use sead::io::canopen::sdo::SdoAbort;
use sead::sim::ethercat::esc::cmd::*;
use sead::sim::ethercat::{AlState, AlStatusCode, Esc, EscApplication, FrameError};

#[test]
fn auto_increment_configured_and_broadcast_working_counters() {
    let mut e = esc();
    // Position 0 answers an APRD and every SubDevice increments ADP; position 1 (ADP = 0xFFFF) does not.
    let r = exchange(
        &mut e,
        0,
        &[
            (APRD, phys(0, 0x0000), &[0]),
            (APRD, phys(0xFFFF, 0x0000), &[0]),
        ],
    );
    assert_eq!((r[0].wkc, r[0].adp(), r[0].data[0]), (1, 1, 0x11));
    assert_eq!((r[1].wkc, r[1].adp()), (0, 0));
    // No station address yet: FPRD to 0x1000 is not for us.
    assert_eq!(one(&mut e, FPRD, phys(ST, 0x0000), &[0]).wkc, 0);
    assert_eq!(one(&mut e, APWR, phys(0, 0x0010), &ST.to_le_bytes()).wkc, 1);
    assert_eq!(e.station_address(), ST);
    assert_eq!(one(&mut e, FPRD, phys(ST, 0x0010), &[0, 0]).u16(), ST);
    assert_eq!(one(&mut e, FPRD, phys(ST + 1, 0x0010), &[0, 0]).wkc, 0);
    // BRD ORs into the datagram and counts.
    let r = one(&mut e, BRD, phys(0, 0x0000), &[0x80]);
    assert_eq!((r.wkc, r.data[0], r.adp()), (1, 0x91, 1));
    // Read-write commands: +1 read, +2 write; the data comes back as it was before the write.
    let r = one(&mut e, FPRW, phys(ST, 0x0400), &2000u16.to_le_bytes());
    assert_eq!((r.wkc, r.u16()), (3, 2498));
    let r = one(&mut e, APRW, phys(0, 0x0400), &2498u16.to_le_bytes());
    assert_eq!((r.wkc, r.u16()), (3, 2000));
    assert_eq!(
        one(&mut e, BRW, phys(0, 0x0420), &500u16.to_le_bytes()).wkc,
        3
    );
    assert_eq!(
        one(&mut e, BWR, phys(0, 0x0420), &1000u16.to_le_bytes()).wkc,
        1
    );
    // A write to a read-only register is ignored but counted.
    assert_eq!(one(&mut e, FPWR, phys(ST, 0x0000), &[0x55]).wkc, 1);
    assert_eq!(one(&mut e, FPRD, phys(ST, 0x0000), &[0]).data[0], 0x11);
    // FRMW: the addressed SubDevice reads, the others write; ARMW likewise by position.
    assert_eq!(one(&mut e, FRMW, phys(ST, 0x0910), &[0; 8]).wkc, 1);
    assert_eq!(one(&mut e, FRMW, phys(0x2000, 0x0910), &[0; 8]).wkc, 1);
    let r = one(&mut e, ARMW, phys(0, 0x0910), &[0; 8]);
    assert_eq!((r.wkc, r.adp()), (1, 1));
    // NOP and unknown commands change nothing.
    assert_eq!(one(&mut e, NOP, phys(0, 0x0000), &[0]).wkc, 0);
    assert_eq!(one(&mut e, 0x20, phys(0, 0x0000), &[0]).wkc, 0);
}

#[test]
fn every_datagram_of_a_frame_is_processed() {
    let mut e = esc();
    let r = exchange(
        &mut e,
        0,
        &[
            (BRD, phys(0, 0x0000), &[0]),
            (BRD, phys(0, 0x0004), &[0, 0]),
            (BRD, phys(0, 0x0130), &[0, 0]),
        ],
    );
    assert_eq!(r.len(), 3);
    assert_eq!(r.iter().map(|d| d.wkc).collect::<Vec<_>>(), [1, 1, 1]);
    assert_eq!(r[1].data, [3, 4], "3 FMMUs, 4 SyncManagers");
    assert_eq!(r[2].u16(), 0x0001, "INIT");
}

#[test]
fn logical_commands_count_per_direction() {
    let mut e = esc();
    to_op(&mut e);
    let mut pdi = [0u8; 21];
    pdi[0..2].copy_from_slice(&0x0006u16.to_le_bytes());
    pdi[2..4].copy_from_slice(&123i16.to_le_bytes());
    let r = one(&mut e, LRW, 0, &pdi);
    assert_eq!(r.wkc, 3, "one write FMMU (+2) and one read FMMU (+1)");
    assert_eq!(&r.data[0..4], &pdi[0..4], "outputs pass through");
    assert_eq!(e.app().s.target_torque, 123);
    let sw = u16::from_le_bytes([r.data[4], r.data[5]]);
    assert_eq!(
        sw & 0x4F,
        0x40,
        "inputs carry the statusword (switch on disabled)"
    );
    assert_eq!(one(&mut e, LRD, 0, &pdi).wkc, 1);
    assert_eq!(one(&mut e, LWR, 0, &pdi).wkc, 1);
    assert_eq!(one(&mut e, LRW, 0, &pdi[..4]).wkc, 2, "outputs only");
    assert_eq!(one(&mut e, LRW, 4, &pdi[..17]).wkc, 1, "inputs only");
    assert_eq!(one(&mut e, LRW, 0x1_0000, &pdi).wkc, 0, "not mapped");
    // A datagram straddling the end of the mapped area reads what overlaps.
    assert_eq!(one(&mut e, LRD, 20, &[0; 4]).wkc, 1);
}

#[test]
fn al_state_machine_rules_and_codes() {
    let mut e = esc();
    one(&mut e, APWR, phys(0, 0x0010), &ST.to_le_bytes());
    // INIT → OP is not a transition.
    assert_eq!(al(&mut e, 0x08), (0x11, 0x0011));
    // With the error pending, an upward request without acknowledge is ignored.
    assert_eq!(al(&mut e, 0x02), (0x11, 0x0011));
    // Acknowledge + PRE-OP, but no mailbox SyncManagers yet.
    assert_eq!(al(&mut e, 0x12), (0x11, 0x0016));
    // Unknown and bootstrap requests.
    assert_eq!(al(&mut e, 0x15), (0x11, 0x0012));
    assert_eq!(al(&mut e, 0x13), (0x11, 0x0013));
    // Acknowledge into INIT clears the error.
    assert_eq!(al(&mut e, 0x11), (0x01, 0x0000));
    one(&mut e, FPWR, phys(ST, 0x0800), &sm(0x1000, 64, 0x26, true));
    one(&mut e, FPWR, phys(ST, 0x0808), &sm(0x1080, 128, 0x22, true));
    assert_eq!(
        al(&mut e, 0x02),
        (0x11, 0x0016),
        "SM0 length differs from the SII"
    );
    one(&mut e, FPWR, phys(ST, 0x0800), &sm(0x1000, 128, 0x26, true));
    assert_eq!(al(&mut e, 0x12), (0x02, 0x0000));
    // PRE-OP → OP skips SAFE-OP.
    assert_eq!(al(&mut e, 0x08), (0x12, 0x0011));
    // SAFE-OP needs the output SyncManager sized as the RxPDO assignment (4 bytes) and the inputs (17).
    one(&mut e, FPWR, phys(ST, 0x0810), &sm(0x1100, 2, 0x64, true));
    one(&mut e, FPWR, phys(ST, 0x0818), &sm(0x1180, 17, 0x20, true));
    assert_eq!(al(&mut e, 0x14), (0x12, 0x001D));
    one(&mut e, FPWR, phys(ST, 0x0810), &sm(0x1100, 4, 0x64, true));
    one(&mut e, FPWR, phys(ST, 0x0818), &sm(0x1180, 16, 0x20, true));
    assert_eq!(al(&mut e, 0x14), (0x12, 0x001E));
    one(&mut e, FPWR, phys(ST, 0x0818), &sm(0x1180, 17, 0x20, true));
    // SYNC0 switched on without a cycle time.
    one(&mut e, FPWR, phys(ST, 0x0981), &[0x03]);
    assert_eq!(al(&mut e, 0x14), (0x12, 0x0030));
    one(&mut e, FPWR, phys(ST, 0x0981), &[0x00]);
    assert_eq!(al(&mut e, 0x14), (0x04, 0x0000));
    assert_eq!(al(&mut e, 0x08), (0x08, 0x0000));
    // The SubDevice drops out of OP on its own; a lower state is accepted without acknowledge.
    e.drop_out_of_op(AlStatusCode::SYNC_ERROR);
    assert_eq!(al(&mut e, 0x08), (0x14, 0x001A));
    assert_eq!(al(&mut e, 0x02), (0x12, 0x001A));
    assert_eq!(al(&mut e, 0x12), (0x02, 0x0000));
    assert_eq!(e.al_state(), AlState::PreOp);
}

fn sii_read<A: EscApplication>(e: &mut Esc<A>, now: u64, word: u16) -> Returned {
    let mut req = [0u8; 6];
    req[0..2].copy_from_slice(&0x0100u16.to_le_bytes());
    req[2..4].copy_from_slice(&word.to_le_bytes());
    exchange(e, now, &[(FPWR, phys(ST, 0x0502), &req)]);
    exchange(e, now, &[(FPRD, phys(ST, 0x0502), &[0; 2])]).remove(0)
}

#[test]
fn sii_reads_with_busy_and_owner() {
    let mut cfg = config();
    cfg.sii_busy_ns = 20_000;
    let mut e = Esc::new(&cfg, esc_support::esc().app().clone()).expect("esc");
    one(&mut e, APWR, phys(0, 0x0010), &ST.to_le_bytes());
    let image = e.sii_image().to_vec();
    let ctl = sii_read(&mut e, 1_000, 0x0008);
    assert_ne!(ctl.u16() & 0x8000, 0, "busy right after the command");
    assert_ne!(ctl.u16() & 0x0040, 0, "8-byte reads offered");
    let ctl = exchange(&mut e, 30_000, &[(FPRD, phys(ST, 0x0502), &[0; 2])]).remove(0);
    assert_eq!(ctl.u16() & 0x8100, 0, "done");
    let data = exchange(&mut e, 30_000, &[(FPRD, phys(ST, 0x0508), &[0; 8])]).remove(0);
    assert_eq!(
        &data.data[..],
        &image[0x10..0x18],
        "vendor id and product code"
    );
    // A command while busy is ignored.
    sii_read(&mut e, 40_000, 0x0000);
    let ignored = sii_read(&mut e, 41_000, 0x000C);
    assert_ne!(ignored.u16() & 0x8000, 0);
    let data = exchange(&mut e, 70_000, &[(FPRD, phys(ST, 0x0508), &[0; 8])]).remove(0);
    assert_eq!(&data.data[..], &image[0..8], "the first command's data");
    // Assigned to the PDI: the MainDevice's command fails with a command error.
    one(&mut e, FPWR, phys(ST, 0x0500), &[0x01]);
    let ctl = sii_read(&mut e, 100_000, 0x0008);
    assert_ne!(ctl.u16() & 0x2000, 0);
    one(&mut e, FPWR, phys(ST, 0x0500), &[0x00]);
    let ctl = sii_read(&mut e, 200_000, 0x0008);
    assert_eq!(ctl.u16() & 0x2000, 0, "a valid command clears the error");

    // 4-byte reads.
    let mut cfg = config();
    cfg.sii_read_8 = false;
    let mut e = Esc::new(&cfg, esc_support::esc().app().clone()).expect("esc");
    one(&mut e, APWR, phys(0, 0x0010), &ST.to_le_bytes());
    let ctl = sii_read(&mut e, 0, 0x000A);
    assert_eq!(ctl.u16() & 0x8040, 0, "4-byte reads, not busy");
    let data = one(&mut e, FPRD, phys(ST, 0x0508), &[0; 4]);
    assert_eq!(&data.data[..], &image[0x14..0x18]);
    // The alias register is loaded from SII word 4.
    assert_eq!(
        one(&mut e, FPRD, phys(ST, 0x0012), &[0; 2]).u16(),
        u16::from_le_bytes([image[8], image[9]])
    );
}

#[test]
fn reply_marks_the_source_mac_and_rejects_other_frames() {
    let mut e = esc();
    for mac in [ETHERCRAB_MAC, SOEM_MAC, [0x02, 1, 2, 3, 4, 5]] {
        let mut f = frame(mac, &[(BRD, phys(0, 0), &[0])]);
        let n = e.process_frame(&mut f, 0).expect("reply");
        assert_eq!(f[6], mac[0] | 0x02);
        assert_eq!(&f[7..12], &mac[1..]);
        assert_eq!(parse(&f[..n])[0].wkc, 1);
    }
    let mut ip = frame(ETHERCRAB_MAC, &[(BRD, phys(0, 0), &[0])]);
    ip[12..14].copy_from_slice(&0x0800u16.to_be_bytes());
    assert_eq!(
        e.process_frame(&mut ip, 0),
        Err(FrameError::NotEtherCat(0x0800))
    );
    let mut short = frame(ETHERCRAB_MAC, &[(BRD, phys(0, 0), &[0; 30])]);
    short.truncate(40);
    assert!(matches!(
        e.process_frame(&mut short, 0),
        Err(FrameError::Truncated(_))
    ));
    assert_eq!(
        e.process_frame(&mut [0u8; 10], 0),
        Err(FrameError::TooShort(10))
    );
    e.faults_mut().lose_frames = 2;
    let mut f = frame(ETHERCRAB_MAC, &[(BRD, phys(0, 0), &[0])]);
    assert_eq!(e.process_frame(&mut f.clone(), 0), Err(FrameError::Lost));
    assert_eq!(e.process_frame(&mut f.clone(), 0), Err(FrameError::Lost));
    assert!(e.process_frame(&mut f, 0).is_ok());
    assert_eq!(e.stats().lost, 2);
}

/// An SDO request as one whole-SM0 write.
fn sdo_request(counter: u8, body: &[u8]) -> [u8; 128] {
    let mut m = [0u8; 128];
    m[0..2].copy_from_slice(&(body.len() as u16 + 2).to_le_bytes());
    m[5] = 0x03 | (counter << 4);
    m[6..8].copy_from_slice(&0x2000u16.to_le_bytes());
    m[8..8 + body.len()].copy_from_slice(body);
    m
}

fn mailbox<A: EscApplication>(e: &mut Esc<A>, request: &[u8; 128]) -> Vec<u8> {
    assert_eq!(one(e, FPWR, phys(ST, 0x1000), request).wkc, 1);
    let status = one(e, FPRD, phys(ST, 0x080D), &[0]).data[0];
    assert_ne!(status & 0x08, 0, "SM1 full");
    let r = one(e, FPRD, phys(ST, 0x1080), &[0; 128]);
    assert_eq!(r.wkc, 1);
    assert_eq!(
        one(e, FPRD, phys(ST, 0x1080), &[0; 128]).wkc,
        0,
        "an empty mailbox is not read"
    );
    r.data
}

fn upload(index: u16, sub: u8) -> Vec<u8> {
    let mut b = vec![0x40];
    b.extend_from_slice(&index.to_le_bytes());
    b.extend_from_slice(&[sub, 0, 0, 0, 0]);
    b
}

#[test]
fn coe_sdo_through_the_mailbox_sync_managers() {
    let mut e = esc();
    to_pre_op(&mut e);
    // Expedited upload of 0x1000.
    let r = mailbox(&mut e, &sdo_request(1, &upload(0x1000, 0)));
    assert_eq!(r[5] & 0x0F, 0x03, "CoE");
    assert_eq!(u16::from_le_bytes([r[6], r[7]]) >> 12, 3, "SDO response");
    assert_eq!(r[8], 0x43);
    assert_eq!(
        u32::from_le_bytes(r[12..16].try_into().unwrap()),
        0x0002_0192
    );
    // Normal upload of the 15-byte name.
    let r = mailbox(&mut e, &sdo_request(2, &upload(0x1008, 0)));
    assert_eq!(r[8], 0x41);
    assert_eq!(u16::from_le_bytes([r[0], r[1]]), 10 + 15);
    assert_eq!(&r[16..31], esc_support::NAME.as_bytes());
    // Abort for an unknown object and for a bad command specifier.
    let r = mailbox(&mut e, &sdo_request(3, &upload(0x2FFF, 0)));
    assert_eq!(
        (r[8], u32::from_le_bytes(r[12..16].try_into().unwrap())),
        (0x80, 0x0602_0000)
    );
    let r = mailbox(&mut e, &sdo_request(4, &[0xE0, 0, 0x10, 0, 0, 0, 0, 0]));
    assert_eq!(
        u32::from_le_bytes(r[12..16].try_into().unwrap()),
        0x0504_0001
    );
    // Expedited download, 2 bytes (n = 2).
    let r = mailbox(
        &mut e,
        &sdo_request(5, &[0x2B, 0x71, 0x60, 0, 0x2C, 0x01, 0, 0]),
    );
    assert_eq!(r[8], 0x60);
    assert_eq!(e.app().s.target_torque, 300);
    // A non-CoE mailbox gets a mailbox error (unsupported protocol).
    let mut eoe = sdo_request(6, &upload(0x1000, 0));
    eoe[5] = 0x02;
    let r = mailbox(&mut e, &eoe);
    assert_eq!(
        (r[5] & 0x0F, u16::from_le_bytes([r[8], r[9]])),
        (0x00, 0x0002)
    );
    // Requests while replies are unread: SM1 holds one reply, the ESC one more; then SM0 stays full
    // and refuses the next write (no working counter), until the MainDevice reads SM1.
    for _ in 0..3 {
        assert_eq!(
            one(
                &mut e,
                FPWR,
                phys(ST, 0x1000),
                &sdo_request(7, &upload(0x1000, 0))
            )
            .wkc,
            1
        );
    }
    assert_eq!(
        one(
            &mut e,
            FPWR,
            phys(ST, 0x1000),
            &sdo_request(7, &upload(0x1018, 1))
        )
        .wkc,
        0
    );
    assert_eq!(one(&mut e, FPRD, phys(ST, 0x1080), &[0; 128]).wkc, 1);
    assert_eq!(
        one(
            &mut e,
            FPWR,
            phys(ST, 0x1000),
            &sdo_request(7, &upload(0x1018, 1))
        )
        .wkc,
        0
    );
    assert_eq!(one(&mut e, FPRD, phys(ST, 0x1080), &[0; 128]).wkc, 1);
    assert_eq!(one(&mut e, FPRD, phys(ST, 0x1080), &[0; 128]).wkc, 1);
    assert_eq!(
        one(
            &mut e,
            FPWR,
            phys(ST, 0x1000),
            &sdo_request(7, &upload(0x1018, 1))
        )
        .wkc,
        1
    );
    assert_eq!(e.mailbox_stats().aborts, 2);
}

/// An application with one 300-byte object (0x3000:0) for segmented transfers.
#[derive(Default)]
struct Big {
    value: Vec<u8>,
}

impl EscApplication for Big {
    fn sdo_read(&mut self, index: u16, _sub: u8, buf: &mut [u8]) -> Result<usize, SdoAbort> {
        if index != 0x3000 {
            return Err(SdoAbort::NoSuchObject);
        }
        buf[..self.value.len()].copy_from_slice(&self.value);
        Ok(self.value.len())
    }
    fn sdo_write(&mut self, index: u16, _sub: u8, data: &[u8]) -> Result<(), SdoAbort> {
        if index != 0x3000 {
            return Err(SdoAbort::NoSuchObject);
        }
        self.value = data.to_vec();
        Ok(())
    }
    fn output_len(&self) -> usize {
        0
    }
    fn input_len(&self) -> usize {
        0
    }
    fn outputs(&mut self, _pdo: &[u8], _now_ns: u64) {}
    fn inputs(&mut self, _pdo: &mut [u8], _now_ns: u64) {}
    fn watchdog_expired(&mut self, _now_ns: u64) {}
}

#[test]
fn segmented_upload_and_download() {
    let value: Vec<u8> = (0..300u32).map(|i| (i * 7) as u8).collect();
    let mut e = Esc::new(
        &config(),
        Big {
            value: value.clone(),
        },
    )
    .expect("esc");
    to_pre_op(&mut e);
    let r = mailbox(&mut e, &sdo_request(1, &upload(0x3000, 0)));
    assert_eq!(
        (r[8], u32::from_le_bytes(r[12..16].try_into().unwrap())),
        (0x41, 300)
    );
    assert_eq!(
        u16::from_le_bytes([r[0], r[1]]),
        10,
        "size only: segments follow"
    );
    let mut got = Vec::new();
    let mut toggle = 0u8;
    loop {
        let r = mailbox(
            &mut e,
            &sdo_request(2, &[0x60 | toggle, 0, 0, 0, 0, 0, 0, 0]),
        );
        assert_eq!(r[8] & 0x10, toggle);
        let len = usize::from(u16::from_le_bytes([r[0], r[1]])) - 3;
        got.extend_from_slice(&r[9..9 + len]);
        if r[8] & 0x01 != 0 {
            break;
        }
        toggle ^= 0x10;
    }
    assert_eq!(got, value);
    // A wrong toggle aborts.
    mailbox(&mut e, &sdo_request(3, &upload(0x3000, 0)));
    let r = mailbox(&mut e, &sdo_request(4, &[0x70, 0, 0, 0, 0, 0, 0, 0]));
    assert_eq!(
        u32::from_le_bytes(r[12..16].try_into().unwrap()),
        0x0503_0000
    );

    // Segmented download: initiate with the size and the first bytes, then segments.
    let new: Vec<u8> = (0..200u32).map(|i| (i * 3 + 1) as u8).collect();
    let mut init = vec![0x21, 0x00, 0x30, 0x00];
    init.extend_from_slice(&200u32.to_le_bytes());
    init.extend_from_slice(&new[..100]);
    let r = mailbox(&mut e, &sdo_request(5, &init));
    assert_eq!(r[8], 0x60);
    let mut seg = vec![0x00];
    seg.extend_from_slice(&new[100..200]);
    seg[0] |= 0x01; // last
    let r = mailbox(&mut e, &sdo_request(6, &seg));
    assert_eq!(r[8], 0x20);
    assert_eq!(e.app().value, new);
}

#[test]
fn dc_latch_and_system_time() {
    let mut e = esc();
    one(&mut e, APWR, phys(0, 0x0010), &ST.to_le_bytes());
    let local0 = config().local_clock_offset_ns;
    exchange(&mut e, 1_000, &[(BWR, phys(0, 0x0900), &[0; 4])]);
    let t = exchange(&mut e, 2_000, &[(FPRD, phys(ST, 0x0918), &[0; 8])]).remove(0);
    assert_eq!(
        u64::from_le_bytes(t.data[..].try_into().unwrap()),
        local0 + 1_000
    );
    let p = exchange(&mut e, 2_000, &[(FPRD, phys(ST, 0x0900), &[0; 16])]).remove(0);
    assert_eq!(
        u32::from_le_bytes(p.data[0..4].try_into().unwrap()),
        (local0 + 1_000) as u32
    );
    // Offset: system time = local + offset.
    let offset = 5_000_000_000u64.wrapping_sub(local0);
    exchange(
        &mut e,
        2_000,
        &[(FPWR, phys(ST, 0x0920), &offset.to_le_bytes())],
    );
    let s = exchange(&mut e, 3_000, &[(FRMW, phys(ST, 0x0910), &[0; 8])]).remove(0);
    assert_eq!(
        u64::from_le_bytes(s.data[..].try_into().unwrap()),
        5_000_003_000
    );
    // A written system time records the difference (received larger → bit 31).
    exchange(
        &mut e,
        3_000,
        &[(FPWR, phys(ST, 0x0910), &5_000_004_000u64.to_le_bytes())],
    );
    let d = exchange(&mut e, 3_000, &[(FPRD, phys(ST, 0x092C), &[0; 4])]).remove(0);
    assert_eq!(
        u32::from_le_bytes(d.data[..].try_into().unwrap()),
        0x8000_0000 | 1_000
    );
    // Features: DC and 64-bit DC offered.
    assert_eq!(
        one(&mut e, FPRD, phys(ST, 0x0008), &[0; 2]).u16() & 0x000C,
        0x000C
    );
}

#[test]
fn mailbox_moved_out_of_memory_mid_frame_does_not_break_the_esc() {
    let mut e = esc();
    to_pre_op(&mut e);
    // One frame fills SM0, then moves SM0 beyond the memory while it stays enabled.
    let request = [0u8; 128];
    let r = exchange(
        &mut e,
        0,
        &[
            (FPWR, phys(ST, 0x1000), &request),
            (FPWR, phys(ST, 0x0800), &sm(0xF000, 128, 0x26, true)),
        ],
    );
    assert_eq!(r.iter().map(|d| d.wkc).collect::<Vec<_>>(), [1, 1]);
    assert_eq!(one(&mut e, FPRD, phys(ST, 0x0130), &[0; 2]).u16(), 0x02);
}
