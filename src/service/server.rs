//! Service side. The control socket: a bounded number of client slots (each a thread with a small stack,
//! read and write timeouts), one overflow thread that lets any further connection ask `status` or
//! `disable` once, the disable line into the loop that no other request can hold up, command ids without a
//! lock held across waits and acknowledgements routed to the client that asked, and telemetry fan-out to
//! the recorder and subscribers. Requests are validated here and applied by the loop, which also owns the
//! running gains and the command lease.

mod shared;
mod socket;

pub use shared::{Outcome, Peer, Session, Shared};
pub use socket::{
    CLIENT_STACK_BYTES, IDLE_TIMEOUT, MAX_LINE, OVERFLOW_CONNECTIONS, OVERFLOW_DEADLINE,
    ServerError, WRITE_TIMEOUT, bind, client, serve,
};
