//! Service side. The control socket's threads: the listener, a bounded number of client slots (each a
//! thread with a small stack, read and write timeouts), and one overflow thread that lets any further
//! connection ask `status` or `disable` once. Every line goes to `Shared::handle`.

use std::io::{BufRead, BufReader, ErrorKind, Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering::AcqRel;
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, bounded};

use crate::service::mcap_frames::FrameMessage;
use crate::service::protocol::Reply;

use super::shared::{Outcome, Session, Shared};

/// Longest request line accepted (bytes).
pub const MAX_LINE: u64 = 4096;
/// Stack of a client thread (locked in memory with the rest under mlockall).
pub const CLIENT_STACK_BYTES: usize = 128 * 1024;
/// A client slot is given up after this long without a request (a subscriber is not reading requests).
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(300);
/// A reply or telemetry line that cannot be written within this long ends the connection.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// Connections beyond the slots waiting for their one request; the oldest is turned away for a newer one.
pub const OVERFLOW_CONNECTIONS: usize = 32;
/// How long such a connection has to send its one request.
pub const OVERFLOW_DEADLINE: Duration = Duration::from_secs(1);

#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error("control socket {path}: {source}")]
    Socket {
        path: String,
        source: std::io::Error,
    },
    #[error("group {0:?} does not exist")]
    NoGroup(String),
    #[error("setting the socket's group: {0}")]
    Chown(nix::Error),
}

/// Bind the control socket: a stale socket file is replaced, mode 0660, group as configured.
pub fn bind(path: &Path, group: Option<&str>) -> Result<UnixListener, ServerError> {
    let err = |source| ServerError::Socket {
        path: path.display().to_string(),
        source,
    };
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        use std::os::unix::fs::FileTypeExt;
        if meta.file_type().is_socket() {
            std::fs::remove_file(path).map_err(err)?;
        }
    }
    let listener = UnixListener::bind(path).map_err(err)?;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o660)).map_err(err)?;
    if let Some(name) = group {
        let g = nix::unistd::Group::from_name(name)
            .ok()
            .flatten()
            .ok_or_else(|| ServerError::NoGroup(name.to_string()))?;
        nix::unistd::chown(path, None, Some(g.gid)).map_err(ServerError::Chown)?;
    }
    Ok(listener)
}

/// Threads started from now on share the malloc arenas that exist instead of each creating its own: under
/// mlockall(MCL_FUTURE) every new glibc arena is a 64 MiB mapping counted as locked (VmLck), so 16 client
/// threads would add up to 1 GiB of locked address space. Process-wide; the loop thread does not allocate
/// after start-up, so it loses nothing.
fn share_malloc_arenas() {
    #[cfg(target_env = "gnu")]
    // SAFETY: mallopt only sets an allocator parameter; M_ARENA_MAX takes any positive count.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
    }
}

/// The peer's process id (0 when the kernel does not say).
fn peer_pid(s: &UnixStream) -> u32 {
    nix::sys::socket::getsockopt(s, nix::sys::socket::sockopt::PeerCredentials)
        .map_or(0, |c| c.pid() as u32)
}

/// Accept clients until the listener fails: a slot thread per client up to `max_clients`, every further
/// connection to the overflow thread.
pub fn serve(listener: UnixListener, shared: Arc<Shared>) {
    share_malloc_arenas();
    let (tx, rx) = bounded::<UnixStream>(OVERFLOW_CONNECTIONS);
    {
        let shared = shared.clone();
        let spawned = std::thread::Builder::new()
            .name("sead-overflow".into())
            .stack_size(CLIENT_STACK_BYTES)
            .spawn(move || overflow(&rx, &shared));
        if let Err(e) = spawned {
            tracing::warn!("cannot start the overflow thread: {e}");
        }
    }
    for stream in listener.incoming() {
        let s = match stream {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("control socket accept failed: {e}");
                std::thread::sleep(Duration::from_millis(10));
                continue;
            }
        };
        let s = if shared.clients.fetch_add(1, AcqRel) < shared.socket.max_clients {
            match spawn_client(s, shared.clone()) {
                Ok(()) => continue,
                Err(s) => s,
            }
        } else {
            shared.clients.fetch_sub(1, AcqRel);
            s
        };
        // Blocks only while the overflow thread is busy: the kernel's backlog holds the rest meanwhile.
        if let Err(e) = tx.send(s) {
            let mut s = e.into_inner();
            let _ = s.set_nonblocking(true);
            let _ = write_json(&mut s, &Reply::error(shared.busy()));
        }
    }
}

/// A slot thread for `s` (the slot is taken already); gives the stream back if no thread can be started.
fn spawn_client(s: UnixStream, shared: Arc<Shared>) -> Result<(), UnixStream> {
    let back = s.try_clone().ok();
    let sh = shared.clone();
    let spawned = std::thread::Builder::new()
        .name("sead-client".into())
        .stack_size(CLIENT_STACK_BYTES)
        .spawn(move || {
            struct Slot<'a>(&'a Shared);
            impl Drop for Slot<'_> {
                fn drop(&mut self) {
                    self.0.clients.fetch_sub(1, AcqRel);
                }
            }
            let _slot = Slot(&shared);
            client(s, &shared);
        });
    match spawned {
        Ok(_) => Ok(()),
        Err(e) => {
            tracing::warn!("cannot serve a client: {e}");
            sh.clients.fetch_sub(1, AcqRel);
            back.map_or(Ok(()), Err)
        }
    }
}

fn write_json(w: &mut impl Write, v: &impl serde::Serialize) -> std::io::Result<()> {
    let mut line = serde_json::to_vec(v)?;
    line.push(b'\n');
    w.write_all(&line)?;
    w.flush()
}

/// A connection beyond the slots, waiting for its one request.
struct Waiting {
    stream: UnixStream,
    buf: Vec<u8>,
    since: Instant,
}

/// The overflow thread: every connection beyond the slots gets one request, served when it is `status` or
/// `disable`, "busy" otherwise, then the connection closes. Non-blocking sockets under one poll(2); at most
/// `OVERFLOW_CONNECTIONS` wait at once (when a newer one comes, those with a request in are served first,
/// then the oldest is turned away), each for at most `OVERFLOW_DEADLINE`.
fn overflow(rx: &Receiver<UnixStream>, shared: &Shared) {
    let mut waiting: Vec<Waiting> = Vec::with_capacity(OVERFLOW_CONNECTIONS);
    let mut fds: Vec<libc::pollfd> = Vec::with_capacity(OVERFLOW_CONNECTIONS);
    loop {
        let first = if waiting.is_empty() {
            match rx.recv() {
                Ok(s) => Some(s),
                Err(_) => return,
            }
        } else {
            None
        };
        for s in first.into_iter().chain(rx.try_iter()) {
            if s.set_nonblocking(true).is_err() {
                continue;
            }
            if waiting.len() == OVERFLOW_CONNECTIONS {
                serve_ready(&mut waiting, &mut fds, 0, shared);
            }
            if waiting.len() == OVERFLOW_CONNECTIONS {
                let mut old = waiting.remove(0);
                let _ = write_json(&mut old.stream, &Reply::error(shared.busy()));
            }
            waiting.push(Waiting {
                stream: s,
                buf: Vec::new(),
                since: Instant::now(),
            });
        }
        serve_ready(&mut waiting, &mut fds, 5, shared);
    }
}

/// Poll the waiting connections for up to `timeout_ms`, serve those whose request line is complete, drop
/// those that closed or waited too long.
fn serve_ready(
    waiting: &mut Vec<Waiting>,
    fds: &mut Vec<libc::pollfd>,
    timeout_ms: i32,
    shared: &Shared,
) {
    fds.clear();
    fds.extend(waiting.iter().map(|w| libc::pollfd {
        fd: w.stream.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    }));
    // SAFETY: `fds` holds `fds.len()` initialised pollfd entries for sockets `waiting` keeps open.
    let n = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, timeout_ms) };
    let now = Instant::now();
    let mut i = 0;
    waiting.retain_mut(|w| {
        let ready = n > 0 && fds[i].revents != 0;
        i += 1;
        if ready {
            let mut chunk = [0u8; 512];
            loop {
                match w.stream.read(&mut chunk) {
                    Ok(0) => return false,
                    Ok(k) => {
                        w.buf.extend_from_slice(&chunk[..k]);
                        if w.buf.len() as u64 > MAX_LINE {
                            let _ =
                                write_json(&mut w.stream, &Reply::error("request line too long"));
                            return false;
                        }
                    }
                    Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == ErrorKind::Interrupted => {}
                    Err(_) => return false,
                }
            }
            if let Some(end) = w.buf.iter().position(|&b| b == b'\n') {
                let reply = match std::str::from_utf8(&w.buf[..end]) {
                    Ok(line) => shared.overflow_reply(line.trim_end()),
                    Err(_) => Reply::error(shared.busy()),
                };
                let _ = w.stream.set_nonblocking(false);
                let _ = w.stream.set_write_timeout(Some(Duration::from_millis(100)));
                let _ = write_json(&mut w.stream, &reply);
                return false;
            }
        }
        if now.duration_since(w.since) >= OVERFLOW_DEADLINE {
            let _ = write_json(&mut w.stream, &Reply::error(shared.busy()));
            return false;
        }
        true
    });
}

/// One client: request lines in, reply lines out; after `subscribe`, telemetry lines until it goes away.
pub fn client(stream: UnixStream, shared: &Shared) {
    let mut session = shared.session(peer_pid(&stream));
    serve_session(stream, shared, &mut session);
    shared.hang_up(&session);
}

fn serve_session(stream: UnixStream, shared: &Shared, session: &mut Session) {
    let _ = stream.set_read_timeout(Some(IDLE_TIMEOUT));
    let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
    let Ok(mut out) = stream.try_clone() else {
        return;
    };
    let mut reader = BufReader::new(stream);
    loop {
        let mut line = String::new();
        match (&mut reader).take(MAX_LINE).read_line(&mut line) {
            Ok(0) => return,
            Ok(_) if !line.ends_with('\n') && line.len() as u64 >= MAX_LINE => {
                let _ = write_json(&mut out, &Reply::error("request line too long"));
                return;
            }
            Ok(_) => {}
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                let _ = write_json(&mut out, &Reply::error("idle for too long; closing"));
                return;
            }
            Err(e) => {
                // Not UTF-8 or a broken connection: say so if we can, then hang up.
                let _ = write_json(&mut out, &Reply::error(format!("unreadable request: {e}")));
                return;
            }
        }
        match shared.handle_line(session, line.trim_end()) {
            Outcome::Reply(r) => {
                if write_json(&mut out, &*r).is_err() {
                    return;
                }
            }
            Outcome::FramesSubscribed { rx } => {
                if write_json(&mut out, &Reply::ok()).is_err() {
                    return;
                }
                for f in rx {
                    let line = FrameMessage::of(&f, shared.ch.frames.origin_ns());
                    if write_json(&mut out, &line).is_err() {
                        return;
                    }
                }
                return;
            }
            Outcome::Subscribed { rx, cycles } => {
                if write_json(&mut out, &Reply::ok()).is_err() {
                    return;
                }
                for s in rx {
                    if s.cycle % u64::from(cycles.max(1)) != 0 {
                        continue;
                    }
                    let line = crate::service::records::line(&s, shared.axis_name(s.axis));
                    if write_json(&mut out, &line).is_err() {
                        return;
                    }
                }
                return;
            }
        }
    }
}
