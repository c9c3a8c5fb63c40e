//! sead's test rigs, in one place (dev-only; `tests/` and `benches/` use it, nothing ships it):
//!
//! - [`alloc`]: the counting global allocator of the zero-allocation tests and benches (`sead::counting_alloc`);
//! - [`process`]: the `sead`, `seactl` and `sea-sim` binaries: a temp directory, a shipped config with its
//!   socket moved into it, `sead` started and waited for (killed on drop), `seactl` and socket requests,
//!   a copy of a binary that another user can run;
//! - [`inproc`]: the daemon in-process (the real loop on the embedded simulator, the socket's request
//!   handling, the telemetry fan-out), and the recording / replaying buses;
//! - [`vcan`]: `sea-sim run` on a vcan interface, and the guest's `sead` configuration;
//! - [`harness`], [`frames`]: the project's master over a `Bus`, and frame-level `SimBus` helpers;
//! - [`bus`]: a scripted CiA 402 drive; [`esc`]: the emulated ESC's in-process wire for ethercrab;
//! - [`failsafe`]: the `Watched` actuators of the fail-safe tests; [`replay`]: what a recording holds.

pub use sead::counting_alloc as alloc;
pub mod bus;
pub mod esc;
pub mod failsafe;
pub mod frames;
pub mod harness;
pub mod inproc;
pub mod process;
pub mod replay;
pub mod vcan;
