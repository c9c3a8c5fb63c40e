//! Proves the test machine itself: a live vcan0 that carries frames between raw sockets, and the real-time
//! privileges (locked memory, SCHED_FIFO) the daemon asks for at start-up.

use std::time::{Duration, SystemTime};

use nix::sys::mman::{MlockAllFlags, mlockall, munlockall};
use socketcan::{
    CanFilter, CanFrame, CanSocket, EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions,
    StandardId,
};

const IFACE: &str = "vcan0";
/// Only bounds a read that should never block for long; the emulated guest is slow, so it is generous.
const READ_BOUND: Duration = Duration::from_secs(20);

fn open(iface: &str) -> CanSocket {
    let socket =
        CanSocket::open(iface).unwrap_or_else(|e| panic!("open a raw CAN socket on {iface}: {e}"));
    socket
        .set_read_timeout(READ_BOUND)
        .expect("set a read timeout");
    socket
}

fn standard(id: u16, data: &[u8]) -> CanFrame {
    let id = StandardId::new(id).expect("a test id within 11 bits");
    CanFrame::new(id, data).expect("at most 8 data bytes")
}

fn receive(socket: &CanSocket) -> CanFrame {
    socket.read_frame().expect("a frame within the read bound")
}

#[test]
fn a_frame_sent_on_one_raw_socket_arrives_on_another() {
    let tx = open(IFACE);
    let rx = open(IFACE);
    let sent = standard(0x123, &[0xde, 0xad, 0xbe, 0xef, 0, 1, 2, 3]);
    tx.write_frame(&sent).expect("send on vcan0");

    let got = receive(&rx);
    assert_eq!(got.id(), sent.id());
    assert_eq!(got.data(), sent.data());
    assert!(!got.is_remote_frame());
}

#[test]
fn extended_and_empty_frames_keep_their_id_and_length() {
    let tx = open(IFACE);
    let rx = open(IFACE);
    let id = ExtendedId::new(0x1abc_def0).expect("a test id within 29 bits");
    let sent = CanFrame::new(id, &[]).expect("an empty data frame");
    tx.write_frame(&sent).expect("send on vcan0");

    let got = receive(&rx);
    assert!(got.is_extended());
    assert_eq!(got.id(), Id::Extended(id));
    assert!(got.data().is_empty());
}

#[test]
fn an_id_filter_passes_only_the_matching_id() {
    let tx = open(IFACE);
    let rx = open(IFACE);
    rx.set_filters(&[CanFilter::new(0x120, 0x7ff)])
        .expect("set an id filter");

    tx.write_frame(&standard(0x121, &[1]))
        .expect("send the filtered-out frame");
    tx.write_frame(&standard(0x120, &[2]))
        .expect("send the matching frame");

    // Frames on one interface keep their order, so had the filter passed 0x121 it would come first.
    let got = receive(&rx);
    assert_eq!(
        got.id(),
        Id::Standard(StandardId::new(0x120).expect("11-bit id"))
    );
    assert_eq!(got.data(), &[2]);
}

#[test]
fn a_burst_of_frames_arrives_complete_and_in_order() {
    const BURST: u16 = 100;
    let tx = open(IFACE);
    let rx = open(IFACE);
    for n in 0..BURST {
        let [hi, lo] = n.to_be_bytes();
        tx.write_frame(&standard(0x200 + n, &[hi, lo]))
            .expect("send on vcan0");
    }
    for n in 0..BURST {
        let got = receive(&rx);
        assert_eq!(
            got.id(),
            Id::Standard(StandardId::new(0x200 + n).expect("11-bit id"))
        );
        assert_eq!(got.data(), &n.to_be_bytes());
    }
}

#[test]
fn received_frames_carry_a_kernel_timestamp() {
    let tx = open(IFACE);
    let rx = open(IFACE);
    rx.set_recv_timestamp(true).expect("enable SO_TIMESTAMPNS");

    let before = SystemTime::now();
    tx.write_frame(&standard(0x181, &[7]))
        .expect("send on vcan0");
    let (got, stamp) = rx
        .read_frame_with_timestamp()
        .expect("a frame with its timestamp");
    let after = SystemTime::now();

    assert_eq!(got.data(), &[7]);
    // The kernel stamps the frame on arrival, on the same clock, so the stamp lies between send and read.
    assert!(
        before <= stamp && stamp <= after,
        "{before:?} <= {stamp:?} <= {after:?}"
    );
}

#[test]
fn the_error_frame_filter_can_be_set_and_read_back() {
    let socket = open(IFACE);
    socket
        .set_error_filter_accept_all()
        .expect("accept every error class");
    assert_eq!(
        socket.error_filter().expect("read the error mask"),
        libc::CAN_ERR_MASK
    );
    socket
        .set_error_filter_drop_all()
        .expect("drop every error class");
    assert_eq!(socket.error_filter().expect("read the error mask"), 0);
}

#[test]
fn all_memory_can_be_locked() {
    mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE)
        .expect("mlockall (needs root)");
    munlockall().expect("munlockall");
}

#[test]
fn this_thread_can_switch_to_sched_fifo_and_back() {
    let fifo = libc::sched_param { sched_priority: 10 };
    let other = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscalls on the calling thread (pid 0) with valid, live parameter structs.
    unsafe {
        assert_eq!(
            libc::sched_setscheduler(0, libc::SCHED_FIFO, &fifo),
            0,
            "SCHED_FIFO (needs root)"
        );
        assert_eq!(libc::sched_getscheduler(0), libc::SCHED_FIFO);
        assert_eq!(libc::sched_setscheduler(0, libc::SCHED_OTHER, &other), 0);
        assert_eq!(libc::sched_getscheduler(0), libc::SCHED_OTHER);
    }
}
