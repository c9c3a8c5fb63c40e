//! 1 kHz path. The actuators' inputs and outputs: transports (`can`), protocols (`canopen`, the sensor board
//! in `sensor`), the drive profile every drive transport shares (`cia402`), and the tap that shows a
//! recording what went over the wire (`frame_tap`).

pub mod actuator;
pub mod can;
pub mod can_actuators;
pub mod canopen;
pub mod cia402;
pub mod ethercat;
pub mod frame_tap;
pub mod sensor;
