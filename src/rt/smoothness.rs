//! 1 kHz path. How smooth the command is while the actuator is enabled: the total variation of the command
//! per second (Σ|u_k − u_{k−1}| over the enabled time) and the share of enabled cycles at the torque limit.
//! A person holding the joint feels both: a rough command as buzz, one at the limit as knocks. Counted from
//! the latest enable (a new enable starts afresh); fault and disabled cycles do not count. One per axis in
//! the status block (`status`'s `axes` array; the top level shows axis 0's).
//!
//! Architecture invariant: one writer (the loop, through `LoopStatus::publish`), plain loads and stores of
//! atomics, no allocation; any thread may read.

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

/// The accumulators, in the status block.
#[derive(Debug)]
pub struct Smoothness {
    /// Σ|Δu| (Nm) since the latest enable, as f64 bits.
    variation_bits: AtomicU64,
    /// Enabled time (s) since the latest enable, as f64 bits.
    enabled_s_bits: AtomicU64,
    enabled_cycles: AtomicU64,
    at_limit_cycles: AtomicU64,
    /// The previous sample's command and time, if that sample was enabled (NaN bits otherwise).
    last_cmd_bits: AtomicU64,
    last_t_bits: AtomicU64,
}

impl Default for Smoothness {
    fn default() -> Self {
        Self::new()
    }
}

/// What `status` reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmoothnessSummary {
    /// Total variation of the command per second of enabled time (Nm/s); 0 before one enabled second.
    pub cmd_tv_nm_per_s: f64,
    /// Enabled cycles whose command sat at the torque limit (%).
    pub at_limit_pct: f64,
}

fn load(a: &AtomicU64) -> f64 {
    f64::from_bits(a.load(Relaxed))
}

fn store(a: &AtomicU64, v: f64) {
    a.store(v.to_bits(), Relaxed);
}

impl Smoothness {
    pub fn new() -> Self {
        Self {
            variation_bits: AtomicU64::new(0),
            enabled_s_bits: AtomicU64::new(0),
            enabled_cycles: AtomicU64::new(0),
            at_limit_cycles: AtomicU64::new(0),
            last_cmd_bits: AtomicU64::new(f64::NAN.to_bits()),
            last_t_bits: AtomicU64::new(0),
        }
    }

    /// One cycle's command (`enabled`: the actuator was enabled this cycle; `at_limit`: |u| reached the
    /// torque limit). Single writer.
    pub fn record(&self, t_s: f64, cmd_nm: f64, enabled: bool, at_limit: bool) {
        if !enabled {
            store(&self.last_cmd_bits, f64::NAN);
            return;
        }
        let last = load(&self.last_cmd_bits);
        if last.is_nan() {
            // First enabled cycle after an enable: start afresh.
            store(&self.variation_bits, 0.0);
            store(&self.enabled_s_bits, 0.0);
            self.enabled_cycles.store(0, Relaxed);
            self.at_limit_cycles.store(0, Relaxed);
        } else {
            store(
                &self.variation_bits,
                load(&self.variation_bits) + (cmd_nm - last).abs(),
            );
            store(
                &self.enabled_s_bits,
                load(&self.enabled_s_bits) + (t_s - load(&self.last_t_bits)).max(0.0),
            );
        }
        self.enabled_cycles
            .store(self.enabled_cycles.load(Relaxed) + 1, Relaxed);
        if at_limit {
            self.at_limit_cycles
                .store(self.at_limit_cycles.load(Relaxed) + 1, Relaxed);
        }
        store(&self.last_cmd_bits, cmd_nm);
        store(&self.last_t_bits, t_s);
    }

    pub fn summary(&self) -> SmoothnessSummary {
        let seconds = load(&self.enabled_s_bits);
        let cycles = self.enabled_cycles.load(Relaxed);
        SmoothnessSummary {
            cmd_tv_nm_per_s: if seconds >= 1.0 {
                load(&self.variation_bits) / seconds
            } else {
                0.0
            },
            at_limit_pct: if cycles > 0 {
                100.0 * self.at_limit_cycles.load(Relaxed) as f64 / cycles as f64
            } else {
                0.0
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sine_command_varies_by_four_amplitudes_per_period() {
        let s = Smoothness::new();
        // u = 0.1 sin(2π t), 1 Hz, 3 s at 1 kHz: Σ|Δu| per second = 4 · 0.1.
        for k in 0..=3000 {
            let t = k as f64 * 1e-3;
            s.record(t, 0.1 * (2.0 * std::f64::consts::PI * t).sin(), true, false);
        }
        let m = s.summary();
        assert!((m.cmd_tv_nm_per_s - 0.4).abs() < 1e-3, "{m:?}");
        assert_eq!(m.at_limit_pct, 0.0);
    }

    #[test]
    fn at_limit_counts_enabled_cycles_only_and_a_new_enable_starts_afresh() {
        let s = Smoothness::new();
        for k in 0..100 {
            s.record(k as f64 * 1e-3, 0.15, true, k < 25);
        }
        assert_eq!(s.summary().at_limit_pct, 25.0);
        // Disabled cycles change nothing; the next enable forgets the old run.
        for k in 100..200 {
            s.record(k as f64 * 1e-3, 0.0, false, true);
        }
        assert_eq!(s.summary().at_limit_pct, 25.0);
        for k in 200..1400 {
            s.record(
                k as f64 * 1e-3,
                if k % 2 == 0 { 0.01 } else { -0.01 },
                true,
                false,
            );
        }
        let m = s.summary();
        assert_eq!(m.at_limit_pct, 0.0);
        // A ±0.01 Nm square wave at 500 Hz: 0.02 Nm per millisecond = 20 Nm/s.
        assert!((m.cmd_tv_nm_per_s - 20.0).abs() < 0.1, "{m:?}");
    }

    #[test]
    fn the_jump_into_the_first_enabled_cycle_is_not_counted() {
        let s = Smoothness::new();
        s.record(0.0, 0.0, false, false);
        for k in 1..=1500 {
            s.record(k as f64 * 1e-3, 0.1, true, false);
        }
        assert_eq!(s.summary().cmd_tv_nm_per_s, 0.0);
    }
}
