//! Typed errors: each names the file, the line (EDS) or element path and line (ESI), and what was expected.

use std::fmt;

/// Where in a file an error is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// An INI line (1-based) and the section or key it belongs to.
    Line { line: u32, context: String },
    /// An XML element path such as `EtherCATInfo/Descriptions/Devices/Device[3]/RxPdo[2]/Index`, and its line.
    Element { path: String, line: u32 },
    /// A whole object or file, no single line (e.g. a PDO map whose entries disagree).
    Object(String),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line { line, context } => write!(f, "line {line} ({context})"),
            Location::Element { path, line } => write!(f, "line {line}, {path}"),
            Location::Object(what) => write!(f, "{what}"),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {at}: expected {expected}, found {found:?}")]
    Parse {
        file: String,
        at: Location,
        expected: String,
        found: String,
    },
    #[error("{file}: XML not well-formed at line {line}: {message}")]
    Xml {
        file: String,
        line: u32,
        message: String,
    },
    #[error("{file}: device {requested} requested, the file describes {count} (0-based)")]
    NoSuchDevice {
        file: String,
        requested: usize,
        count: usize,
    },
}

impl Error {
    pub(crate) fn parse(
        file: &str,
        at: Location,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> Self {
        Error::Parse {
            file: file.to_owned(),
            at,
            expected: expected.into(),
            found: found.into(),
        }
    }
}

pub type Result<T> = std::result::Result<T, Error>;
