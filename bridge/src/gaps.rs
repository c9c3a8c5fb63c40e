//! Not real-time. Telemetry samples lost between sead and the bridge, counted from the loop time `t_s`
//! the samples carry: a step of more than 1.5 nominal steps lost the samples in between. The nominal
//! step (period × decimation) is the smallest step seen. Pure.

#[derive(Clone, Debug, Default)]
pub struct GapCounter {
    last_t_s: Option<f64>,
    step_s: Option<f64>,
    received: u64,
    lost: u64,
}

impl GapCounter {
    pub fn observe(&mut self, t_s: f64) {
        self.received += 1;
        if let Some(last) = self.last_t_s {
            let step = t_s - last;
            if step > 0.0 {
                let nominal = self.step_s.map_or(step, |s| s.min(step));
                self.step_s = Some(nominal);
                if step > 1.5 * nominal {
                    self.lost += (step / nominal).round() as u64 - 1;
                }
            }
        }
        self.last_t_s = Some(t_s);
    }

    /// A new subscription (reconnect): its first sample is not a gap after the old one's last.
    pub fn restart(&mut self) {
        self.last_t_s = None;
    }

    pub fn received(&self) -> u64 {
        self.received
    }

    pub fn lost(&self) -> u64 {
        self.lost
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_the_samples_missing_between_steps() {
        let mut g = GapCounter::default();
        // 10 ms steps (decimation 10 at 1 kHz), then 3 samples missing, then 1.
        let mut t: Vec<f64> = (0..5).map(|k| k as f64 * 0.01).collect();
        t.extend([0.08, 0.09, 0.11, 0.12]);
        for x in &t {
            g.observe(*x);
        }
        assert_eq!(g.received(), 9);
        assert_eq!(g.lost(), 4);
        g.restart();
        g.observe(10.0);
        assert_eq!(g.lost(), 4, "a reconnect is not a gap");
    }

    #[test]
    fn an_unbroken_stream_loses_nothing() {
        let mut g = GapCounter::default();
        for k in 0..10_000 {
            g.observe(k as f64 * 1e-3);
        }
        assert_eq!((g.received(), g.lost()), (10_000, 0));
    }
}
