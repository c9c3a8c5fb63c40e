//! The physical SEA plant: motor + ball screw + linear spring (eqs 1-5, Table 1), screw friction shaped like
//! (62), the drive's current loop, a link with a human at it, and the sensors a controller sees.
//!
//! This is not the controller's ultra-local model: the controllers only ever see `SensorSample`s. Pure: the
//! caller passes `dt`; nothing here reads a clock, does IO or allocates in `step` / `sample`.
//!
//! ```
//! use sead::plant::{HumanMotion, Sea, SeaParams, SensorParams};
//! let mut sea = Sea::new(SeaParams::default(), SensorParams::default(), HumanMotion::Fixed, 1);
//! for _ in 0..1000 {
//!     sea.step(1.0, 1e-3); // 1 A for 1 s
//! }
//! let raw = sea.sample();
//! let force = sea.sensor_params().force_from_adc(raw.spring_adc, sea.params().spring_stiffness_n_per_m);
//! assert!((force - sea.state().force_n).abs() < 2.0);
//! ```

mod dynamics;
mod friction;
mod human;
mod noise;
mod params;
mod sea;
mod sensors;

pub use friction::screw_friction_torque_nm;
pub use human::HumanMotion;
pub(crate) use noise::SplitMix64;
pub use params::{DriveParams, FrictionParams, HumanParams, LinkParams, PlantError, SeaParams};
pub use sea::{PlantState, Sea};
pub use sensors::{ADC_MAX, SensorParams, SensorSample};
