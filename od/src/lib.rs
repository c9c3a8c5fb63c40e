//! sead-od: the object-dictionary model of a CiA 402 drive and the readers of its vendor's description.
//!
//! - [`model`]: [`ObjectDictionary`] (identity, objects and sub-objects with typed default and parameter
//!   values, limits, ObjFlags), PDO maps with bit offsets, 0x6502 modes, and the EtherCAT part
//!   ([`EsiDevice`]: sync managers, DC op modes, CoE flags, InitCmds).
//! - [`eds`]: CiA 306 EDS and DCF. [`esi`]: ETG.2000 EtherCATInfo XML, several devices per file.
//! - [`units`]: the device's torque scale (Nm per unit of 0x6071/0x6077), with its source.
//! - [`writer`]: a model back to EDS/DCF text or ESI XML (CRLF, Latin-1), for tests and fixtures.
//!
//! Architecture invariant: this crate imports nothing of sead (io, sim, rt, service); it reads files
//! into data and never talks to a device.
//!
//! ```no_run
//! let od = sead_od::eds::read(std::path::Path::new("drive.dcf"))?;
//! let modes = od.supported_modes(sead_od::ValueSel::Commissioned);
//! let scale = sead_od::units::torque_scale(&od, sead_od::ValueSel::Commissioned);
//! println!("{modes:?} {:?}", scale.nm_per_unit());
//! # Ok::<(), sead_od::Error>(())
//! ```

pub mod dump;
pub mod eds;
pub mod error;
pub mod esi;
pub mod model;
pub mod text;
pub mod units;
pub mod writer;

pub use error::{Error, Location, Result};
pub use model::*;
