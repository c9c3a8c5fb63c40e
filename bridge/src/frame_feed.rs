//! Not real-time. sead's raw frames when asked: the one `subscribe-frames` connection to sead, open only
//! while [`FrameDemand`] says a Foxglove client is subscribed to a frame channel (sead's frame tap is on
//! only while someone takes its frames), read on a thread of its own so that no blocking socket IO runs
//! on the WebSocket server's tasks. The server's subscription callbacks only update the demand, wake the
//! thread (first subscriber) or shut the socket down (last one gone; `shutdown(2)` does not wait). While
//! a subscriber remains, a lost connection (sead restarting) is opened again with the bridge's backoff.

use std::net::Shutdown;
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

use crate::backoff::Backoff;
use crate::events::{Event, Level};
use crate::frames::{Change, FrameDemand, FrameLine};
use crate::sead_client::{ClientError, FrameStream, SeadClient};

#[derive(Default)]
pub struct FrameFeed {
    state: Mutex<FeedState>,
    wake: Condvar,
}

#[derive(Default)]
struct FeedState {
    demand: FrameDemand,
    /// The open connection's second handle, to shut it down from the server's callback.
    open: Option<UnixStream>,
}

impl FrameFeed {
    fn lock(&self) -> MutexGuard<'_, FeedState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// A client subscribed to a frame channel (the server's callback: does not block).
    pub fn subscribed(&self, client: u32, channel: u64) {
        if self.lock().demand.subscribe(client, channel) == Change::Open {
            self.wake.notify_all();
        }
    }

    /// A client unsubscribed from a frame channel or disconnected (the server's callback: does not block).
    pub fn unsubscribed(&self, client: u32, channel: u64) {
        let mut state = self.lock();
        if state.demand.unsubscribe(client, channel) == Change::Close {
            if let Some(conn) = state.open.take() {
                let _ = conn.shutdown(Shutdown::Both);
            }
            self.wake.notify_all();
        }
    }

    /// The feed thread's body: each frame line sead sends to `frame`, what happens to the connection to
    /// `event`.
    pub fn run(
        &self,
        socket: &Path,
        mut frame: impl FnMut(FrameLine<'_>),
        event: impl Fn(&Event),
    ) -> ! {
        let mut backoff = Backoff::default();
        let mut last_error = String::new();
        loop {
            drop(
                self.wake
                    .wait_while(self.lock(), |s| !s.demand.wanted())
                    .unwrap_or_else(|p| p.into_inner()),
            );
            let mut stream = match self.open(socket) {
                Ok(Some(s)) => s,
                Ok(None) => continue, // nobody wants them any more
                Err(e) => {
                    let msg = e.to_string();
                    if msg != last_error {
                        event(&Event::bridge(
                            Level::Warning,
                            format!("frames: {msg}; retrying while a client wants them"),
                        ));
                        last_error = msg;
                    }
                    self.pause(backoff.next_delay());
                    continue;
                }
            };
            last_error.clear();
            event(&Event::bridge(
                Level::Info,
                format!(
                    "frames: subscribed to {}'s raw frames (a client asked)",
                    socket.display()
                ),
            ));
            let why = forward(&mut stream, &mut frame, &mut backoff, &event);
            // The callback took the handle out when it closed the connection itself.
            if self.lock().open.take().is_none() {
                event(&Event::bridge(
                    Level::Info,
                    "frames: no client subscribed to frames; their connection to sead closed",
                ));
            } else {
                event(&Event::bridge(
                    Level::Error,
                    format!("frames from sead lost: {why}; reconnecting while a client wants them"),
                ));
                self.pause(backoff.next_delay());
            }
        }
    }

    /// Connect and subscribe; `None` when the last subscriber left meanwhile (the connection is dropped).
    fn open(&self, socket: &Path) -> Result<Option<FrameStream>, ClientError> {
        let stream = SeadClient::connect(socket)?.subscribe_frames()?;
        let closer = stream.closer()?;
        // Registered under the lock the callbacks take: an unsubscription after this closes it.
        let mut state = self.lock();
        if !state.demand.wanted() {
            return Ok(None);
        }
        state.open = Some(closer);
        Ok(Some(stream))
    }

    /// Wait `delay` before trying again, less if nobody wants frames any more.
    fn pause(&self, delay: Duration) {
        drop(
            self.wake
                .wait_timeout_while(self.lock(), delay, |s| s.demand.wanted())
                .unwrap_or_else(|p| p.into_inner()),
        );
    }
}

/// Every line of one connection to `frame` until it ends; an unreadable line is skipped (said once per
/// connection: a sead whose lines the bridge cannot read would otherwise fill the log).
fn forward(
    stream: &mut FrameStream,
    frame: &mut impl FnMut(FrameLine<'_>),
    backoff: &mut Backoff,
    event: &impl Fn(&Event),
) -> ClientError {
    let mut said_unreadable = false;
    loop {
        let line = match stream.next_line() {
            Ok(l) => l,
            Err(e) => return e,
        };
        backoff.reset();
        match FrameLine::parse(line) {
            Ok(f) => frame(f),
            Err(e) if !said_unreadable => {
                said_unreadable = true;
                event(&Event::bridge(
                    Level::Warning,
                    format!("frames: {e} (skipped, and further such lines silently)"),
                ));
            }
            Err(_) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use std::io::{BufRead, BufReader, Write};
    use std::os::unix::net::UnixListener;
    use std::sync::Arc;
    use std::sync::mpsc::{Receiver, channel};
    use std::thread;
    use std::time::{Duration, Instant};

    use super::*;

    /// Bounds for a stalled machine, not timing claims: each wait ends as soon as what it waits for is
    /// there.
    const BOUND: Duration = Duration::from_secs(10);

    const LINE: &str = r#"{"can":{"cycle":7,"t_s":0.007,"mono_ns":1,"stamp_ns":null,"bus":0,"dir":"tx","id":128,"extended":false,"data":"","error":null}}"#;

    /// A stand-in for sead's socket in a directory of the test's own.
    struct FakeSead {
        listener: UnixListener,
        path: std::path::PathBuf,
    }

    impl FakeSead {
        fn new(name: &str) -> Self {
            let dir =
                std::env::temp_dir().join(format!("sead-bridge-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).expect("temp dir");
            let path = dir.join("sead.sock");
            let listener = UnixListener::bind(&path).expect("bind");
            listener.set_nonblocking(true).expect("nonblocking");
            Self { listener, path }
        }

        /// The next connection, its `subscribe-frames` request answered.
        fn accept_subscriber(&self) -> UnixStream {
            let end = Instant::now() + BOUND;
            let conn = loop {
                match self.listener.accept() {
                    Ok((c, _)) => break c,
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                        assert!(Instant::now() < end, "the feed did not connect");
                        thread::sleep(Duration::from_millis(5));
                    }
                    Err(e) => panic!("accept: {e}"),
                }
            };
            conn.set_nonblocking(false).expect("blocking");
            conn.set_read_timeout(Some(BOUND)).expect("timeout");
            let mut request = String::new();
            BufReader::new(&conn)
                .read_line(&mut request)
                .expect("request");
            assert_eq!(request.trim_end(), r#"{"cmd":"subscribe-frames"}"#);
            (&conn).write_all(b"{\"ok\":true}\n").expect("reply");
            conn
        }
    }

    impl Drop for FakeSead {
        fn drop(&mut self) {
            if let Some(dir) = self.path.parent() {
                let _ = std::fs::remove_dir_all(dir);
            }
        }
    }

    fn send_frame(conn: &UnixStream) {
        (&*conn)
            .write_all(format!("{LINE}\n").as_bytes())
            .expect("frame");
    }

    /// The connection ends from the bridge's side, seen as sead sees it: frames keep coming (as they do
    /// every cycle, so the bridge's read never times out) until a write fails.
    fn closed_by_bridge(conn: &UnixStream) -> bool {
        let end = Instant::now() + BOUND;
        while Instant::now() < end {
            if (&*conn).write_all(format!("{LINE}\n").as_bytes()).is_err() {
                return true;
            }
            thread::sleep(Duration::from_millis(1));
        }
        false
    }

    /// The next event saying `what` (the feed thread reports after the socket ended).
    fn next_event(events: &Receiver<Event>, what: &str) -> Event {
        loop {
            let e = events.recv_timeout(BOUND).expect("the event");
            if e.message.contains(what) {
                return e;
            }
        }
    }

    fn start(sead: &FakeSead) -> (Arc<FrameFeed>, Receiver<String>, Receiver<Event>) {
        let feed = Arc::new(FrameFeed::default());
        let (frames, frames_rx) = channel();
        let (events, events_rx) = channel();
        let (f, path) = (feed.clone(), sead.path.clone());
        thread::spawn(move || {
            f.run(
                &path,
                |line| {
                    let _ = frames.send(line.message().to_string());
                },
                |e| {
                    let _ = events.send(e.clone());
                },
            )
        });
        (feed, frames_rx, events_rx)
    }

    #[test]
    fn frames_flow_from_the_first_subscription_until_the_last_one_leaves() {
        let sead = FakeSead::new("feed-open-close");
        let (feed, frames, events) = start(&sead);
        feed.subscribed(1, 10);
        let conn = sead.accept_subscriber();
        send_frame(&conn);
        let message = frames.recv_timeout(BOUND).expect("a frame");
        assert_eq!(
            message,
            LINE[7..LINE.len() - 1],
            "the inner object as sead wrote it"
        );

        feed.subscribed(2, 10);
        feed.unsubscribed(1, 10);
        // Client 2 still wants frames: the same connection goes on.
        send_frame(&conn);
        assert!(frames.recv_timeout(BOUND).is_ok());

        feed.unsubscribed(2, 10);
        assert!(closed_by_bridge(&conn), "the last unsubscription closes it");
        let closed = next_event(&events, "connection to sead closed");
        assert_eq!(closed.level, Level::Info);
        // The old connection's frames were all forwarded before it said so.
        while frames.try_recv().is_ok() {}

        // Asked again: a new connection.
        feed.subscribed(3, 10);
        let again = sead.accept_subscriber();
        send_frame(&again);
        assert!(frames.recv_timeout(BOUND).is_ok());
        feed.unsubscribed(3, 10);
        assert!(closed_by_bridge(&again));
    }

    #[test]
    fn a_lost_connection_is_opened_again_while_a_client_wants_frames() {
        let sead = FakeSead::new("feed-reconnect");
        let (feed, frames, events) = start(&sead);
        feed.subscribed(1, 10);
        let conn = sead.accept_subscriber();
        drop(conn); // sead restarts
        let conn = sead.accept_subscriber();
        send_frame(&conn);
        assert!(frames.recv_timeout(BOUND).is_ok());
        assert_eq!(
            next_event(&events, "frames from sead lost").level,
            Level::Error
        );
        feed.unsubscribed(1, 10);
        assert!(closed_by_bridge(&conn));
    }
}
