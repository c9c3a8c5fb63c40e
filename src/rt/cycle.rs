//! 1 kHz path. One control cycle for every axis, the same code on every transport behind [`ActuatorIo`]:
//! inputs of all axes → each axis' supervisor → the group's fault policy → reference → controller →
//! limited commands → outputs. No command is committed before every axis has been observed. Queued
//! commands are applied at the cycle boundary; enable, disable and reset act on the group as a whole,
//! setpoint, mode, gains and tare on one axis. Allocation-free after `new`.
//!
//! Architecture invariant: names no transport (no CAN, no CANopen) and reads no clock: the actuators get
//! the cycle's grid time as a number and report the input-to-command latency themselves.

use std::sync::atomic::Ordering::AcqRel;

use crate::control::{Gains, ModeKind};
use crate::io::actuator::{
    ActuatorFault, ActuatorIo, Axis, DriveCommand, DrivePhase, Feedback, MAX_AXES, Power,
};
use crate::io::cia402::Cia402State;
use crate::rt::axis::AxisLoop;
use crate::rt::channels::{Ack, Applied, AppliedAt, Channels, CommandError, Envelope, Sample};
use crate::rt::command::{Command, Target};
use crate::rt::lease::{Fallback, Lease, LeaseState};
use crate::rt::params::{CycleParams, FaultPolicy, GroupSettings, PeerFaultReaction};
use crate::rt::snapshot::{CycleInputs, LoopSnapshot, PendingReset};
use crate::rt::supervisor::{Fault, Refusal, State};

/// Cycles a fault reset waits for the drive to leave its fault state before it is refused.
const RESET_WAIT_CYCLES: u32 = 200;

/// Why the cycle could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CycleError {
    #[error("controller: {0}")]
    Control(#[from] crate::control::ControlConfigError),
    #[error("reference: {0}")]
    Reference(#[from] CommandError),
    #[error("the actuators serve {served} axes, the configuration has {configured}")]
    Axes { served: usize, configured: usize },
}

pub struct ControlCycle<A: ActuatorIo> {
    io: A,
    /// One per configured axis, built in `new` and never resized.
    axes: Vec<AxisLoop>,
    /// The latest cycle's telemetry, one per axis (overwritten in place).
    samples: Vec<Sample>,
    group: GroupSettings,
    /// A peer's fault has been answered (hold / zero force) and is still there.
    peer_reacted: bool,
    pending_reset: Option<PendingReset>,
    cycle: u64,
    /// Who may command setpoints, mode and gains (one authority for the group).
    lease: Lease,
    /// The last disable sequence applied from `Channels::disable`.
    disable_seen: u64,
    /// A safe stop was asked: once the drives are off, the actuators release their supervision.
    stopping: bool,
    /// The loop-wide inputs of the cycle being run (every sample carries them, with its axis' feedback).
    inputs: CycleInputs,
    /// Gains changed outside a command (built, restored, `retune_axis`): the status block learns them at
    /// the next boundary (an applied gains command publishes its own before its ack).
    gains_unpublished: bool,
}

/// A snapshot that does not fit the loop it is restored into.
#[derive(Debug, thiserror::Error)]
#[error("the snapshot has {snapshot} axes, the loop {configured}")]
pub struct RestoreError {
    pub snapshot: usize,
    pub configured: usize,
}

impl<A: ActuatorIo> ControlCycle<A> {
    /// Everything sized and validated here: one axis per `params.axes`, which the actuators must serve.
    /// `params` is the loop's own (`rt::params`); the service side passes its validated settings, which
    /// convert into it.
    pub fn new(io: A, params: impl Into<CycleParams>) -> Result<Self, CycleError> {
        let p: CycleParams = params.into();
        if io.axes() < p.axes.len() {
            return Err(CycleError::Axes {
                served: io.axes(),
                configured: p.axes.len(),
            });
        }
        let mut axes = Vec::with_capacity(p.axes.len());
        let mut samples = Vec::with_capacity(p.axes.len());
        for (i, a) in p.axes.iter().enumerate() {
            let axis = Axis::new(i).ok_or(CycleError::Axes {
                served: io.axes(),
                configured: p.axes.len(),
            })?;
            axes.push(AxisLoop::new(axis, a, &p.cycle)?);
            samples.push(Sample {
                axis,
                ..Sample::IDLE
            });
        }
        Ok(Self {
            io,
            axes,
            samples,
            group: p.group,
            peer_reacted: false,
            pending_reset: None,
            cycle: 0,
            lease: Lease::new(p.lease),
            disable_seen: 0,
            stopping: false,
            inputs: CycleInputs::NONE,
            gains_unpublished: true,
        })
    }

    /// Copy the loop's state, as it is before its next cycle, into `s` (no allocation: the loop thread
    /// does this at a cycle boundary when a recording asks).
    pub fn snapshot_into(&self, s: &mut LoopSnapshot) {
        s.cycle = self.cycle;
        s.axes = self.axes.len();
        for (i, slot) in s.axis.iter_mut().enumerate() {
            *slot = self.axes.get(i).map(AxisLoop::state);
        }
        for (a, f) in self.axes.iter().zip(s.feedback.iter_mut()) {
            *f = *self.io.feedback(a.axis);
        }
        s.peer_reacted = self.peer_reacted;
        s.pending_reset = self.pending_reset;
        s.lease = Some(self.lease);
        s.disable_seen = self.disable_seen;
        s.stopping = self.stopping;
    }

    /// Continue from `s`, a snapshot of a loop built from the same configuration (a replay; the
    /// actuators must serve `s.feedback()` until their first `begin_cycle`).
    pub fn restore(&mut self, s: &LoopSnapshot) -> Result<(), RestoreError> {
        let states = s.axis.iter().take(s.axes.min(MAX_AXES)).flatten().count();
        if s.axes != self.axes.len() || states != s.axes {
            return Err(RestoreError {
                snapshot: s.axes,
                configured: self.axes.len(),
            });
        }
        for (a, st) in self.axes.iter_mut().zip(s.axis.iter().flatten()) {
            a.restore(st);
        }
        self.cycle = s.cycle;
        self.peer_reacted = s.peer_reacted;
        self.pending_reset = s.pending_reset;
        if let Some(l) = s.lease {
            self.lease = l;
        }
        self.disable_seen = s.disable_seen;
        self.stopping = s.stopping;
        self.gains_unpublished = true;
        Ok(())
    }

    /// Whether a safe stop was asked (`request_stop`).
    pub fn stopping(&self) -> bool {
        self.stopping
    }

    /// Replace axis `axis`' gains as a `Gains` command would (range-checked, bumpless): an offline replay
    /// trying another tuning on recorded inputs.
    pub fn retune_axis(&mut self, axis: Axis, g: Gains) -> Result<Applied, CommandError> {
        self.gains_unpublished = true;
        match self.axes.get_mut(axis.index()) {
            Some(a) => a.retune(g),
            None => Err(CommandError::NoSuchAxis(axis.index() as u8)),
        }
    }

    /// The number of the next cycle to run.
    pub fn cycle(&self) -> u64 {
        self.cycle
    }

    pub fn io(&self) -> &A {
        &self.io
    }

    pub fn io_mut(&mut self) -> &mut A {
        &mut self.io
    }

    /// Give the actuators back (benchmarks replay what their bus recorded).
    pub fn into_io(self) -> A {
        self.io
    }

    /// Axis 0's state (the only axis of a single-axis configuration).
    pub fn state(&self) -> State {
        self.axes[0].supervisor.state()
    }

    /// The state of each axis, in configuration order.
    pub fn states(&self) -> impl Iterator<Item = State> + '_ {
        self.axes.iter().map(|a| a.supervisor.state())
    }

    /// Axis 0's running gains (the loop is their one writer).
    pub fn gains(&self) -> &Gains {
        self.axes[0].gains()
    }

    /// The gains axis `axis` runs.
    pub fn gains_of(&self, axis: Axis) -> Option<&Gains> {
        self.axes.get(axis.index()).map(AxisLoop::gains)
    }

    /// The command lease as the loop holds it.
    pub fn lease(&self) -> LeaseState {
        self.lease.state()
    }

    /// The latest cycle's samples, one per axis.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// The spring force offset the latest tare took on axis 0 (N).
    pub fn force_zero_n(&self) -> f64 {
        self.axes[0].tare_n
    }

    /// Every axis or none: refused, naming the axis, while any drive failed or any axis is in fault.
    fn enable_group(&mut self) -> Result<(), CommandError> {
        let single = self.axes.len() == 1;
        for a in &self.axes {
            let d = self.io.feedback(a.axis).drive;
            if d.phase == DrivePhase::Failed {
                let fault = d.fault.unwrap_or(ActuatorFault::LinkLost);
                return Err(if single {
                    CommandError::Drive(fault)
                } else {
                    CommandError::DriveOf {
                        axis: a.name,
                        fault,
                    }
                });
            }
            if let State::Fault { cause, .. } = a.supervisor.state() {
                let refusal = Refusal::Faulted(cause);
                return Err(if single {
                    refusal.into()
                } else {
                    CommandError::RefusedOn {
                        axis: a.name,
                        refusal,
                    }
                });
            }
        }
        for a in &mut self.axes {
            a.supervisor.enable()?;
        }
        Ok(())
    }

    fn disable_group(&mut self) {
        for a in &mut self.axes {
            a.supervisor.disable();
        }
    }

    /// Apply one command; `None` when its answer comes in a later cycle (a fault reset, a tare).
    fn apply(
        &mut self,
        env: Envelope,
        at: AppliedAt,
        t_ns: u64,
    ) -> Option<Result<Applied, CommandError>> {
        if env.command.is_owned()
            && let Err(e) = self.lease.authorize(env.client, env.pid, t_ns)
        {
            return Some(Err(e.into()));
        }
        // Whatever else it is, a request of the holder renews its lease.
        self.lease.renew(env.client, t_ns);
        let done = |r: Result<(), CommandError>| r.map(|()| Applied::Done);
        let x = env.axis.index();
        if x >= self.axes.len() {
            return Some(Err(CommandError::NoSuchAxis(env.axis.index() as u8)));
        }
        Some(match env.command {
            Command::Enable if env.disable_seq < self.disable_seen => {
                Err(CommandError::SupersededByDisable)
            }
            Command::Enable => done(self.enable_group()),
            Command::Disable => {
                self.disable_group();
                Ok(Applied::Done)
            }
            Command::Reset => {
                if !self
                    .axes
                    .iter()
                    .any(|a| a.supervisor.state().fault().is_some())
                {
                    return Some(Err(Refusal::NotFaulted.into()));
                }
                for a in &mut self.axes {
                    if a.supervisor.state().fault().is_some() {
                        a.prepare_reset();
                        self.io.set_command(
                            a.axis,
                            DriveCommand {
                                power: Power::FaultReset,
                                torque_nm: 0.0,
                            },
                        );
                    }
                }
                self.pending_reset = Some(PendingReset {
                    env,
                    at,
                    cycles_left: RESET_WAIT_CYCLES,
                });
                return None;
            }
            Command::Mode {
                mode,
                stiffness_nm_per_rad,
            } => done(self.axes[x].set_mode(mode, stiffness_nm_per_rad, t_ns)),
            Command::Track(target) => done(self.axes[x].track(target, t_ns)),
            Command::Setpoints(forces) => {
                for (a, f) in self.axes.iter_mut().zip(forces) {
                    if let Some(f) = f
                        && let Err(e) = a.track(Target::Setpoint(f), t_ns)
                    {
                        return Some(Err(e));
                    }
                }
                Ok(Applied::Done)
            }
            Command::Gains(g) => self.axes[x].retune(g),
            Command::Retune(keys) => self.axes[x].retune_keys(&keys),
            Command::Tare => {
                let idle = self.axis_idle(x);
                match self.axes[x].start_tare(env, at, idle) {
                    Ok(()) => return None,
                    Err(e) => Err(e.into()),
                }
            }
            Command::Lease { ms } => self
                .lease
                .request(env.client, env.pid, ms, t_ns)
                .map(|()| Applied::Done)
                .map_err(CommandError::from),
        })
    }

    /// What an expired lease leaves: zero interaction force on every axis, and with `disable` the drives
    /// off too.
    fn lease_fallback(&mut self, f: Fallback, t_ns: u64) {
        if f == Fallback::Disable {
            self.disable_group();
        }
        for a in &mut self.axes {
            a.zero_force(t_ns);
        }
    }

    /// What the boundary changed, as one: every axis' state and mode, and the lease.
    fn publish_boundary(&self, ch: &Channels) {
        ch.publish_boundary(
            self.axes
                .iter()
                .map(|a| (a.axis, a.supervisor.state(), a.mode.kind())),
            self.lease.state(),
        );
    }

    fn apply_commands(&mut self, ch: &Channels, t_ns: u64) {
        // First, before anything else: the disable line, which no queued request can hold up.
        let taken = ch.disable.take(self.disable_seen);
        if let Some(seq) = taken {
            self.disable_group();
            self.disable_seen = seq;
            ch.disable.applied(seq);
        }
        // The lease: its holder's renewals and disconnect, then its deadline on the loop's clock.
        let renew = ch.lease.renew.swap(0, AcqRel);
        self.lease.renew(renew, t_ns);
        let gone = ch.lease.gone.swap(0, AcqRel);
        if let Some(f) = self.lease.gone(gone).or_else(|| self.lease.tick(t_ns)) {
            self.lease_fallback(f, t_ns);
        }
        if self.gains_unpublished {
            for a in &self.axes {
                ch.status.publish_gains(a.axis, a.gains());
            }
            self.gains_unpublished = false;
        }
        let mut order: u8 = 0;
        // At most 255 commands a boundary (the queue holds 64): `order` numbers them.
        while order < u8::MAX
            && let Some(env) = ch.commands.pop()
        {
            let at = AppliedAt {
                cycle: self.cycle,
                order,
            };
            order += 1;
            if let Some(result) = self.apply(env, at, t_ns) {
                // States, modes, the lease and the gains as they are now, before the answer (a status
                // after the reply shows them).
                self.publish_boundary(ch);
                if let Ok(Applied::Gains(g)) = &result {
                    ch.status.publish_gains(env.axis, g);
                }
                // The ack queue is as deep as the command queue: a full one means nobody is listening.
                let _ = ch.acks.push(Ack {
                    id: env.id,
                    result,
                    at,
                    envelope: env,
                });
            }
        }
        self.inputs.disable_taken = taken;
        self.inputs.lease_renew = renew;
        self.inputs.lease_gone = gone;
        self.inputs.commands = order;
        self.publish_boundary(ch);
        for a in &self.axes {
            let (offset_n, zero_lsb) = a.force_zero();
            ch.force_zero.publish_axis(a.axis, offset_n, zero_lsb);
        }
    }

    /// A group reset: every faulted axis, those faulted by a cause of their own first; answered once no
    /// axis is in fault, or refused once the wait is over.
    fn settle_reset(&mut self, ch: &Channels) {
        let Some(p) = self.pending_reset else { return };
        // The axes with a cause of their own first; their peers only once all of them are clear.
        let mut refusal = None;
        for a in self.axes.iter_mut().filter(|a| a.own_fault()) {
            if let Err(e) = a.supervisor.reset() {
                refusal.get_or_insert(e);
            }
        }
        if refusal.is_none() {
            for a in &mut self.axes {
                if a.supervisor.state().fault().is_some()
                    && let Err(e) = a.supervisor.reset()
                {
                    refusal.get_or_insert(e);
                }
            }
        }
        let result = match refusal {
            None => Ok(Applied::Done),
            Some(Refusal::CauseActive(_)) if p.cycles_left > 0 => {
                self.pending_reset = Some(PendingReset {
                    cycles_left: p.cycles_left - 1,
                    ..p
                });
                return;
            }
            Some(e) => Err(e.into()),
        };
        self.pending_reset = None;
        let _ = ch.acks.push(Ack {
            id: p.env.id,
            result,
            at: p.at,
            envelope: p.env,
        });
    }

    /// Ask for a safe stop: every axis disables, the next cycles send zero torque and disable the drives.
    pub fn request_stop(&mut self) {
        self.disable_group();
        self.stopping = true;
    }

    fn axis_idle(&self, i: usize) -> bool {
        let d = self.io.feedback(self.axes[i].axis).drive;
        !d.torque_enabled && d.state != Some(Cia402State::OperationEnabled)
    }

    /// No drive takes torque any more (after `request_stop`, once the disable went through) and the
    /// actuators have released the drives' supervision of this process (a clean stop trips nothing).
    pub fn drive_idle(&self) -> bool {
        (0..self.axes.len()).all(|i| self.axis_idle(i)) && (!self.stopping || self.io.released())
    }

    /// The group's answer to a fault on one axis (`[group]`): under "all", every other axis stops in
    /// this cycle (zero torque, drive off next) or stays controlled, transparent or holding its position.
    fn group_policy(&mut self, t_ns: u64) {
        let faulted = self.axes.iter().any(AxisLoop::own_fault);
        if !faulted {
            self.peer_reacted = false;
            return;
        }
        if self.group.fault_policy == FaultPolicy::PerAxis {
            return;
        }
        match self.group.on_peer_fault {
            PeerFaultReaction::ZeroTorque => {
                for a in self.axes.iter_mut().filter(|a| !a.own_fault()) {
                    a.verdict = a.supervisor.trip_by_peer();
                }
            }
            reaction if !self.peer_reacted => {
                let k = self.group.hold_stiffness_nm_per_rad;
                for a in self.axes.iter_mut().filter(|a| !a.own_fault()) {
                    let r = match reaction {
                        PeerFaultReaction::Hold => a.set_mode(ModeKind::Impedance, k, t_ns),
                        _ => a.set_mode(ModeKind::ZeroForce, 0.0, t_ns),
                    };
                    // The impedance is validated at start-up (hold stiffness > 0): a refusal here
                    // can only be a non-finite joint angle, and zero force is the safe answer.
                    if r.is_err() {
                        a.zero_force(t_ns);
                    }
                }
                self.peer_reacted = true;
            }
            _ => {}
        }
    }

    /// Run one cycle at grid time `t_ns` (since the loop started). `overrun`: this cycle started late.
    /// Returns axis 0's sample; `samples` has every axis'.
    pub fn step(&mut self, t_ns: u64, overrun: bool, ch: &Channels) -> Sample {
        // A recording starting: the state before this cycle, at its boundary (a copy, no allocation).
        ch.snapshot.offer(|s| self.snapshot_into(s));
        // The transport's frames from here on are this cycle's.
        ch.frames.set_cycle(self.cycle);
        self.inputs = CycleInputs {
            t_ns,
            overrun,
            stopping: self.stopping,
            ..CycleInputs::NONE
        };
        self.apply_commands(ch, t_ns);

        // Every drive and sensor samples now; their inputs come in until the transport's deadline.
        let link = self.io.begin_cycle(t_ns);
        self.inputs.begin = link;
        let mut raw = [Feedback::DISCONNECTED; MAX_AXES];
        for (a, r) in self.axes.iter_mut().zip(raw.iter_mut()) {
            *r = *self.io.feedback(a.axis);
            a.observe(r, link, overrun);
        }
        // Every axis observed: the group answers any fault before a single command goes out.
        self.group_policy(t_ns);
        self.settle_reset(ch);
        for a in &mut self.axes {
            if let Some(ack) = a.settle_tare() {
                if ack.result.is_ok() {
                    // Before the answer, so that a status after it shows the new zero.
                    let (offset_n, zero_lsb) = a.force_zero();
                    ch.force_zero.publish_axis(a.axis, offset_n, zero_lsb);
                }
                let _ = ch.acks.push(ack);
            }
        }

        let mut commands = [0.0; crate::io::actuator::MAX_AXES];
        let mut references = [0.0; crate::io::actuator::MAX_AXES];
        let mut late_fault = false;
        for (i, a) in self.axes.iter_mut().enumerate() {
            let (reference, u) = a.control(t_ns);
            references[i] = reference.f;
            if u.is_finite() {
                commands[i] = u;
            } else {
                a.verdict = a.supervisor.report(Fault::Controller);
                late_fault = true;
            }
        }
        if late_fault {
            self.group_policy(t_ns);
        }
        for (i, a) in self.axes.iter_mut().enumerate() {
            if let Some(power) = a.power_change() {
                self.io.set_command(
                    a.axis,
                    DriveCommand {
                        power,
                        torque_nm: 0.0,
                    },
                );
            }
            if !(a.verdict.torque && a.fb.drive.torque_enabled) {
                commands[i] = 0.0;
            }
            self.io.set_command(
                a.axis,
                DriveCommand {
                    power: a.power,
                    torque_nm: commands[i],
                },
            );
        }
        if self.stopping {
            self.io.request_release();
        }
        let sent = self.io.end_cycle(t_ns);
        self.inputs.end_error = sent.error;
        if sent.error {
            for a in &mut self.axes {
                a.supervisor.report(Fault::LinkError);
            }
        }
        if let Some(ns) = sent.input_to_command_ns {
            ch.status.frame_to_command.record(ns);
        }

        for (i, a) in self.axes.iter().enumerate() {
            let est = a.estimates();
            let drive_after = self.io.feedback(a.axis).drive;
            self.samples[i] = Sample {
                axis: a.axis,
                cycle: self.cycle,
                t_s: t_ns as f64 * 1e-9,
                ref_n: references[i],
                force_n: a.force_n,
                cmd_nm: commands[i],
                d_hat: est.disturbance,
                alpha_hat: est.alpha,
                force_rate_hat: est.force_rate,
                state: a.supervisor.state(),
                mode: a.mode.kind(),
                wake_latency_ns: 0,
                compute_ns: 0,
                sensor_fresh: a.fb.sensor.is_some(),
                at_limit: commands[i].abs() >= a.torque_limit_nm(),
                voltage_enabled: a.fb.drive.voltage_enabled,
                inputs: CycleInputs {
                    feedback: raw[i],
                    drive_after,
                    ..self.inputs
                },
            };
        }
        self.cycle += 1;
        self.samples[0]
    }
}

#[cfg(test)]
mod tests;
