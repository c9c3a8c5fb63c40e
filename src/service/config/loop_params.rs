//! Service side (start-up). The loop's own parameters (`rt::params`) from the validated settings: the one
//! place the service side's view of an axis becomes the loop's.

use super::{AxisSettings, Settings};
use crate::rt::lease::LeaseParams;
use crate::rt::params::{AxisParams, CycleParams};

impl From<&AxisSettings> for AxisParams {
    fn from(a: &AxisSettings) -> Self {
        Self {
            name: a.name.clone(),
            controller: a.controller,
            reference: a.reference,
            limits: a.limits,
            actuator: a.actuator,
            spring: a.sensor.params.spring,
            sensor: a.sensor.checks,
        }
    }
}

impl From<&Settings> for CycleParams {
    fn from(s: &Settings) -> Self {
        Self {
            axes: s.axes.iter().map(AxisParams::from).collect(),
            group: s.group,
            cycle: s.cycle,
            lease: LeaseParams {
                default_ms: s.socket.lease_ms,
                fallback: s.socket.on_lease_expired,
            },
        }
    }
}
