//! The third-order extended state observer shared by LESO (17) and EESO (31): states (F, F', x3) of a chain
//! of integrators, an input entering the second state (α·u for the LESO, nothing for the EESO), gains from
//! one bandwidth ωo (37).
//!
//! Two discretizations. Forward Euler is what the paper runs; its error dynamics I + T(A − LC) have the
//! triple eigenvalue 1 − ωo·T and diverge once ωo·T > 2. The ZOH form discretizes the model exactly
//! (Φ = e^{AT}, Γ = ∫e^{Aτ}dτ·B through one augmented matrix exponential) and runs it as a current estimator
//! (predict with Φ, correct with the newest sample) with the error poles placed at e^{−ωo·T} by Ackermann's
//! formula, so it is stable for any ωo·T. The matrices are computed once per sample period (nalgebra on
//! stack matrices, no allocation); `update` is then a few multiply-adds.

use nalgebra::{Matrix3, Matrix4, RowVector3, Vector3};

use super::params::{ControlConfigError, Discretization, positive};

/// Discrete observer matrices for one (ωo, T).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ZohObserver {
    pub phi: [[f64; 3]; 3],
    pub gamma: [f64; 3],
    /// Current-estimator correction gain.
    pub l: [f64; 3],
}

impl ZohObserver {
    /// Exact discretization of the integrator chain and pole placement at e^{−ωo·T}.
    pub fn design(wo: f64, dt: f64) -> Result<Self, ControlConfigError> {
        positive("wo", wo)?;
        positive("dt", dt)?;
        let mut m = Matrix4::<f64>::zeros();
        m[(0, 1)] = dt;
        m[(1, 2)] = dt;
        m[(1, 3)] = dt; // input enters the second state
        let e = m.exp();
        let phi = Matrix3::from_fn(|r, c| e[(r, c)]);
        let gamma = Vector3::new(e[(0, 3)], e[(1, 3)], e[(2, 3)]);
        let c = RowVector3::new(1.0, 0.0, 0.0);
        // Current estimator: error e⁺ = (I − L C) Φ e, i.e. the observer of the pair (Φ, CΦ).
        let c1 = c * phi;
        let c2 = c1 * phi;
        let c3 = c2 * phi;
        let obs = Matrix3::from_rows(&[c1, c2, c3]);
        let obs_inv = obs.try_inverse().ok_or(ControlConfigError::Discretization(
            "observability matrix is singular",
        ))?;
        let beta = (-wo * dt).exp();
        let id = Matrix3::<f64>::identity();
        let p =
            phi * phi * phi - 3.0 * beta * phi * phi + 3.0 * beta * beta * phi - beta.powi(3) * id;
        let l = p * obs_inv * Vector3::new(0.0, 0.0, 1.0);
        let all = phi.iter().chain(gamma.iter()).chain(l.iter());
        if all.clone().any(|v| !v.is_finite()) {
            return Err(ControlConfigError::Discretization("non-finite matrices"));
        }
        Ok(ZohObserver {
            phi: [
                [phi[(0, 0)], phi[(0, 1)], phi[(0, 2)]],
                [phi[(1, 0)], phi[(1, 1)], phi[(1, 2)]],
                [phi[(2, 0)], phi[(2, 1)], phi[(2, 2)]],
            ],
            gamma: [gamma[0], gamma[1], gamma[2]],
            l: [l[0], l[1], l[2]],
        })
    }
}

/// Observer state plus whatever its discretization needs.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Eso3 {
    wo: f64,
    disc: Discretization,
    z: [f64; 3],
    /// Sample period the ZOH matrices were built for (0 = not yet).
    zoh_dt: f64,
    zoh: Option<ZohObserver>,
}

impl Eso3 {
    pub fn new(wo: f64, disc: Discretization) -> Self {
        Eso3 {
            wo,
            disc,
            z: [0.0; 3],
            zoh_dt: 0.0,
            zoh: None,
        }
    }

    pub fn state(&self) -> [f64; 3] {
        self.z
    }

    pub fn set_state(&mut self, z: [f64; 3]) {
        self.z = z;
    }

    pub fn bandwidth(&self) -> f64 {
        self.wo
    }

    /// Change ωo keeping the estimates (the ZOH matrices are rebuilt on the next update).
    pub fn set_bandwidth(&mut self, wo: f64, disc: Discretization) {
        if wo != self.wo || disc != self.disc {
            self.wo = wo;
            self.disc = disc;
            self.zoh_dt = 0.0;
            self.zoh = None;
        }
    }

    /// One sample: the measured output `y` and the input `bu` (N/s², entering F'') that acted over the last
    /// period. Returns false if the period is invalid or the state became non-finite.
    pub fn update(&mut self, y: f64, bu: f64, dt: f64) -> bool {
        if !(dt.is_finite() && dt > 0.0) {
            return false;
        }
        let z = self.z;
        let next = match self.disc {
            Discretization::Euler => {
                let wo = self.wo;
                let err = y - z[0];
                [
                    z[0] + dt * (z[1] + 3.0 * wo * err),
                    z[1] + dt * (z[2] + bu + 3.0 * wo * wo * err),
                    z[2] + dt * (wo * wo * wo * err),
                ]
            }
            Discretization::Zoh => {
                if self.zoh.is_none() || self.zoh_dt != dt {
                    match ZohObserver::design(self.wo, dt) {
                        Ok(m) => {
                            self.zoh = Some(m);
                            self.zoh_dt = dt;
                        }
                        Err(_) => return false,
                    }
                }
                let Some(m) = self.zoh.as_ref() else {
                    return false;
                };
                let mut p = [0.0; 3];
                for (r, pr) in p.iter_mut().enumerate() {
                    *pr = m.phi[r][0] * z[0]
                        + m.phi[r][1] * z[1]
                        + m.phi[r][2] * z[2]
                        + m.gamma[r] * bu;
                }
                let err = y - p[0];
                [
                    p[0] + m.l[0] * err,
                    p[1] + m.l[1] * err,
                    p[2] + m.l[2] * err,
                ]
            }
        };
        if next.iter().all(|v| v.is_finite()) {
            self.z = next;
            true
        } else {
            false
        }
    }
}
