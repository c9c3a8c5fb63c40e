//! Service side. Telemetry to CSV, one row per cycle, on the non-real-time side. The column names are what
//! the plot code (`experiments::plot`) reads; columns added later (`axis`, the axis' index in the
//! configuration; `force_rate_hat`, F̂' in N/s) go at the end, so a reader by name or by position sees the
//! old columns unchanged. A `Recorder` blocks on its storage; it runs on its own
//! thread behind a bounded queue (`service::telemetry`), so a stalled disk loses rows, never telemetry.

use std::fs::OpenOptions;
use std::io::{self, BufWriter, Write};
use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};

use crate::rt::channels::Sample;

/// The header and rows are the wire crate's (generated from its value list, `sead_wire::telemetry`).
pub const HEADER: &str = sead_wire::CSV_HEADER;

/// Write one sample as a CSV row.
pub fn write_row(w: &mut impl Write, s: &Sample) -> io::Result<()> {
    crate::service::records::write_csv_row(w, s)
}

/// An open recording.
pub struct Recorder {
    path: PathBuf,
    out: BufWriter<Box<dyn Write + Send>>,
    rows: u64,
}

impl Recorder {
    /// Create a new file (never overwrites one) and write the header. An existing FIFO is written into (a
    /// live reader), opened without blocking: no reader yet is an error, not a wait.
    pub fn create(path: &Path) -> io::Result<Self> {
        let fifo = std::fs::metadata(path).is_ok_and(|m| m.file_type().is_fifo());
        let file = if fifo {
            use std::os::unix::fs::OpenOptionsExt;
            let f = OpenOptions::new()
                .write(true)
                .custom_flags(libc::O_NONBLOCK)
                .open(path)?;
            // Writes block again (on the recorder's own thread) once the reader is there.
            let flags =
                nix::fcntl::fcntl(&f, nix::fcntl::FcntlArg::F_GETFL).map_err(io::Error::from)?;
            let flags =
                nix::fcntl::OFlag::from_bits_truncate(flags) - nix::fcntl::OFlag::O_NONBLOCK;
            nix::fcntl::fcntl(&f, nix::fcntl::FcntlArg::F_SETFL(flags)).map_err(io::Error::from)?;
            f
        } else {
            OpenOptions::new().write(true).create_new(true).open(path)?
        };
        Self::to_writer(path, Box::new(file))
    }

    /// A recording into any writer (`path` names it in messages).
    pub fn to_writer(path: &Path, out: Box<dyn Write + Send>) -> io::Result<Self> {
        let mut out = BufWriter::new(out);
        writeln!(out, "{HEADER}")?;
        Ok(Self {
            path: path.to_path_buf(),
            out,
            rows: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }

    pub fn write(&mut self, s: &Sample) -> io::Result<()> {
        self.rows += 1;
        write_row(&mut self.out, s)
    }

    /// Flush and close.
    pub fn finish(mut self) -> io::Result<u64> {
        self.out.flush()?;
        Ok(self.rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ModeKind;
    use crate::rt::supervisor::{Fault, State};

    fn sample(state: State) -> Sample {
        Sample {
            cycle: 3,
            t_s: 0.003,
            ref_n: 1.5,
            force_n: 1.25,
            cmd_nm: -0.01,
            d_hat: 2.0,
            alpha_hat: 1e6,
            force_rate_hat: -42.5,
            state,
            mode: ModeKind::Tracking,
            wake_latency_ns: 12_345,
            compute_ns: 2_500,
            sensor_fresh: true,
            at_limit: false,
            voltage_enabled: true,
            axis: crate::io::actuator::Axis::FIRST,
            // What a test does not set is the idle sample's (so a field added to `Sample` needs no edit here).
            ..Sample::IDLE
        }
    }

    #[test]
    fn rows_match_the_header() {
        let mut buf = Vec::new();
        write_row(
            &mut buf,
            &sample(State::Fault {
                cause: Fault::SensorStale,
                drive_off: true,
            }),
        )
        .expect("write");
        let row = String::from_utf8(buf).expect("utf8");
        let cols: Vec<&str> = row.trim_end().split(',').collect();
        let names: Vec<&str> = HEADER.split(',').collect();
        assert_eq!(cols.len(), names.len());
        let col = |n: &str| cols[names.iter().position(|&h| h == n).expect("column")];
        assert_eq!(col("t_s"), "0.003000");
        assert_eq!(col("force_n"), "1.25");
        assert_eq!(col("state"), "fault");
        assert_eq!(col("fault"), "sensor-stale");
        assert_eq!(col("wake_latency_us"), "12.345");
        assert_eq!(col("force_rate_hat"), "-42.5");
    }

    #[test]
    fn a_recording_never_overwrites_and_is_flushed_on_finish() {
        let dir = std::env::temp_dir().join(format!("sead-rec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("r.csv");
        let _ = std::fs::remove_file(&path);
        let mut r = Recorder::create(&path).expect("create");
        for _ in 0..3 {
            r.write(&sample(State::Enabled)).expect("row");
        }
        assert!(
            Recorder::create(&path).is_err(),
            "an existing file is refused"
        );
        assert_eq!(r.finish().expect("finish"), 3);
        let text = std::fs::read_to_string(&path).expect("read");
        assert_eq!(text.lines().count(), 4);
        assert!(text.starts_with(HEADER));
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }

    #[test]
    fn a_fifo_is_recorded_into_once_it_has_a_reader_and_never_waited_on() {
        use std::io::Read;
        use std::os::unix::fs::OpenOptionsExt;
        let dir = std::env::temp_dir().join(format!("sead-rec-fifo-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("live.csv");
        let _ = std::fs::remove_file(&path);
        nix::unistd::mkfifo(&path, nix::sys::stat::Mode::from_bits_truncate(0o600))
            .expect("mkfifo");
        let t = std::time::Instant::now();
        assert!(
            Recorder::create(&path).is_err(),
            "no reader: refused, not waited for"
        );
        assert!(t.elapsed() < std::time::Duration::from_secs(1));
        let mut reader = OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(&path)
            .expect("reader");
        let mut r = Recorder::create(&path).expect("a FIFO with a reader");
        r.write(&sample(State::Enabled)).expect("row");
        assert_eq!(r.finish().expect("finish"), 1);
        let mut text = String::new();
        reader.read_to_string(&mut text).expect("read");
        assert!(
            text.starts_with(HEADER) && text.lines().count() == 2,
            "{text}"
        );
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }
}
