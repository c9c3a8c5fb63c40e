//! 1 kHz path (`open` at start-up). SocketCAN transport (Linux): a raw CAN socket, non-blocking, with receive
//! filters, all error frames reported as [`BusEvent::Error`], kernel receive timestamps (SO_TIMESTAMPNS,
//! CLOCK_REALTIME) and `wait` via ppoll(2). The only module in `bus/` that touches the OS; no protocol logic
//! lives here.

use std::io;
use std::os::fd::AsRawFd;
use std::time::{Duration, UNIX_EPOCH};

use socketcan::{
    CanDataFrame, CanFilter, CanSocket, EmbeddedFrame, ExtendedId, Frame as _, Socket,
    SocketOptions, StandardId,
};

use super::error_frame;
use super::{Bus, BusError, BusEvent, CanFrame, Received};

/// One acceptance filter: a frame passes when `received_id & mask == id & mask` (kernel semantics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RxFilter {
    pub id: u32,
    pub mask: u32,
}

/// Options for [`SocketCanBus::open`].
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SocketCanOptions {
    /// Empty: accept every frame.
    pub filters: Vec<RxFilter>,
    /// Also receive the frames this socket sends (off by default; other sockets on the host still see them).
    pub receive_own: bool,
    /// SO_RCVBUF in bytes (the kernel doubles it); `None` keeps the system default. A larger buffer rides
    /// out longer stalls of the reading thread before the kernel drops frames.
    pub rx_buffer_bytes: Option<usize>,
}

pub struct SocketCanBus {
    socket: CanSocket,
    iface: String,
}

/// Whether the kernel offers AF_CAN at all (the interface lookup fails first, with ENODEV, when it does not).
fn kernel_has_can() -> bool {
    // SAFETY: a plain socket(2) call; the descriptor, if any, is closed at once.
    let fd = unsafe {
        libc::socket(
            libc::AF_CAN,
            libc::SOCK_RAW | libc::SOCK_CLOEXEC,
            libc::CAN_RAW,
        )
    };
    if fd < 0 {
        return io::Error::last_os_error().raw_os_error() != Some(libc::EAFNOSUPPORT);
    }
    // SAFETY: `fd` is a descriptor this function owns.
    unsafe { libc::close(fd) };
    true
}

fn open_error(iface: &str, source: io::Error) -> BusError {
    let no_af_can = match source.raw_os_error() {
        Some(libc::EAFNOSUPPORT) => true,
        Some(libc::ENODEV) => !kernel_has_can(),
        _ => false,
    };
    if no_af_can {
        BusError::NoKernelSupport {
            iface: iface.to_owned(),
        }
    } else {
        BusError::Open {
            iface: iface.to_owned(),
            source,
        }
    }
}

impl SocketCanBus {
    /// Opens and configures a raw CAN socket on `iface` (e.g. `can0`, `vcan0`).
    pub fn open(iface: &str, options: &SocketCanOptions) -> Result<Self, BusError> {
        let socket = CanSocket::open(iface).map_err(|e| open_error(iface, e))?;
        let configure = || -> io::Result<()> {
            socket.set_nonblocking(true)?;
            if !options.filters.is_empty() {
                let filters: Vec<CanFilter> = options
                    .filters
                    .iter()
                    .map(|f| CanFilter::new(f.id, f.mask))
                    .collect();
                socket.set_filters(&filters)?;
            }
            socket.set_error_filter_accept_all()?;
            socket.set_recv_own_msgs(options.receive_own)?;
            socket.set_recv_timestamp(true)?;
            if let Some(bytes) = options.rx_buffer_bytes {
                let bytes = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
                socket.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF, bytes)?;
            }
            Ok(())
        };
        configure().map_err(|e| open_error(iface, e))?;
        Ok(Self {
            socket,
            iface: iface.to_owned(),
        })
    }

    pub fn iface(&self) -> &str {
        &self.iface
    }
}

fn to_socketcan(frame: &CanFrame) -> Option<CanDataFrame> {
    if frame.is_extended() {
        CanDataFrame::new(ExtendedId::new(frame.id())?, frame.data())
    } else {
        CanDataFrame::new(StandardId::new(frame.id() as u16)?, frame.data())
    }
}

fn map_io(e: io::Error) -> BusError {
    match e.raw_os_error() {
        Some(libc::EAGAIN | libc::ENOBUFS) => BusError::TxFull,
        Some(libc::ENETDOWN | libc::ENODEV | libc::ENXIO) => BusError::Down,
        _ => BusError::Io(e),
    }
}

impl Bus for SocketCanBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        // A CanFrame is valid by construction, so the conversion cannot fail; map it anyway, never panic.
        let f = to_socketcan(frame)
            .ok_or(BusError::Io(io::Error::from(io::ErrorKind::InvalidInput)))?;
        self.socket.write_frame(&f).map_err(map_io)
    }

    fn try_recv(&mut self) -> Result<Option<Received>, BusError> {
        loop {
            let (frame, ts) = match self.socket.read_frame_with_timestamp() {
                Ok(x) => x,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) => return Err(map_io(e)),
            };
            let timestamp_ns = ts
                .duration_since(UNIX_EPOCH)
                .ok()
                .and_then(|d| u64::try_from(d.as_nanos()).ok());
            let event = match frame {
                socketcan::CanFrame::Data(d) => {
                    let id = d.raw_id();
                    let f = if d.is_extended() {
                        CanFrame::new_extended(id, d.data())
                    } else {
                        CanFrame::new(id, d.data())
                    };
                    match f {
                        Ok(f) => BusEvent::Frame(f),
                        Err(_) => continue,
                    }
                }
                socketcan::CanFrame::Error(e) => {
                    BusEvent::Error(error_frame::classify(e.error_bits(), e.data()))
                }
                // Remote frames play no part in the protocol.
                socketcan::CanFrame::Remote(_) => continue,
            };
            return Ok(Some(Received {
                event,
                timestamp_ns,
            }));
        }
    }

    fn wait(&mut self, timeout: Duration) -> Result<bool, BusError> {
        let mut fds = [libc::pollfd {
            fd: self.socket.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        }];
        let ts = libc::timespec {
            tv_sec: timeout.as_secs().min(i64::MAX as u64) as libc::time_t,
            tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
        };
        // SAFETY: `fds` and `ts` are valid for the duration of the call; nfds is the array's length.
        let n = unsafe { libc::ppoll(fds.as_mut_ptr(), 1, &ts, std::ptr::null()) };
        if n < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                return Ok(false);
            }
            return Err(BusError::Io(e));
        }
        if fds[0].revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0
            && fds[0].revents & libc::POLLIN == 0
        {
            return Err(BusError::Down);
        }
        Ok(n > 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opening_a_missing_interface_names_it() {
        // Without AF_CAN (this host) the error says so; with CAN in the kernel the name does not exist.
        let err = SocketCanBus::open("sead-none0", &SocketCanOptions::default()).err();
        let expected_kind = if kernel_has_can() {
            matches!(err, Some(BusError::Open { .. }))
        } else {
            matches!(err, Some(BusError::NoKernelSupport { .. }))
        };
        let msg = err.map(|e| e.to_string()).unwrap_or_default();
        assert!(expected_kind, "{msg}");
        assert!(msg.contains("sead-none0"), "{msg}");
    }

    #[test]
    fn frames_convert_both_ways() {
        let f = CanFrame::new(0x181, &[1, 2, 3]).unwrap();
        let s = to_socketcan(&f).unwrap();
        assert_eq!(
            (s.raw_id(), s.data(), s.is_extended()),
            (0x181, &[1u8, 2, 3][..], false)
        );
        let e = CanFrame::new_extended(0x1ABC_DEF0, &[9]).unwrap();
        let s = to_socketcan(&e).unwrap();
        assert_eq!((s.raw_id(), s.is_extended()), (0x1ABC_DEF0, true));
    }
}
