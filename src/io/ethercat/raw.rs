//! 1 kHz path (the exchange) and start-up. [`PduLink`]: ethercrab's PDU loop on an AF_PACKET raw socket
//! bound to EtherType 0x88A4, driven by the thread that waits for the result (no TX/RX thread): it sends
//! every sendable frame (`PduTx::next_sendable_frame`), `ppoll`s the socket, and hands every frame that came
//! in (not our own outgoing copies) to `PduRx::receive_frame`, through a fixed buffer.
//!
//! Why not ethercrab's `std::tx_rx_task` on a thread of its own: it ends for good on the first reply it
//! cannot match (a reply that comes after the loop gave up on the frame: one late frame would cut the link
//! for the rest of the run), it allocates a receive buffer on every poll, and each cycle would cost two
//! thread hops through a non-real-time thread. Here a late reply is counted and dropped.

use core::future::Future;
use core::pin::pin;
use core::task::{Context, Poll};
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};

use ethercrab::{PduRx, PduTx};

const ETHERTYPE_ECAT: u16 = 0x88A4;
/// Largest Ethernet frame read (no jumbo frames on an EtherCAT segment).
const FRAME_MAX: usize = 1600;

fn last() -> io::Error {
    io::Error::last_os_error()
}

/// A raw AF_PACKET socket bound to one interface and EtherType 0x88A4 (sead's MainDevice and `sea-sim
/// ethercat`'s simulated SubDevice both use it).
pub struct RawSocket {
    fd: OwnedFd,
    ifindex: libc::c_int,
}

impl RawSocket {
    /// Needs CAP_NET_RAW.
    pub fn open(iface: &str) -> io::Result<Self> {
        let name = std::ffi::CString::new(iface)
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "NUL in interface name"))?;
        // SAFETY: `name` is a valid NUL-terminated string.
        let ifindex = unsafe { libc::if_nametoindex(name.as_ptr()) };
        if ifindex == 0 {
            let e = last();
            return Err(io::Error::new(
                e.kind(),
                format!("no interface '{iface}': {e}"),
            ));
        }
        let proto = ETHERTYPE_ECAT.to_be();
        // SAFETY: plain socket(2) call; the result is checked.
        let fd = unsafe {
            libc::socket(
                libc::AF_PACKET,
                libc::SOCK_RAW | libc::SOCK_CLOEXEC | libc::SOCK_NONBLOCK,
                libc::c_int::from(proto),
            )
        };
        if fd < 0 {
            return Err(last());
        }
        // SAFETY: `fd` is a fresh descriptor we own.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        let ifindex = ifindex as libc::c_int;
        // SAFETY: all-zero is a valid sockaddr_ll.
        let mut sll: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        sll.sll_family = libc::AF_PACKET as u16;
        sll.sll_protocol = proto;
        sll.sll_ifindex = ifindex;
        // SAFETY: `sll` is a valid sockaddr_ll of the size passed.
        let r = unsafe {
            libc::bind(
                fd.as_raw_fd(),
                (&sll as *const libc::sockaddr_ll).cast(),
                std::mem::size_of::<libc::sockaddr_ll>() as libc::socklen_t,
            )
        };
        if r < 0 {
            return Err(last());
        }
        Ok(Self { fd, ifindex })
    }

    /// Send one Ethernet frame to the destination MAC in its header.
    pub fn send(&self, frame: &[u8]) -> io::Result<()> {
        let Some(dst) = frame.get(..6) else {
            return Err(io::Error::new(io::ErrorKind::InvalidInput, "short frame"));
        };
        // SAFETY: all-zero is a valid sockaddr_ll.
        let mut sll: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        sll.sll_family = libc::AF_PACKET as u16;
        sll.sll_protocol = ETHERTYPE_ECAT.to_be();
        sll.sll_ifindex = self.ifindex;
        sll.sll_halen = 6;
        sll.sll_addr[..6].copy_from_slice(dst);
        // SAFETY: `frame` and `sll` are valid for the sizes passed.
        let n = unsafe {
            libc::sendto(
                self.fd.as_raw_fd(),
                frame.as_ptr().cast(),
                frame.len(),
                0,
                (&sll as *const libc::sockaddr_ll).cast(),
                std::mem::size_of::<libc::sockaddr_ll>() as libc::socklen_t,
            )
        };
        match n {
            n if n < 0 => Err(last()),
            n if n as usize != frame.len() => Err(io::Error::other("partial send")),
            _ => Ok(()),
        }
    }

    /// One frame that arrived (not our own outgoing copy); `Ok(None)` when nothing is waiting.
    pub fn recv(&self, buf: &mut [u8]) -> io::Result<Option<usize>> {
        loop {
            // SAFETY: all-zero is a valid sockaddr_ll.
            let mut from: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
            let mut len = std::mem::size_of::<libc::sockaddr_ll>() as libc::socklen_t;
            // SAFETY: `buf` and `from` are valid for the sizes passed.
            let got = unsafe {
                libc::recvfrom(
                    self.fd.as_raw_fd(),
                    buf.as_mut_ptr().cast(),
                    buf.len(),
                    libc::MSG_DONTWAIT,
                    (&mut from as *mut libc::sockaddr_ll).cast(),
                    &mut len,
                )
            };
            if got < 0 {
                let e = last();
                return match e.kind() {
                    io::ErrorKind::WouldBlock => Ok(None),
                    io::ErrorKind::Interrupted => continue,
                    _ => Err(e),
                };
            }
            if from.sll_pkttype != libc::PACKET_OUTGOING {
                return Ok(Some(got as usize));
            }
        }
    }

    /// Wait until a frame can be read, at most `timeout_ns` (a signal ends the wait early).
    pub fn wait(&self, timeout_ns: u64) {
        let mut pfd = libc::pollfd {
            fd: self.fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        let _ = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
    }
}

/// ethercrab's PDU loop driven on the calling thread: the socket and both ends of the loop, and a fixed
/// receive buffer. Whoever owns it (the service thread during start-up, the loop thread from then on, the
/// service again at shut-down) runs ethercrab's futures with [`PduLink::run`]; no other thread touches the
/// socket, so a cycle costs no thread hop.
pub struct PduLink {
    socket: RawSocket,
    tx: PduTx<'static>,
    rx: PduRx<'static>,
    buf: [u8; FRAME_MAX],
    stats: TxRxStats,
}

/// Counts of the link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TxRxStats {
    pub sent: u64,
    pub received: u64,
    /// Replies ethercrab could not match (late: after the loop gave up on them; or malformed), dropped.
    pub unmatched: u64,
    pub send_errors: u64,
    pub receive_errors: u64,
}

impl PduLink {
    pub fn new(socket: RawSocket, tx: PduTx<'static>, rx: PduRx<'static>) -> Self {
        Self {
            socket,
            tx,
            rx,
            buf: [0; FRAME_MAX],
            stats: TxRxStats::default(),
        }
    }

    pub fn stats(&self) -> TxRxStats {
        self.stats
    }

    /// Send every sendable frame, hand every frame that came in to ethercrab; never blocks.
    fn pump(&mut self) {
        while let Some(frame) = self.tx.next_sendable_frame() {
            let socket = &self.socket;
            let r = frame.send_blocking(|data| {
                socket
                    .send(data)
                    .map(|()| data.len())
                    .map_err(|_| ethercrab::error::Error::SendFrame)
            });
            match r {
                Ok(_) => self.stats.sent += 1,
                Err(_) => self.stats.send_errors += 1,
            }
        }
        loop {
            match self.socket.recv(&mut self.buf) {
                Ok(Some(n)) => {
                    self.stats.received += 1;
                    if self.rx.receive_frame(&self.buf[..n]).is_err() {
                        self.stats.unmatched += 1;
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    self.stats.receive_errors += 1;
                    break;
                }
            }
        }
    }

    /// Run one of ethercrab's futures to completion on this thread, sending and receiving its frames;
    /// `None` once `deadline_ns` (on `now`'s clock) has passed (the future is dropped, which hands its
    /// frame back; a reply that comes later is counted in `unmatched`). Without a deadline it runs until
    /// ethercrab's own timeouts end it. ethercrab's timers are only looked at between waits of at most
    /// 1 ms: the future is polled with `clock::POLL_WAKER`, for which a timer registers nothing.
    pub fn run<F: Future>(
        &mut self,
        fut: F,
        deadline_ns: Option<u64>,
        now: fn() -> u64,
    ) -> Option<F::Output> {
        let mut fut = pin!(fut);
        let mut cx = Context::from_waker(&super::clock::POLL_WAKER);
        loop {
            if let Poll::Ready(v) = fut.as_mut().poll(&mut cx) {
                return Some(v);
            }
            self.pump();
            if let Poll::Ready(v) = fut.as_mut().poll(&mut cx) {
                return Some(v);
            }
            let mut wait = 1_000_000;
            if let Some(d) = deadline_ns {
                let t = now();
                if t >= d {
                    return None;
                }
                wait = wait.min(d - t);
            }
            self.socket.wait(wait);
            self.pump();
        }
    }
}
