//! The emulated ESC's per-frame path allocates nothing: process data cycles (LRW + AL status), SDO
//! exchanges through the mailbox, DC reads and the timers; nor does a `Line` of simulated drives.

use sead_test_support::alloc as alloc_count;

#[global_allocator]
static GLOBAL: alloc_count::Counting = alloc_count::Counting;
use sead_test_support::esc as esc_support;

use esc_support::{ETHERCRAB_MAC, ST, esc, frame, phys, to_op};
use sead::sim::ethercat::esc::cmd::{FPRD, FPWR, FRMW, LRW};

/// One test: the counter is process-wide while a thread counts, so two counting tests in parallel would
/// see each other's allocations.
#[test]
fn the_per_frame_path_allocates_nothing() {
    alloc_count::assert_counting();
    demo_drive_cycles_and_sdo();
    simulated_drive_cycles();
    line_of_simulated_drives();
}

fn demo_drive_cycles_and_sdo() {
    let mut e = esc();
    to_op(&mut e);
    let mut outputs = [0u8; 21];
    outputs[0..2].copy_from_slice(&0x000Fu16.to_le_bytes());
    outputs[2..4].copy_from_slice(&200i16.to_le_bytes());
    let cycle = frame(
        ETHERCRAB_MAC,
        &[
            (FRMW, phys(ST, 0x0910), &[0; 8]),
            (LRW, 0, &outputs),
            (FPRD, phys(ST, 0x0130), &[0; 2]),
        ],
    );
    let mut request = [0u8; 128];
    request[0..2].copy_from_slice(&10u16.to_le_bytes());
    request[5] = 0x13;
    request[6..8].copy_from_slice(&0x2000u16.to_le_bytes());
    request[8..12].copy_from_slice(&[0x40, 0x08, 0x10, 0x00]); // upload 0x1008:0 (normal transfer)
    let sdo_write = frame(ETHERCRAB_MAC, &[(FPWR, phys(ST, 0x1000), &request)]);
    let sdo_read = frame(
        ETHERCRAB_MAC,
        &[
            (FPRD, phys(ST, 0x080D), &[0]),
            (FPRD, phys(ST, 0x1080), &[0; 128]),
        ],
    );
    let mut buf = [0u8; 512];
    let (allocations, replies) = alloc_count::allocations_in(|| {
        let mut replies = 0u32;
        for k in 0..1000u64 {
            let now = k * 1_000_000;
            // Every frame a process data cycle; every tenth an SDO request and its reply read.
            let frames: &[&Vec<u8>] = if k % 10 == 0 {
                &[&cycle, &sdo_write, &sdo_read]
            } else {
                &[&cycle]
            };
            for f in frames {
                let b = &mut buf[..f.len()];
                b.copy_from_slice(f);
                if e.process_frame(b, now).is_ok() {
                    replies += 1;
                }
            }
            e.poll(now + 500_000);
        }
        replies
    });
    assert_eq!(replies, 1000 + 2 * 100);
    assert_eq!(allocations, 0);
    assert_eq!(e.mailbox_stats().requests, 100);
    assert_eq!(e.stats().watchdog_expiries, 0);
    assert_eq!(e.app().s.outputs_seen, 1000);
}

fn simulated_drive_cycles() {
    let mut e =
        sead::sim::ethercat::sim_drive::sim_esc(&sead::sim::SimParams::default()).expect("sim ESC");
    to_op(&mut e);
    let mut outputs = [0u8; 21];
    outputs[0..2].copy_from_slice(&0x000Fu16.to_le_bytes());
    outputs[2..4].copy_from_slice(&200i16.to_le_bytes());
    let cycle = frame(
        ETHERCRAB_MAC,
        &[(LRW, 0, &outputs), (FPRD, phys(ST, 0x0130), &[0; 2])],
    );
    let mut buf = [0u8; 256];
    let (allocations, replies) = alloc_count::allocations_in(|| {
        let mut replies = 0u32;
        for k in 0..1000u64 {
            let b = &mut buf[..cycle.len()];
            b.copy_from_slice(&cycle);
            if e.process_frame(b, k * 1_000_000).is_ok() {
                replies += 1;
            }
        }
        replies
    });
    assert_eq!((replies, allocations), (1000, 0));
    assert!(
        e.app().stats.syncs >= 1000,
        "every outputs buffer is a SYNC for the node"
    );
}

/// Three simulated drives in a line (each taken to OP on its own first, so all three answer the same
/// station address and logical range: every datagram counts three times).
fn line_of_simulated_drives() {
    let escs = (0..3u64)
        .map(|k| {
            let mut e = sead::sim::ethercat::sim_drive::sim_esc(&sead::sim::SimParams {
                seed: 1 + k,
                ..sead::sim::SimParams::default()
            })
            .expect("sim ESC");
            to_op(&mut e);
            e
        })
        .collect();
    let mut line = sead::sim::ethercat::Line::new(escs).expect("a line");
    let mut outputs = [0u8; 21];
    outputs[0..2].copy_from_slice(&0x000Fu16.to_le_bytes());
    let cycle = frame(
        ETHERCRAB_MAC,
        &[(LRW, 0, &outputs), (FPRD, phys(ST, 0x0130), &[0; 2])],
    );
    let mut buf = [0u8; 256];
    let (allocations, wkcs) = alloc_count::allocations_in(|| {
        let mut wkcs = 0u32;
        for k in 0..1000u64 {
            let b = &mut buf[..cycle.len()];
            b.copy_from_slice(&cycle);
            // The LRW's working counter: after the Ethernet (14) and EtherCAT (2) headers, its own (10)
            // and its 21 data bytes (`parse` would allocate).
            if line.process_frame(b, k * 1_000_000).is_ok() {
                wkcs += u32::from(u16::from_le_bytes([b[47], b[48]]) == 9);
            }
            line.poll(k * 1_000_000 + 500_000);
        }
        wkcs
    });
    assert_eq!((wkcs, allocations), (1000, 0));
    assert!(line.iter().all(|e| e.app().stats.syncs >= 1000));
}
