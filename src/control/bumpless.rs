//! Bumpless hand-over shared by every controller: on the first step after a retune, a switch or a reset the
//! command is held at the last applied value and the difference to the new law's command decays with
//! `BUMP_TAU_S`. The controller's own observer / integrator sees the command actually applied, so the
//! offset is part of the plant input it explains, not a hidden disturbance.

/// Time constant (s) over which a hand-over offset fades out.
pub const BUMP_TAU_S: f64 = 0.05;

#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub(crate) struct Bump {
    pending: Option<f64>,
    offset: f64,
}

impl Bump {
    /// The next command should start from `last_u`.
    pub(crate) fn arm(&mut self, last_u: f64) {
        self.pending = last_u.is_finite().then_some(last_u);
    }

    /// The new law's raw command in, the command with the fading offset out.
    pub(crate) fn apply(&mut self, u_raw: f64, dt: f64) -> f64 {
        if let Some(last) = self.pending.take() {
            self.offset = last - u_raw;
        } else if self.offset != 0.0 {
            self.offset *= (-dt / BUMP_TAU_S).exp();
            if self.offset.abs() < 1e-12 {
                self.offset = 0.0;
            }
        }
        u_raw + self.offset
    }
}

/// The finite (force N, command Nm) a law restarts from in `reset_to`: a non-finite value counts as zero.
pub(crate) fn restart_point(force_n: f64, applied_u: f64) -> (f64, f64) {
    let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
    (finite(force_n), finite(applied_u))
}
