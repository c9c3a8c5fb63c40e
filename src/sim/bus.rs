//! `SimBus`: the simulator as an in-process `Bus`, the daemon's embedded default. Sending hands the frame
//! to every `SimNode` on it at once (one per axis, each its own drive, board and plant, each answering its
//! own node id and sensor frame); what the nodes send comes back from `try_recv`. No socket, no thread.
//!
//! Clock: in lockstep the bus's time is simulated, one period per SYNC sent (plus `advance`), so a run is
//! deterministic; in free-run it is the monotonic time since the bus was made. It is the node's clock too:
//! the drive's consumer heartbeat of the master runs on it, so a test that stops sending SYNCs and calls
//! `advance` sees the drive notice a silent master and react, as `sea-sim run` does on its monotonic clock.
//! A master on this bus has to produce its heartbeat on the same clock (every N cycles of its loop, not on
//! wall time), or a loop faster than real time looks silent to the drive.

use core::time::Duration;
use std::time::Instant;

use crate::io::can::{Bus, BusError, BusEvent, CanFrame, Received};
use crate::io::canopen::nmt::is_sync;

use super::node::{SimError, SimNode, SimOutput, SimParams, Timing};
use crate::fixed::Fifo;

/// Received events the bus holds for its reader.
pub const RX_CAPACITY: usize = 256;

pub struct SimBus {
    /// Built in `new`, never resized; axis 0's node first.
    nodes: Vec<SimNode>,
    clock: Clock,
    rx: Fifo<Received, RX_CAPACITY>,
    rx_overflow: u64,
}

enum Clock {
    Simulated(u64),
    Monotonic(Instant),
}

impl SimBus {
    pub fn new(params: &SimParams) -> Result<Self, SimError> {
        Self::with_nodes(core::slice::from_ref(params))
    }

    /// One node per entry (the first one's timing and period rule the bus's clock).
    pub fn with_nodes(params: &[SimParams]) -> Result<Self, SimError> {
        let first = params.first().ok_or(SimError::NoNodes)?;
        let nodes = params
            .iter()
            .map(SimNode::new)
            .collect::<Result<Vec<_>, _>>()?;
        let clock = match first.timing {
            Timing::Lockstep => Clock::Simulated(0),
            Timing::FreeRun => Clock::Monotonic(Instant::now()),
        };
        let mut bus = Self {
            nodes,
            clock,
            rx: Fifo::new(),
            rx_overflow: 0,
        };
        // The nodes' clock (heartbeat grid, free-run steps) starts with the bus's.
        let now = bus.now_ns();
        bus.poll_nodes(now);
        Ok(bus)
    }

    /// Axis 0's node.
    pub fn node(&self) -> &SimNode {
        &self.nodes[0]
    }

    /// Every node, axis 0's first.
    pub fn nodes(&self) -> &[SimNode] {
        &self.nodes
    }

    fn poll_nodes(&mut self, now: u64) {
        for i in 0..self.nodes.len() {
            self.nodes[i].poll(now);
            self.drain(i);
        }
    }

    /// Simulated time passes without a SYNC (lockstep only; a free-running bus follows the real clock):
    /// heartbeats, delayed frames and scheduled faults come due.
    pub fn advance(&mut self, dt: Duration) {
        if let Clock::Simulated(t) = &mut self.clock {
            *t += dt.as_nanos() as u64;
        }
        let now = self.now_ns();
        self.poll_nodes(now);
    }

    /// Events lost because nobody read them.
    pub fn rx_overflow(&self) -> u64 {
        self.rx_overflow
    }

    pub fn now_ns(&self) -> u64 {
        match self.clock {
            Clock::Simulated(t) => t,
            Clock::Monotonic(start) => start.elapsed().as_nanos() as u64,
        }
    }

    fn drain(&mut self, node: usize) {
        let timestamp_ns = Some(self.now_ns());
        while let Some(out) = self.nodes[node].pop() {
            let event = match out {
                SimOutput::Frame(f) => BusEvent::Frame(f),
                SimOutput::Error(k) => BusEvent::Error(k),
            };
            if self
                .rx
                .push(Received {
                    event,
                    timestamp_ns,
                })
                .is_err()
            {
                self.rx_overflow += 1;
            }
        }
    }

    fn poll_free_run(&mut self) {
        if let Clock::Monotonic(_) = self.clock {
            let now = self.now_ns();
            self.poll_nodes(now);
        }
    }
}

impl Bus for SimBus {
    fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if let Clock::Simulated(t) = &mut self.clock
            && is_sync(frame)
        {
            *t += self.nodes[0].period_ns();
        }
        let now = self.now_ns();
        for i in 0..self.nodes.len() {
            self.nodes[i].handle(frame, now);
            self.drain(i);
        }
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<Received>, BusError> {
        if self.rx.is_empty() {
            self.poll_free_run();
        }
        Ok(self.rx.pop())
    }

    /// Never blocks: the simulator answers inside `send`, so whatever will arrive is already here.
    fn wait(&mut self, _timeout: Duration) -> Result<bool, BusError> {
        self.poll_free_run();
        Ok(!self.rx.is_empty())
    }
}
