//! Service side (the recorder thread; blocking storage IO, never the 1 kHz loop). What a recording writes
//! into, chosen by the file's extension: `.csv` → [`Recorder`] (samples only), `.mcap` →
//! [`McapRecorder`] (samples, the notes: status, commands, and the raw frames).

use std::path::Path;

use crate::io::frame_tap::TappedFrame;
use crate::rt::channels::Sample;
use crate::service::mcap_messages::{ConfigSource, Note};
use crate::service::mcap_recorder::{Dropped, McapRecorder};
use crate::service::recorder::Recorder;

/// A recording's file format, named by its extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Csv,
    Mcap,
}

impl Format {
    /// The format `path`'s extension names, if any.
    pub fn of(path: &str) -> Option<Self> {
        match Path::new(path).extension()?.to_str()? {
            "csv" => Some(Self::Csv),
            "mcap" => Some(Self::Mcap),
            _ => None,
        }
    }
}

/// What goes through a recording's queue.
#[derive(Clone, Debug, PartialEq)]
// Samples are nearly every entry: boxing them would allocate 1000 times a second per axis.
#[allow(clippy::large_enum_variant)]
pub enum Entry {
    Sample(Sample),
    Note(Note),
    /// Frames the transports tapped (MCAP only); `origin_ns` puts them on the loop's time line.
    Frames {
        origin_ns: u64,
        frames: Vec<TappedFrame>,
    },
}

/// An open recording of either format.
pub enum Sink {
    Csv(Recorder),
    Mcap(Box<McapRecorder>),
}

impl From<Recorder> for Sink {
    fn from(r: Recorder) -> Self {
        Self::Csv(r)
    }
}

impl Sink {
    /// Create the file `path` names in the format its extension names.
    pub fn open(path: &Path, config: Option<&ConfigSource>) -> Result<Self, String> {
        let name = path.display();
        match Format::of(&path.to_string_lossy()) {
            Some(Format::Csv) => Recorder::create(path)
                .map(Self::Csv)
                .map_err(|e| format!("{name}: {e}")),
            Some(Format::Mcap) => McapRecorder::create(path, config)
                .map(|r| Self::Mcap(Box::new(r)))
                .map_err(|e| format!("{name}: {e}")),
            None => Err(format!("{name}: a recording is a .csv or a .mcap file")),
        }
    }

    pub fn path(&self) -> &Path {
        match self {
            Self::Csv(r) => r.path(),
            Self::Mcap(r) => r.path(),
        }
    }

    /// Whether the format keeps notes (status, commands); the fan-out queues none for CSV.
    pub fn takes_notes(&self) -> bool {
        matches!(self, Self::Mcap(_))
    }

    pub fn write(&mut self, e: &Entry) -> Result<(), String> {
        match (self, e) {
            (Self::Csv(r), Entry::Sample(s)) => r.write(s).map_err(|e| e.to_string()),
            (Self::Csv(_), Entry::Note(_) | Entry::Frames { .. }) => Ok(()),
            (Self::Mcap(r), Entry::Sample(s)) => r.write_sample(s).map_err(|e| e.to_string()),
            (Self::Mcap(r), Entry::Note(n)) => r.write_note(n).map_err(|e| e.to_string()),
            (Self::Mcap(r), Entry::Frames { origin_ns, frames }) => r
                .write_frames(frames, *origin_ns)
                .map_err(|e| e.to_string()),
        }
    }

    /// Nothing came for a while: put what is written on storage (MCAP: close the chunk).
    pub fn idle(&mut self) -> Result<(), String> {
        match self {
            Self::Csv(_) => Ok(()),
            Self::Mcap(r) => r.close_chunk().map_err(|e| e.to_string()),
        }
    }

    /// Samples written.
    pub fn rows(&self) -> u64 {
        match self {
            Self::Csv(r) => r.rows(),
            Self::Mcap(r) => r.rows(),
        }
    }

    /// Flush and close (MCAP: the counts, summary and indexes); the samples written.
    pub fn finish(self, dropped: Dropped) -> Result<u64, String> {
        match self {
            Self::Csv(r) => r.finish().map_err(|e| e.to_string()),
            Self::Mcap(r) => r
                .finish(dropped)
                .map(|(s, _)| s.telemetry_messages)
                .map_err(|e| e.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_format_follows_the_extension() {
        assert_eq!(Format::of("/tmp/a.csv"), Some(Format::Csv));
        assert_eq!(Format::of("/tmp/a.mcap"), Some(Format::Mcap));
        assert_eq!(Format::of("/tmp/a.mcap.txt"), None);
        assert_eq!(Format::of("/tmp/mcap"), None);
        assert_eq!(Format::of("/tmp/a.MCAP"), None);
    }

    #[test]
    fn an_unknown_extension_is_refused_naming_the_file() {
        let e = Sink::open(Path::new("/nonexistent/x.txt"), None)
            .err()
            .expect("refused");
        assert!(
            e.contains("/nonexistent/x.txt") && e.contains(".mcap"),
            "{e}"
        );
    }
}
