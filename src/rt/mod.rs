//! 1 kHz path. The real-time side: what runs on the 1 kHz thread (the cycle, the supervisor, the limiter, the
//! runner, the queues to the rest, the histograms; its OS calls are `crate::os`). No allocation, no lock,
//! no blocking after start-up.

mod axis;
pub mod channels;
pub mod command;
pub mod cycle;
pub mod histogram;
pub mod lease;
pub mod limiter;
pub mod messages;
pub mod params;
pub mod probe;
pub mod runner;
pub mod sample;
pub mod seqlock;
pub mod smoothness;
pub mod snapshot;
pub mod status;
pub mod supervisor;
