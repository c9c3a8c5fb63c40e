//! Values typed by their data type, and the literal syntaxes of CiA 306 and ETG.2000.

use super::datatype::{DataType, ValueKind};

/// A default, parameter or limit value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Unsigned(u64),
    Signed(i64),
    Real(f64),
    Text(String),
    Bytes(Vec<u8>),
    /// CiA 306 `$NODEID+offset`: stays an expression until the node id is known ([`Value::resolve`]).
    NodeIdPlus(u64),
}

impl Value {
    /// The value for a node; expressions become numbers, everything else is unchanged.
    pub fn resolve(&self, node_id: u8) -> Value {
        match self {
            Value::NodeIdPlus(off) => Value::Unsigned(off.wrapping_add(u64::from(node_id))),
            v => v.clone(),
        }
    }

    /// An integer value as u64 (signed values as their two's-complement bits); `None` for expressions,
    /// reals, text and bytes.
    pub fn as_u64(&self) -> Option<u64> {
        match *self {
            Value::Unsigned(v) => Some(v),
            Value::Signed(v) => Some(v as u64),
            _ => None,
        }
    }

    pub fn as_i64(&self) -> Option<i64> {
        match *self {
            Value::Unsigned(v) => i64::try_from(v).ok(),
            Value::Signed(v) => Some(v),
            _ => None,
        }
    }

    /// A number as f64 (integers and reals).
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Unsigned(v) => Some(v as f64),
            Value::Signed(v) => Some(v as f64),
            Value::Real(v) => Some(v),
            _ => None,
        }
    }
}

/// What a literal of this kind must look like, for error messages.
pub fn expected_literal(dt: DataType) -> String {
    match dt.kind() {
        ValueKind::Unsigned(b) => {
            format!("an unsigned {b}-bit integer (decimal, 0x hex, 0 octal) or $NODEID+n")
        }
        ValueKind::Signed(b) => {
            format!("a signed {b}-bit integer (decimal, or 0x hex two's complement)")
        }
        ValueKind::Real32 | ValueKind::Real64 => "a real number".to_owned(),
        ValueKind::Text => "text".to_owned(),
        ValueKind::Bytes => "hex bytes".to_owned(),
    }
}

/// Parses an unsigned literal: `0x` hex, a leading `0` octal (CiA 306 §4.6.1; a literal that is no valid
/// octal, like `08`, is read as decimal), else decimal; ESI's `#x` hex too.
pub fn parse_uint(s: &str) -> Option<u64> {
    let s = s.trim();
    if let Some(h) = s
        .strip_prefix("0x")
        .or_else(|| s.strip_prefix("0X"))
        .or_else(|| s.strip_prefix("#x"))
        .or_else(|| s.strip_prefix("#X"))
    {
        return u64::from_str_radix(h, 16).ok();
    }
    let octal = s.len() > 1 && s.starts_with('0') && s.bytes().all(|b| b.is_ascii_digit());
    if let Some(v) = octal
        .then(|| u64::from_str_radix(&s[1..], 8).ok())
        .flatten()
    {
        return Some(v);
    }
    s.parse::<u64>().ok()
}

fn is_radix_literal(s: &str) -> bool {
    let s = s.trim();
    s.starts_with("0x") || s.starts_with("0X") || s.starts_with("#x") || s.starts_with("#X")
}

fn fits_unsigned(v: u64, bits: u32) -> bool {
    bits >= 64 || v < (1u64 << bits)
}

fn sign_extend(v: u64, bits: u32) -> i64 {
    if bits >= 64 {
        return v as i64;
    }
    let shift = 64 - bits;
    ((v << shift) as i64) >> shift
}

fn parse_signed(s: &str, bits: u32) -> Option<i64> {
    let s = s.trim();
    // A hex literal in a signed type is the value's bit pattern in its width (0xF040 in INT16 is -4000).
    if is_radix_literal(s) {
        let raw = parse_uint(s)?;
        return fits_unsigned(raw, bits).then(|| sign_extend(raw, bits));
    }
    let (neg, digits) = match s.strip_prefix('-') {
        Some(d) => (true, d),
        None => (false, s.strip_prefix('+').unwrap_or(s)),
    };
    let mag = if is_radix_literal(digits) {
        parse_uint(digits)?
    } else {
        digits.parse::<u64>().ok()?
    };
    let v = if neg {
        0i64.checked_sub_unsigned(mag)?
    } else {
        i64::try_from(mag).ok()?
    };
    let (min, max) = if bits >= 64 {
        (i64::MIN, i64::MAX)
    } else {
        (-(1i64 << (bits - 1)), (1i64 << (bits - 1)) - 1)
    };
    (min..=max).contains(&v).then_some(v)
}

/// Hex digit pairs (whitespace between them allowed) as bytes.
pub fn parse_hex_bytes(s: &str) -> Option<Vec<u8>> {
    let digits: Vec<u8> = s.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
    if !digits.len().is_multiple_of(2) {
        return None;
    }
    digits
        .chunks(2)
        .map(|p| {
            let h = std::str::from_utf8(p).ok()?;
            u8::from_str_radix(h, 16).ok()
        })
        .collect()
}

/// `$NODEID+0x180`, `$NodeID + 0x180`, `0x180+$NODEID`, `$NODEID` (CiA 306 §4.6.3).
fn parse_node_id_expr(s: &str) -> Option<Option<u64>> {
    let compact: String = s.chars().filter(|c| !c.is_whitespace()).collect();
    let upper = compact.to_ascii_uppercase();
    let pos = upper.find("$NODEID")?;
    let rest = format!("{}{}", &compact[..pos], &compact[pos + 7..]);
    let rest = rest.trim_matches('+');
    if rest.is_empty() {
        return Some(Some(0));
    }
    Some(parse_uint(rest))
}

/// Reads a CiA 306 (EDS/DCF) literal of a data type. `Err` carries what was expected.
pub fn parse_eds_value(s: &str, dt: DataType) -> Result<Value, String> {
    let s = s.trim();
    if let Some(expr) = parse_node_id_expr(s) {
        return expr
            .map(Value::NodeIdPlus)
            .ok_or_else(|| "$NODEID+<unsigned integer>".to_owned());
    }
    parse_typed(s, dt).ok_or_else(|| expected_literal(dt))
}

/// Reads an ESI (ETG.2000) `DefaultValue`/`MinValue`/`MaxValue` literal: `#x` hex or decimal.
pub fn parse_esi_value(s: &str, dt: DataType) -> Result<Value, String> {
    parse_typed(s.trim(), dt).ok_or_else(|| expected_literal(dt))
}

fn parse_typed(s: &str, dt: DataType) -> Option<Value> {
    match dt.kind() {
        ValueKind::Unsigned(bits) => {
            let v = match s.to_ascii_lowercase().as_str() {
                "true" if bits == 1 => 1,
                "false" if bits == 1 => 0,
                _ => parse_uint(s)?,
            };
            fits_unsigned(v, bits).then_some(Value::Unsigned(v))
        }
        ValueKind::Signed(bits) => parse_signed(s, bits).map(Value::Signed),
        ValueKind::Real32 | ValueKind::Real64 => {
            if is_radix_literal(s) {
                // A hex real is its IEEE bit pattern.
                let raw = parse_uint(s)?;
                return Some(Value::Real(if dt.kind() == ValueKind::Real32 {
                    f64::from(f32::from_bits(u32::try_from(raw).ok()?))
                } else {
                    f64::from_bits(raw)
                }));
            }
            s.parse::<f64>().ok().map(Value::Real)
        }
        ValueKind::Text => Some(Value::Text(s.to_owned())),
        ValueKind::Bytes => {
            let hex = s
                .strip_prefix("0x")
                .or_else(|| s.strip_prefix("0X"))
                .unwrap_or(s);
            Some(parse_hex_bytes(hex).map_or_else(|| Value::Text(s.to_owned()), Value::Bytes))
        }
    }
}

/// Reads an ESI `DefaultData`: the value's bytes, little-endian, as hex digits.
pub fn parse_esi_data(s: &str, dt: DataType) -> Result<Value, String> {
    let bytes =
        parse_hex_bytes(s.trim()).ok_or_else(|| "an even number of hex digits".to_owned())?;
    decode_le(&bytes, dt)
        .ok_or_else(|| format!("{} in little-endian hex bytes", expected_literal(dt)))
}

/// A value from its little-endian bytes (ESI DefaultData, InitCmd Data).
pub fn decode_le(bytes: &[u8], dt: DataType) -> Option<Value> {
    let int = || {
        (bytes.len() <= 8).then(|| {
            bytes
                .iter()
                .rev()
                .fold(0u64, |acc, b| (acc << 8) | u64::from(*b))
        })
    };
    match dt.kind() {
        // A BOOL's byte is true when non-zero (ESI writes whole bytes for 1-bit types).
        ValueKind::Unsigned(1) => Some(Value::Unsigned(u64::from(int()? != 0))),
        ValueKind::Unsigned(bits) => {
            let v = int()?;
            fits_unsigned(v, bits).then_some(Value::Unsigned(v))
        }
        ValueKind::Signed(bits) => {
            let v = int()?;
            // Sign-extend from the bytes given, which may be fewer than the type's width.
            let width = bits.min(u32::try_from(bytes.len() * 8).ok()?).max(1);
            Some(Value::Signed(sign_extend(v, width)))
        }
        ValueKind::Real32 => {
            let b: [u8; 4] = bytes.try_into().ok()?;
            Some(Value::Real(f64::from(f32::from_le_bytes(b))))
        }
        ValueKind::Real64 => {
            let b: [u8; 8] = bytes.try_into().ok()?;
            Some(Value::Real(f64::from_le_bytes(b)))
        }
        ValueKind::Text => {
            let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
            let t = &bytes[..end];
            Some(Value::Text(match std::str::from_utf8(t) {
                Ok(s) => s.to_owned(),
                Err(_) => t.iter().map(|b| char::from(*b)).collect(),
            }))
        }
        ValueKind::Bytes => Some(Value::Bytes(bytes.to_vec())),
    }
}

/// Little-endian bytes of a value in a type of `bits` (ESI DefaultData); `None` for expressions.
pub fn encode_le(v: &Value, dt: DataType, bits: u32) -> Option<Vec<u8>> {
    let n = usize::try_from(bits.div_ceil(8)).ok()?;
    match v {
        Value::Unsigned(x) => Some(x.to_le_bytes()[..n.min(8)].to_vec()),
        Value::Signed(x) => Some(x.to_le_bytes()[..n.min(8)].to_vec()),
        Value::Real(x) => Some(if dt.kind() == ValueKind::Real32 {
            (*x as f32).to_le_bytes().to_vec()
        } else {
            x.to_le_bytes().to_vec()
        }),
        Value::Text(s) => Some(s.as_bytes().to_vec()),
        Value::Bytes(b) => Some(b.clone()),
        Value::NodeIdPlus(_) => None,
    }
}

/// A value as a CiA 306 literal.
pub fn format_eds_value(v: &Value) -> String {
    match v {
        Value::Unsigned(x) => format!("0x{x:X}"),
        Value::Signed(x) => x.to_string(),
        Value::Real(x) => format!("{x:?}"),
        Value::Text(s) => s.clone(),
        Value::Bytes(b) => b.iter().map(|x| format!("{x:02X}")).collect(),
        Value::NodeIdPlus(off) => format!("$NODEID+0x{off:X}"),
    }
}
