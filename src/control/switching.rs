//! One controller type the daemon holds: any of the four laws, with bumpless retuning and switching at run
//! time. Changing gains of the running law keeps its estimates; changing the law hands the new one the last
//! measured force and the last applied command (`reset_to`), so the command stays continuous.

use super::dobc::Dobc;
use super::eeso::EesoMffc;
use super::leso::LesoMffc;
use super::params::{ControlConfigError, DobcParams, EesoParams, LesoParams, PidFcParams};
use super::pid_fc::PidFc;
use super::{ControlFault, Estimates, ForceController, Reference};

/// Which law.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ControllerKind {
    Eeso,
    Leso,
    PidFc,
    Dobc,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 4] = [
        ControllerKind::PidFc,
        ControllerKind::Dobc,
        ControllerKind::Leso,
        ControllerKind::Eeso,
    ];

    /// The name used in tables, JSON and the daemon's configuration.
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::Eeso => "eeso-mffc",
            ControllerKind::Leso => "leso-mffc",
            ControllerKind::PidFc => "pid-fc",
            ControllerKind::Dobc => "dobc",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// The parameters of one law; the variant selects the law.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Gains {
    Eeso(EesoParams),
    Leso(LesoParams),
    PidFc(PidFcParams),
    Dobc(DobcParams),
}

impl Gains {
    pub fn kind(&self) -> ControllerKind {
        match self {
            Gains::Eeso(_) => ControllerKind::Eeso,
            Gains::Leso(_) => ControllerKind::Leso,
            Gains::PidFc(_) => ControllerKind::PidFc,
            Gains::Dobc(_) => ControllerKind::Dobc,
        }
    }

    /// The default tuning of a law.
    pub fn default_for(kind: ControllerKind) -> Self {
        match kind {
            ControllerKind::Eeso => Gains::Eeso(EesoParams::default()),
            ControllerKind::Leso => Gains::Leso(LesoParams::default()),
            ControllerKind::PidFc => Gains::PidFc(PidFcParams::default()),
            ControllerKind::Dobc => Gains::Dobc(DobcParams::default()),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
enum Law {
    Eeso(EesoMffc),
    Leso(LesoMffc),
    PidFc(PidFc),
    Dobc(Dobc),
}

impl Law {
    fn new(gains: Gains) -> Result<Self, ControlConfigError> {
        Ok(match gains {
            Gains::Eeso(p) => Law::Eeso(EesoMffc::new(p)?),
            Gains::Leso(p) => Law::Leso(LesoMffc::new(p)?),
            Gains::PidFc(p) => Law::PidFc(PidFc::new(p)?),
            Gains::Dobc(p) => Law::Dobc(Dobc::new(p)?),
        })
    }

    fn as_dyn(&mut self) -> &mut dyn ForceController {
        match self {
            Law::Eeso(c) => c,
            Law::Leso(c) => c,
            Law::PidFc(c) => c,
            Law::Dobc(c) => c,
        }
    }

    fn as_ref(&self) -> &dyn ForceController {
        match self {
            Law::Eeso(c) => c,
            Law::Leso(c) => c,
            Law::PidFc(c) => c,
            Law::Dobc(c) => c,
        }
    }
}

/// Any force controller, switchable at run time. `Copy` and fixed-size: no allocation anywhere.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Controller {
    law: Law,
    gains: Gains,
    last_force: f64,
    last_u: f64,
}

impl Controller {
    pub fn new(gains: Gains) -> Result<Self, ControlConfigError> {
        Ok(Controller {
            law: Law::new(gains)?,
            gains,
            last_force: 0.0,
            last_u: 0.0,
        })
    }

    pub fn kind(&self) -> ControllerKind {
        self.gains.kind()
    }

    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// New gains. Same law: retuned in place, estimates kept. Another law: `switch` from the last force and
    /// command. Either way the next command starts where the last one was. On error nothing changes.
    pub fn retune(&mut self, gains: Gains) -> Result<(), ControlConfigError> {
        match (&mut self.law, gains) {
            (Law::Eeso(c), Gains::Eeso(p)) => c.retune(p)?,
            (Law::Leso(c), Gains::Leso(p)) => c.retune(p)?,
            (Law::PidFc(c), Gains::PidFc(p)) => c.retune(p)?,
            (Law::Dobc(c), Gains::Dobc(p)) => c.retune(p)?,
            _ => return self.switch(gains, self.last_force, self.last_u),
        }
        self.gains = gains;
        Ok(())
    }

    /// Replace the law, handing over the measured force (N) and the command last applied (Nm).
    pub fn switch(
        &mut self,
        gains: Gains,
        force_n: f64,
        last_u: f64,
    ) -> Result<(), ControlConfigError> {
        let mut law = Law::new(gains)?;
        law.as_dyn().reset_to(force_n, last_u);
        self.law = law;
        self.gains = gains;
        Ok(())
    }
}

impl ForceController for Controller {
    fn step(&mut self, force_n: f64, reference: &Reference, dt: f64) -> Result<f64, ControlFault> {
        let u = self.law.as_dyn().step(force_n, reference, dt)?;
        self.last_force = force_n;
        self.last_u = u;
        Ok(u)
    }

    fn reset_to(&mut self, force_n: f64, applied_u: f64) {
        self.law.as_dyn().reset_to(force_n, applied_u);
        self.last_force = force_n;
        self.last_u = applied_u;
    }

    fn estimates(&self) -> Estimates {
        self.law.as_ref().estimates()
    }
}
