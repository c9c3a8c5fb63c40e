//! 1 kHz path. The fixed-capacity containers: storage sized at compile time, no allocation, a full
//! container refuses (and counts) instead of growing.

pub mod fifo;
pub mod vec;

pub use fifo::Fifo;
pub use vec::FixedVec;
