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
//! into data and never talks to a device (tests/floor.rs holds it).
//!
//! Decisions:
//! - EDS/DCF: a small hand-written INI tokenizer ([`eds`]), because the INI crates give no line numbers
//!   for values and CiA 306 has its own rules (case-insensitive names, `;` comments, octal literals,
//!   `$NODEID` expressions, CompactSubObj). ESI: roxmltree (positions for errors, no dependencies).
//! - Text is decoded before parsing: UTF-8 with or without BOM, UTF-16 with BOM, else Latin-1; an XML
//!   declaration naming ISO-8859-1/windows-1252 forces Latin-1. CRLF is accepted everywhere.
//! - A DCF keeps both values of each sub-object: `default` (the device's) and `parameter` (the node's);
//!   [`ValueSel`] picks. `$NODEID+n` stays a [`Value::NodeIdPlus`] until [`ObjectDictionary::resolve`].
//! - Sm attribute vs 0x1C12/0x1C13 default: with CoE `PdoAssign` the `Sm` attributes win (the master
//!   writes the assignment), without it the dictionary default wins where it names any PDO; the other
//!   list is returned as a disagreement for the plan ([`EsiDevice::default_assignment`]).
//! - InitCmds are parsed and shown, never replayed ([`EsiDevice::init_cmd_plan`]).
//! - Torque scale: CiA 402 semantics (0x6076 in mNm, 0x6071/0x6077 per mille), an ESI `Unit` on 0x6076
//!   where given, and one named vendor rule (maxon EPOS4: µNm, 0x3001 motor data); otherwise "not
//!   given" and the axis config must state it ([`units`]).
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
pub mod index;
pub mod model;
pub mod text;
pub mod units;
pub mod writer;

pub use error::{Error, Location, Result};
pub use model::*;
