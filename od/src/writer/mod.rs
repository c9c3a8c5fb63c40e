//! Writes a model back as EDS/DCF text or ESI XML, for tests and fixtures (the property tests write
//! generated dictionaries and read them back). Not a commissioning tool: it writes what the model holds.

mod eds;
mod esi;

pub use eds::eds_text;
pub use esi::esi_text;

/// How the text is put into bytes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Encoding {
    /// CRLF line ends (as most vendors' tools write them) instead of LF.
    pub crlf: bool,
    /// ISO 8859-1 instead of UTF-8.
    pub latin1: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("{0:?} has a character outside Latin-1")]
    NotLatin1(String),
}

pub(crate) fn encode(text: &str, enc: Encoding) -> Result<Vec<u8>, WriteError> {
    let text = if enc.crlf {
        text.replace('\n', "\r\n")
    } else {
        text.to_owned()
    };
    if enc.latin1 {
        crate::text::encode_latin1(&text).ok_or_else(|| {
            let bad = text
                .lines()
                .find(|l| crate::text::encode_latin1(l).is_none())
                .unwrap_or_default();
            WriteError::NotLatin1(bad.to_owned())
        })
    } else {
        Ok(text.into_bytes())
    }
}

/// An EDS (or, with commissioning data and parameter values, a DCF) as bytes.
pub fn write_eds(od: &crate::ObjectDictionary, enc: Encoding) -> Result<Vec<u8>, WriteError> {
    encode(&eds_text(od), enc)
}

/// An EtherCATInfo file with these devices (the vendor taken from the first) as bytes.
pub fn write_esi(devices: &[crate::EsiDevice], enc: Encoding) -> Result<Vec<u8>, WriteError> {
    encode(&esi_text(devices, enc.latin1), enc)
}
