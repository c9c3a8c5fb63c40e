//! CiA 301 data types, with the ETG.2000 (ESI) names mapped onto them.

/// A CiA 301 basic data type. ESI bit types (BIT1..BIT8) have no CiA 301 code and are kept as `Bits`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataType {
    Boolean,
    Integer8,
    Integer16,
    Integer24,
    Integer32,
    Integer40,
    Integer48,
    Integer56,
    Integer64,
    Unsigned8,
    Unsigned16,
    Unsigned24,
    Unsigned32,
    Unsigned40,
    Unsigned48,
    Unsigned56,
    Unsigned64,
    Real32,
    Real64,
    VisibleString,
    OctetString,
    UnicodeString,
    TimeOfDay,
    TimeDifference,
    Domain,
    /// ESI `BITn`: n bits, no CiA 301 code.
    Bits(u8),
    /// A code (or ESI name) this crate does not know: vendor types, complex types (0x20..).
    Other(u16),
}

/// How a value of a data type is represented.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueKind {
    Unsigned(u32),
    Signed(u32),
    Real32,
    Real64,
    Text,
    Bytes,
}

const CODES: &[(u16, DataType)] = &[
    (0x01, DataType::Boolean),
    (0x02, DataType::Integer8),
    (0x03, DataType::Integer16),
    (0x04, DataType::Integer32),
    (0x05, DataType::Unsigned8),
    (0x06, DataType::Unsigned16),
    (0x07, DataType::Unsigned32),
    (0x08, DataType::Real32),
    (0x09, DataType::VisibleString),
    (0x0A, DataType::OctetString),
    (0x0B, DataType::UnicodeString),
    (0x0C, DataType::TimeOfDay),
    (0x0D, DataType::TimeDifference),
    (0x0F, DataType::Domain),
    (0x10, DataType::Integer24),
    (0x11, DataType::Real64),
    (0x12, DataType::Integer40),
    (0x13, DataType::Integer48),
    (0x14, DataType::Integer56),
    (0x15, DataType::Integer64),
    (0x16, DataType::Unsigned24),
    (0x18, DataType::Unsigned40),
    (0x19, DataType::Unsigned48),
    (0x1A, DataType::Unsigned56),
    (0x1B, DataType::Unsigned64),
];

/// ETG.2000 base type names (IEC 61131 style) and the CiA 301 type each stands for.
const ESI_NAMES: &[(&str, DataType)] = &[
    ("BOOL", DataType::Boolean),
    ("BIT", DataType::Boolean),
    ("SINT", DataType::Integer8),
    ("INT", DataType::Integer16),
    ("INT24", DataType::Integer24),
    ("DINT", DataType::Integer32),
    ("INT40", DataType::Integer40),
    ("INT48", DataType::Integer48),
    ("INT56", DataType::Integer56),
    ("LINT", DataType::Integer64),
    ("USINT", DataType::Unsigned8),
    ("BYTE", DataType::Unsigned8),
    ("UINT", DataType::Unsigned16),
    ("WORD", DataType::Unsigned16),
    ("UINT24", DataType::Unsigned24),
    ("UDINT", DataType::Unsigned32),
    ("DWORD", DataType::Unsigned32),
    ("UINT40", DataType::Unsigned40),
    ("UINT48", DataType::Unsigned48),
    ("UINT56", DataType::Unsigned56),
    ("ULINT", DataType::Unsigned64),
    ("LWORD", DataType::Unsigned64),
    ("BITARR8", DataType::Unsigned8),
    ("BITARR16", DataType::Unsigned16),
    ("BITARR32", DataType::Unsigned32),
    ("REAL", DataType::Real32),
    ("LREAL", DataType::Real64),
    ("TIME_OF_DAY", DataType::TimeOfDay),
    ("TIME_DIFFERENCE", DataType::TimeDifference),
];

impl DataType {
    pub fn from_code(code: u16) -> DataType {
        CODES
            .iter()
            .find(|(c, _)| *c == code)
            .map_or(DataType::Other(code), |(_, t)| *t)
    }

    /// The CiA 301 code; `None` for ESI bit types.
    pub fn code(self) -> Option<u16> {
        match self {
            DataType::Bits(_) => None,
            DataType::Other(c) => Some(c),
            t => CODES.iter().find(|(_, d)| *d == t).map(|(c, _)| *c),
        }
    }

    /// The type an ESI base-type name stands for: `UDINT`, `STRING(12)`, `OCTET_STRING`, `BIT3`, ...
    /// `None` for names that must be looked up in the file's own DataTypes.
    pub fn from_esi_name(name: &str) -> Option<DataType> {
        let n = name.trim().to_ascii_uppercase();
        if let Some((_, t)) = ESI_NAMES.iter().find(|(s, _)| *s == n) {
            return Some(*t);
        }
        if n.starts_with("STRING") {
            return Some(DataType::VisibleString);
        }
        if n.starts_with("OCTET_STRING") || n.starts_with("ARRAY [0..") && n.ends_with("OF BYTE") {
            return Some(DataType::OctetString);
        }
        if n.starts_with("UNICODE_STRING") {
            return Some(DataType::UnicodeString);
        }
        if let Some(bits) = n
            .strip_prefix("BIT")
            .and_then(|b| b.parse::<u8>().ok())
            .filter(|b| (1..=8).contains(b))
        {
            return Some(DataType::Bits(bits));
        }
        None
    }

    /// The ESI name of the type; strings take their length in bytes.
    pub fn esi_name(self, bytes: u32) -> String {
        match self {
            DataType::VisibleString => format!("STRING({bytes})"),
            DataType::OctetString => format!("OCTET_STRING({bytes})"),
            DataType::UnicodeString => format!("UNICODE_STRING({bytes})"),
            DataType::Bits(n) => format!("BIT{n}"),
            DataType::Domain => "DOMAIN".to_owned(),
            DataType::Other(c) => format!("DT{c:04X}"),
            t => ESI_NAMES
                .iter()
                .find(|(_, d)| *d == t)
                .map_or_else(|| format!("{t:?}"), |(s, _)| (*s).to_owned()),
        }
    }

    /// Bit size of fixed-size types.
    pub fn bit_size(self) -> Option<u32> {
        match self.kind() {
            ValueKind::Unsigned(b) | ValueKind::Signed(b) => Some(b),
            ValueKind::Real32 => Some(32),
            ValueKind::Real64 => Some(64),
            ValueKind::Text | ValueKind::Bytes => match self {
                DataType::TimeOfDay | DataType::TimeDifference => Some(48),
                _ => None,
            },
        }
    }

    pub fn kind(self) -> ValueKind {
        use DataType::*;
        match self {
            Boolean => ValueKind::Unsigned(1),
            Bits(n) => ValueKind::Unsigned(u32::from(n)),
            Integer8 => ValueKind::Signed(8),
            Integer16 => ValueKind::Signed(16),
            Integer24 => ValueKind::Signed(24),
            Integer32 => ValueKind::Signed(32),
            Integer40 => ValueKind::Signed(40),
            Integer48 => ValueKind::Signed(48),
            Integer56 => ValueKind::Signed(56),
            Integer64 => ValueKind::Signed(64),
            Unsigned8 => ValueKind::Unsigned(8),
            Unsigned16 => ValueKind::Unsigned(16),
            Unsigned24 => ValueKind::Unsigned(24),
            Unsigned32 => ValueKind::Unsigned(32),
            Unsigned40 => ValueKind::Unsigned(40),
            Unsigned48 => ValueKind::Unsigned(48),
            Unsigned56 => ValueKind::Unsigned(56),
            Unsigned64 => ValueKind::Unsigned(64),
            Real32 => ValueKind::Real32,
            Real64 => ValueKind::Real64,
            VisibleString | UnicodeString => ValueKind::Text,
            OctetString | TimeOfDay | TimeDifference => ValueKind::Bytes,
            Domain | Other(_) => ValueKind::Text,
        }
    }
}
