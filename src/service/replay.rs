//! Service side (offline; never the 1 kHz loop). Exact replay of an MCAP recording (`sea-sim replay`):
//! the same `ControlCycle` built from the recorded configuration text, restored from the recorded
//! snapshot, stepped with no clock and no bus over `ReplayIo`, which serves each cycle's recorded inputs;
//! every recorded command is applied again at the boundary (and in the order) the loop applied it, the
//! disable line, lease renewals / hang-ups and a safe stop at the cycles they reached the loop. Per cycle
//! and axis the replayed `cmd_nm` and `ref_n` (bit for bit), state and mode are compared with the
//! recorded ones. With another configuration the commands are compared as an open-loop difference
//! (the recorded forces came from the recorded commands, not from the new ones).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::io::actuator::{ActuatorIo, Axis, DriveCommand, Feedback, LinkReport, MAX_AXES};
use crate::rt::channels::Channels;
use crate::rt::cycle::{ControlCycle, CycleError, RestoreError};
use crate::rt::snapshot::LoopSnapshot;
use crate::service::config::{ConfigError, Settings};
use crate::service::mcap_messages::{
    APPLIED_TOPIC, AppliedMessage, BUILD_METADATA, CONFIG_METADATA, InputsMessage, SNAPSHOT_TOPIC,
    build_id, inputs_topic,
};

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("not an MCAP file: {0}")]
    NotMcap(String),
    #[error("{topic} message {sequence}: {error}")]
    Decode {
        topic: String,
        sequence: u32,
        error: String,
    },
    #[error("the recording carries no configuration (attachment with `sead.config`)")]
    NoConfig,
    #[error(
        "the recording has no loop snapshot ({SNAPSHOT_TOPIC}): recorded by a sead without exact \
         replay, or its recording never started; it cannot be replayed"
    )]
    NoSnapshot,
    #[error(
        "the recording has no loop inputs (/sead/axis<N>/inputs): recorded by a sead without exact \
         replay; it cannot be replayed"
    )]
    NoInputs,
    #[error("the recording has no build record (`{BUILD_METADATA}`); it cannot be replayed")]
    NoBuild,
    #[error(
        "recorded by sead {recorded}, this is {this}: a replay by another build is not exact \
         (--other-build runs it and labels the comparison)"
    )]
    OtherBuild { recorded: String, this: String },
    #[error("configuration: {0}")]
    Config(#[from] ConfigError),
    #[error("building the loop: {0}")]
    Cycle(#[from] CycleError),
    #[error("restoring the snapshot: {0}")]
    Restore(#[from] RestoreError),
    #[error("the snapshot is of cycle {snapshot}, the first recorded inputs of cycle {inputs}")]
    SnapshotCycle { snapshot: u64, inputs: u64 },
}

/// A recording as a replay needs it.
pub struct Recorded {
    pub config_text: String,
    /// `sead.build` as recorded (`version`, `commit`).
    pub build: BTreeMap<String, String>,
    pub snapshot: LoopSnapshot,
    /// Per cycle, one record per axis (in axis order; an axis missing leaves a `None`).
    pub cycles: BTreeMap<u64, [Option<InputsMessage>; MAX_AXES]>,
    /// Every command the loop applied at or after the snapshot's cycle, by (cycle, order).
    pub applied: BTreeMap<(u64, u8), AppliedMessage>,
    /// The file was cut (not finished): read up to its last complete chunk.
    pub cut: Option<String>,
}

fn describe(build: &BTreeMap<String, String>) -> String {
    let v = build.get("version").map_or("?", String::as_str);
    match build.get("commit").map(String::as_str) {
        Some(c) if !c.is_empty() => format!("{v} ({c})"),
        _ => v.to_string(),
    }
}

fn decode<T: serde::de::DeserializeOwned>(
    topic: &str,
    sequence: u32,
    data: &[u8],
) -> Result<T, ReplayError> {
    ciborium::from_reader(data).map_err(|e| ReplayError::Decode {
        topic: topic.to_string(),
        sequence,
        error: e.to_string(),
    })
}

/// Read what a replay needs from the bytes of a recording (finished or cut).
pub fn read_recording(mcap: &[u8]) -> Result<Recorded, ReplayError> {
    if !mcap.starts_with(mcap::MAGIC) {
        return Err(ReplayError::NotMcap("no MCAP magic at its start".into()));
    }
    let opts = mcap::read::Options::IgnoreEndMagic.into();
    let mut config_text = None;
    let mut build = None;
    let mut cut = None;
    for r in mcap::read::LinearReader::new_with_options(mcap, opts)
        .map_err(|e| ReplayError::NotMcap(e.to_string()))?
    {
        match r {
            Ok(mcap::records::Record::Metadata(m)) if m.name == BUILD_METADATA => {
                build = Some(m.metadata)
            }
            Ok(mcap::records::Record::Attachment { header, data, .. })
                if header.media_type == "application/toml" =>
            {
                config_text = Some(String::from_utf8_lossy(&data).into_owned());
            }
            Ok(_) => {}
            Err(e) => {
                cut = Some(e.to_string());
                break;
            }
        }
    }
    let _ = CONFIG_METADATA;
    let config_text = config_text.ok_or(ReplayError::NoConfig)?;
    let build = build.ok_or(ReplayError::NoBuild)?;
    let topics: Vec<String> = (0..MAX_AXES)
        .filter_map(Axis::new)
        .map(inputs_topic)
        .collect();
    let mut snapshot = None;
    let mut cycles: BTreeMap<u64, [Option<InputsMessage>; MAX_AXES]> = BTreeMap::new();
    let mut applied = BTreeMap::new();
    let stream = mcap::MessageStream::new_with_options(mcap, opts)
        .map_err(|e| ReplayError::NotMcap(e.to_string()))?;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                cut.get_or_insert(e.to_string());
                break;
            }
        };
        let topic = m.channel.topic.as_str();
        if topic == SNAPSHOT_TOPIC {
            snapshot = Some(decode::<LoopSnapshot>(topic, m.sequence, &m.data)?);
        } else if topic == APPLIED_TOPIC {
            let a: AppliedMessage = decode(topic, m.sequence, &m.data)?;
            applied.insert((a.at.cycle, a.at.order), a);
        } else if let Some(i) = topics.iter().position(|t| t == topic) {
            let r: InputsMessage = decode(topic, m.sequence, &m.data)?;
            cycles.entry(r.cycle).or_insert([None; MAX_AXES])[i] = Some(r);
        }
    }
    if cut.is_none() && !mcap.ends_with(mcap::MAGIC) {
        cut = Some("no summary or end magic: the recording was not finished".into());
    }
    let snapshot = snapshot.ok_or(ReplayError::NoSnapshot)?;
    if cycles.is_empty() {
        return Err(ReplayError::NoInputs);
    }
    applied.retain(|&(c, _), _| c >= snapshot.cycle);
    Ok(Recorded {
        config_text,
        build,
        snapshot,
        cycles,
        applied,
        cut,
    })
}

/// Actuators that serve recorded inputs: the staged cycle's feedback from `begin_cycle` on, its drive
/// after `end_cycle` from then on; commands are taken and dropped (the loop's own outputs are compared).
pub struct ReplayIo {
    axes: usize,
    now: [Feedback; MAX_AXES],
    staged: [Option<InputsMessage>; MAX_AXES],
}

impl ReplayIo {
    /// `before`: what the actuators served before the first replayed cycle (the snapshot's).
    pub fn new(before: &[Feedback]) -> Self {
        let mut now = [Feedback::DISCONNECTED; MAX_AXES];
        now[..before.len()].copy_from_slice(before);
        Self {
            axes: before.len(),
            now,
            staged: [None; MAX_AXES],
        }
    }

    /// The records of the cycle about to run.
    pub fn stage(&mut self, records: &[Option<InputsMessage>; MAX_AXES]) {
        self.staged = *records;
    }
}

impl ActuatorIo for ReplayIo {
    fn axes(&self) -> usize {
        self.axes
    }

    fn begin_cycle(&mut self, _now_ns: u64) -> LinkReport {
        for (now, r) in self.now.iter_mut().zip(&self.staged).take(self.axes) {
            if let Some(r) = r {
                *now = r.inputs.feedback;
            }
        }
        self.staged[0].map_or_else(LinkReport::default, |r| r.inputs.begin)
    }

    fn feedback(&self, axis: Axis) -> &Feedback {
        self.now
            .get(axis.index())
            .filter(|_| axis.index() < self.axes)
            .unwrap_or(&Feedback::DISCONNECTED)
    }

    fn set_command(&mut self, _axis: Axis, _command: DriveCommand) {}

    fn end_cycle(&mut self, _now_ns: u64) -> LinkReport {
        for (now, r) in self.now.iter_mut().zip(&self.staged).take(self.axes) {
            if let Some(r) = r {
                now.drive = r.inputs.drive_after;
            }
        }
        LinkReport {
            error: self.staged[0].is_some_and(|r| r.inputs.end_error),
            input_to_command_ns: None,
        }
    }
}

/// The first difference between the replay and the recording.
#[derive(Clone, Debug, PartialEq)]
pub struct Mismatch {
    pub cycle: u64,
    pub axis: usize,
    pub what: String,
}

/// Open-loop command difference of one axis (another configuration on the recorded inputs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OpenLoopDiff {
    pub rms_nm: f64,
    pub max_nm: f64,
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayReport {
    /// Cycles stepped and compared (every axis of each).
    pub cycles: u64,
    pub first_cycle: u64,
    /// Cycles with any difference, and the first in detail.
    pub mismatched_cycles: u64,
    pub first_mismatch: Option<Mismatch>,
    /// Why the comparison ended before the last recorded cycle, if it did.
    pub stopped: Option<String>,
    /// `Some` for a replay with another configuration (open loop), per axis.
    pub open_loop: Option<Vec<OpenLoopDiff>>,
    /// The recording's build when it differs from this one (the comparison is labelled, not exact).
    pub other_build: Option<String>,
    pub cut: Option<String>,
}

impl ReplayReport {
    pub fn exact(&self) -> bool {
        self.mismatched_cycles == 0 && self.open_loop.is_none() && self.other_build.is_none()
    }

    pub fn render(&self) -> String {
        let mut o = String::new();
        if let Some(b) = &self.other_build {
            let _ = writeln!(
                o,
                "NOTE: recorded by another build, sead {b}: not an exact replay"
            );
        }
        if let Some(c) = &self.cut {
            let _ = writeln!(o, "note: {c}; read up to its last complete chunk");
        }
        let _ = writeln!(
            o,
            "cycles compared: {} (from cycle {})",
            self.cycles, self.first_cycle
        );
        if let Some(s) = &self.stopped {
            let _ = writeln!(o, "stopped early: {s}");
        }
        match &self.open_loop {
            Some(diffs) => {
                let _ = writeln!(
                    o,
                    "OPEN LOOP (another configuration on the recorded inputs; the recorded forces came \
                     from the recorded commands): command difference per axis"
                );
                for (i, d) in diffs.iter().enumerate() {
                    let _ = writeln!(
                        o,
                        "  axis {i}: rms {:.6e} Nm, max {:.6e} Nm",
                        d.rms_nm, d.max_nm
                    );
                }
            }
            None => {
                let _ = writeln!(o, "mismatched cycles: {}", self.mismatched_cycles);
                if let Some(m) = &self.first_mismatch {
                    let _ = writeln!(
                        o,
                        "first mismatch: cycle {}, axis {}: {}",
                        m.cycle, m.axis, m.what
                    );
                }
            }
        }
        o
    }
}

/// How to replay.
#[derive(Clone, Debug, Default)]
pub struct ReplayOptions {
    /// Another configuration's text: an open-loop comparison of its commands.
    pub other_config: Option<String>,
    /// Run a recording of another build (labelled).
    pub other_build: bool,
}

fn compare(r: &InputsMessage, s: &crate::rt::channels::Sample) -> Option<String> {
    if r.cmd_nm.to_bits() != s.cmd_nm.to_bits() {
        return Some(format!(
            "cmd_nm recorded {:e} ({:#018x}), replayed {:e} ({:#018x})",
            r.cmd_nm,
            r.cmd_nm.to_bits(),
            s.cmd_nm,
            s.cmd_nm.to_bits()
        ));
    }
    if r.ref_n.to_bits() != s.ref_n.to_bits() {
        return Some(format!(
            "ref_n recorded {:e}, replayed {:e}",
            r.ref_n, s.ref_n
        ));
    }
    if r.state != s.state || r.mode != s.mode {
        return Some(format!(
            "state/mode recorded {:?}/{}, replayed {:?}/{}",
            r.state,
            r.mode.name(),
            s.state,
            s.mode.name()
        ));
    }
    None
}

/// Replay `rec`: step the loop over every recorded cycle and compare.
pub fn replay(rec: &Recorded, opts: &ReplayOptions) -> Result<ReplayReport, ReplayError> {
    let this = build_id();
    let other_build = (rec.build != this).then(|| describe(&rec.build));
    if let Some(recorded) = &other_build
        && !opts.other_build
    {
        return Err(ReplayError::OtherBuild {
            recorded: recorded.clone(),
            this: describe(&this),
        });
    }
    let recorded_settings = Settings::parse(&rec.config_text)?;
    let settings = match &opts.other_config {
        Some(text) => Settings::parse(text)?,
        None => recorded_settings,
    };
    let snap = &rec.snapshot;
    if snap.axes != settings.axes.len() {
        return Err(RestoreError {
            snapshot: snap.axes,
            configured: settings.axes.len(),
        }
        .into());
    }
    let mut cycle = ControlCycle::new(ReplayIo::new(snap.feedback()), &settings)?;
    cycle.restore(snap)?;
    if opts.other_config.is_some() {
        // The other tuning from the first replayed cycle on (bumpless, as a SIGHUP reload).
        for (i, a) in settings.axes.iter().enumerate() {
            if let Some(axis) = Axis::new(i) {
                let _ = cycle.retune_axis(axis, a.controller);
            }
        }
    }
    let first = *rec.cycles.keys().next().ok_or(ReplayError::NoInputs)?;
    if first != snap.cycle {
        return Err(ReplayError::SnapshotCycle {
            snapshot: snap.cycle,
            inputs: first,
        });
    }
    let axes = snap.axes;
    let ch = Channels::new(4);
    ch.disable
        .requested
        .store(snap.disable_seen, std::sync::atomic::Ordering::Release);
    let mut report = ReplayReport {
        cycles: 0,
        first_cycle: first,
        mismatched_cycles: 0,
        first_mismatch: None,
        stopped: None,
        open_loop: None,
        other_build,
        cut: rec.cut.clone(),
    };
    let mut sq = vec![(0.0f64, 0.0f64); axes];
    let mut expected = first;
    for (&k, records) in &rec.cycles {
        if k != expected {
            report.stopped = Some(format!("the recording has no cycle {expected} (next: {k})"));
            break;
        }
        expected = k + 1;
        let Some(g) = records[0].map(|r| r.inputs) else {
            report.stopped = Some(format!("cycle {k}: axis 0's inputs are missing"));
            break;
        };
        if let Some(i) = (0..axes).find(|&i| records[i].is_none()) {
            report.stopped = Some(format!("cycle {k}: axis {i}'s inputs are missing"));
            break;
        }
        let commands: Vec<_> = rec.applied.range((k, 0)..=(k, u8::MAX)).collect();
        if commands.len() != usize::from(g.commands) {
            report.stopped = Some(format!(
                "cycle {k}: the loop applied {} command(s), the recording holds {} (the recording \
                 ended before their answers, or dropped them)",
                g.commands,
                commands.len()
            ));
            break;
        }
        for (_, a) in commands {
            let _ = ch.commands.push(a.envelope);
        }
        if let Some(seq) = g.disable_taken {
            ch.disable
                .requested
                .store(seq, std::sync::atomic::Ordering::Release);
        }
        ch.lease
            .renew
            .store(g.lease_renew, std::sync::atomic::Ordering::Release);
        ch.lease
            .gone
            .store(g.lease_gone, std::sync::atomic::Ordering::Release);
        if g.stopping && !cycle.stopping() {
            cycle.request_stop();
        }
        cycle.io_mut().stage(records);
        cycle.step(g.t_ns, g.overrun, &ch);
        while ch.acks.pop().is_some() {}
        report.cycles += 1;
        let mut mismatch = None;
        for (i, s) in cycle.samples().iter().enumerate().take(axes) {
            let Some(r) = &records[i] else { continue };
            if let Some(d) = sq.get_mut(i) {
                let e = s.cmd_nm - r.cmd_nm;
                d.0 += e * e;
                d.1 = d.1.max(e.abs());
            }
            if mismatch.is_none()
                && let Some(what) = compare(r, s)
            {
                mismatch = Some(Mismatch {
                    cycle: k,
                    axis: i,
                    what,
                });
            }
        }
        if let Some(m) = mismatch {
            report.mismatched_cycles += 1;
            report.first_mismatch.get_or_insert(m);
        }
    }
    if opts.other_config.is_some() {
        let n = report.cycles.max(1) as f64;
        report.open_loop = Some(
            sq.iter()
                .map(|&(s, m)| OpenLoopDiff {
                    rms_nm: (s / n).sqrt(),
                    max_nm: m,
                })
                .collect(),
        );
        report.mismatched_cycles = 0;
        report.first_mismatch = None;
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ModeKind;
    use crate::rt::channels::Sample;
    use crate::service::mcap_messages::ConfigSource;
    use crate::service::mcap_recorder::McapRecorder;

    fn recording(snapshot: bool) -> Vec<u8> {
        let config = ConfigSource::new(
            std::path::Path::new("config/sim.toml"),
            include_str!("../../config/sim.toml").to_string(),
        );
        let mut r = McapRecorder::to_writer(
            std::path::Path::new("r.mcap"),
            std::io::Cursor::new(Vec::new()),
            Some(&config),
        )
        .expect("recorder");
        if snapshot {
            let s = LoopSnapshot {
                cycle: 5,
                ..LoopSnapshot::EMPTY
            };
            r.write_note(&crate::service::mcap_messages::Note::Snapshot(Box::new(s)))
                .expect("snapshot");
        }
        r.write_sample(&Sample {
            cycle: 5,
            t_s: 0.005,
            mode: ModeKind::Tracking,
            ..Sample::IDLE
        })
        .expect("sample");
        r.finish(crate::service::mcap_recorder::Dropped::default())
            .expect("finish")
            .1
            .into_inner()
    }

    #[test]
    fn a_recording_without_a_snapshot_or_of_another_build_is_refused_by_name() {
        assert!(matches!(
            read_recording(&recording(false)),
            Err(ReplayError::NoSnapshot)
        ));
        assert!(matches!(
            read_recording(b"t_s,ref_n\n0,0\n"),
            Err(ReplayError::NotMcap(_))
        ));
        let mut rec = read_recording(&recording(true)).expect("read");
        assert_eq!(rec.build, build_id(), "the build is recorded");
        rec.build.insert("commit".into(), "0123abc".into());
        let e = replay(&rec, &ReplayOptions::default()).expect_err("refused");
        assert!(
            matches!(&e, ReplayError::OtherBuild { recorded, .. } if recorded.contains("0123abc")),
            "{e}"
        );
        // An empty snapshot (no axes) against a one-axis configuration: refused, not replayed.
        let opts = ReplayOptions {
            other_build: true,
            ..ReplayOptions::default()
        };
        assert!(matches!(replay(&rec, &opts), Err(ReplayError::Restore(_))));
    }
}
