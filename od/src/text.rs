//! Bytes to text before parsing: vendors' files come as UTF-8 (with or without BOM), UTF-16 with BOM,
//! or Latin-1 (ISO 8859-1: every byte is the code point of the same number).

/// Decodes a file: a BOM decides; else valid UTF-8 is UTF-8; else Latin-1. `latin1_declared` (an XML
/// declaration naming ISO-8859-1 or windows-1252) forces Latin-1 even if the bytes happen to be UTF-8.
pub fn decode(bytes: &[u8], latin1_declared: bool) -> String {
    if let Some(rest) = bytes.strip_prefix(&[0xEF, 0xBB, 0xBF]) {
        return String::from_utf8_lossy(rest).into_owned();
    }
    if let Some(rest) = bytes.strip_prefix(&[0xFF, 0xFE]) {
        return utf16(rest, u16::from_le_bytes);
    }
    if let Some(rest) = bytes.strip_prefix(&[0xFE, 0xFF]) {
        return utf16(rest, u16::from_be_bytes);
    }
    match std::str::from_utf8(bytes) {
        Ok(s) if !latin1_declared => s.to_owned(),
        _ => latin1(bytes),
    }
}

pub fn latin1(bytes: &[u8]) -> String {
    bytes.iter().map(|b| char::from(*b)).collect()
}

fn utf16(bytes: &[u8], f: fn([u8; 2]) -> u16) -> String {
    let units = bytes.chunks_exact(2).map(|p| f([p[0], p[1]]));
    char::decode_utf16(units)
        .map(|r| r.unwrap_or(char::REPLACEMENT_CHARACTER))
        .collect()
}

/// Latin-1 bytes of a text; `None` if a character is outside Latin-1.
pub fn encode_latin1(s: &str) -> Option<Vec<u8>> {
    s.chars().map(|c| u8::try_from(u32::from(c)).ok()).collect()
}

/// Whether an XML declaration (the first line) names a Latin-1 family encoding.
pub fn xml_declares_latin1(bytes: &[u8]) -> bool {
    let head: String = latin1(&bytes[..bytes.len().min(200)]).to_ascii_lowercase();
    let Some(decl) = head
        .strip_prefix("<?xml")
        .and_then(|h| h.split("?>").next())
    else {
        return false;
    };
    [
        "iso-8859-1",
        "iso8859-1",
        "latin1",
        "latin-1",
        "windows-1252",
        "cp1252",
    ]
    .iter()
    .any(|e| decl.contains(e))
}
