//! Service side, start-up only. Who may be enabled without an operator: `enable_on_start` is honoured for the
//! embedded simulator (`bus.kind = "sim"`) and for a drive whose identity object 0x1018 (vendor id, product
//! code) is the project's simulator (`sea-sim run`, the values of `sim::od`); any other drive, or one whose
//! identity cannot be read, refuses the start with a message that says why and what to change.
//!
//! The identity is read here by SDO on the bus before the actuators are built (the drive start-up of the
//! loop reads none yet); a bounded, blocking exchange, never on the 1 kHz path.

use std::time::Duration;

use crate::io::actuator::DriveIdentity;
use crate::io::can::{Bus, BusError, BusEvent, Outbox};
use crate::io::canopen::NodeId;
use crate::io::canopen::sdo::ObjAddr;
use crate::io::canopen::sdo_client::{SdoClient, SdoDone, SdoError};
use sead_od::index;

/// The identity the project's simulated drive reports (`sim::od`'s 0x1018).
pub fn simulator_identity() -> DriveIdentity {
    DriveIdentity {
        vendor_id: crate::sim::od::VENDOR_ID,
        product_code: crate::sim::od::PRODUCT_CODE,
    }
}

#[derive(Debug, thiserror::Error)]
pub enum IdentityError {
    #[error("bus: {0}")]
    Bus(#[from] BusError),
    #[error("{0}")]
    Sdo(SdoError),
    #[error("0x1018:{sub} answered {len} bytes, expected 4")]
    Length { sub: u8, len: usize },
}

/// Why `enable_on_start = true` is not honoured.
#[derive(Debug, thiserror::Error)]
pub enum EnableOnStartRefused {
    #[error(
        "[cycle] enable_on_start = true is refused: the drive at node {node} is not the project's \
         simulator ({found}; the simulator is {sim}). A real actuator is enabled by an operator \
         (seactl enable); set enable_on_start = false"
    )]
    NotSimulator {
        node: u8,
        found: DriveIdentity,
        sim: DriveIdentity,
    },
    #[error(
        "[cycle] enable_on_start = true is refused: the identity 0x1018 of the drive at node {node} \
         could not be read ({source}); only the project's simulator may be enabled on start: set \
         enable_on_start = false"
    )]
    Unreadable {
        node: u8,
        #[source]
        source: IdentityError,
    },
}

/// Whether `identity` (read from the drive at `node`) may be enabled on start.
pub fn check_enable_on_start(
    node: NodeId,
    identity: Result<DriveIdentity, IdentityError>,
) -> Result<(), EnableOnStartRefused> {
    let sim = simulator_identity();
    match identity {
        Ok(found) if found == sim => Ok(()),
        Ok(found) => Err(EnableOnStartRefused::NotSimulator {
            node: node.get(),
            found,
            sim,
        }),
        Err(source) => Err(EnableOnStartRefused::Unreadable {
            node: node.get(),
            source,
        }),
    }
}

/// Read 0x1018:1 and :2 from `node` by SDO, each within `timeout`; `now` is the monotonic clock (ns).
pub fn read_identity<B: Bus>(
    bus: &mut B,
    node: NodeId,
    timeout: Duration,
    now: fn() -> u64,
) -> Result<DriveIdentity, IdentityError> {
    let mut sdo = SdoClient::new(node, timeout.as_nanos() as u64);
    let mut read = |sub: u8| -> Result<u32, IdentityError> {
        sdo.start_upload(ObjAddr::new(index::IDENTITY, sub), now())
            .map_err(IdentityError::Sdo)?;
        let response_id = node.cob_id(0x580);
        loop {
            let mut out = Outbox::<4>::new();
            sdo.poll(now(), &mut out);
            out.flush_to(bus)?;
            if let Some(r) = sdo.take_result() {
                return match r.map_err(IdentityError::Sdo)? {
                    SdoDone::Uploaded { len: 4, .. } => {
                        let d = sdo.data();
                        Ok(u32::from_le_bytes([d[0], d[1], d[2], d[3]]))
                    }
                    SdoDone::Uploaded { len, .. } => Err(IdentityError::Length { sub, len }),
                    SdoDone::Downloaded { .. } => Err(IdentityError::Length { sub, len: 0 }),
                };
            }
            bus.wait(Duration::from_millis(5))?;
            while let Some(rx) = bus.try_recv()? {
                if let BusEvent::Frame(f) = rx.event
                    && f.id() == response_id
                {
                    sdo.handle(f.data(), now());
                }
            }
        }
    };
    Ok(DriveIdentity {
        vendor_id: read(1)?,
        product_code: read(2)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::can::{CanFrame, Received};
    use crate::io::canopen::sdo::{Expedited, Initiate, SdoRequest, SdoResponse};

    /// A drive that answers SDO uploads of 0x1018 with the given identity, or says nothing.
    struct Drive {
        node: NodeId,
        identity: Option<DriveIdentity>,
        inbox: Vec<CanFrame>,
    }

    impl Bus for Drive {
        fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
            let Some(id) = self.identity else {
                return Ok(());
            };
            if frame.id() != self.node.cob_id(0x600) {
                return Ok(());
            }
            if let Ok(SdoRequest::InitiateUpload { addr }) = SdoRequest::from_bytes(frame.data()) {
                let v = if addr.sub == 1 {
                    id.vendor_id
                } else {
                    id.product_code
                };
                let init = Initiate::Expedited(Expedited::new(&v.to_le_bytes()).expect("4 bytes"));
                self.inbox
                    .push(SdoResponse::InitiateUpload { addr, init }.to_frame(self.node));
            }
            Ok(())
        }

        fn try_recv(&mut self) -> Result<Option<Received>, BusError> {
            Ok(self.inbox.pop().map(|f| Received {
                event: BusEvent::Frame(f),
                timestamp_ns: None,
            }))
        }

        fn wait(&mut self, timeout: Duration) -> Result<bool, BusError> {
            if self.inbox.is_empty() {
                std::thread::sleep(timeout);
            }
            Ok(!self.inbox.is_empty())
        }
    }

    fn ask(identity: Option<DriveIdentity>) -> Result<(), EnableOnStartRefused> {
        let node = NodeId::new(1).expect("node");
        let mut bus = Drive {
            node,
            identity,
            inbox: Vec::new(),
        };
        let read = read_identity(&mut bus, node, Duration::from_millis(50), crate::os::now_ns);
        check_enable_on_start(node, read)
    }

    #[test]
    fn the_simulator_may_be_enabled_on_start() {
        use crate::sim::od::{ObjectDictionary, OdDefaults};
        let od = ObjectDictionary::new(&OdDefaults {
            node_id: 1,
            heartbeat_ms: 0,
            rated_torque_mnm: 1,
            rated_current_ma: 1,
            max_torque_permille: 1000,
            max_current_permille: 1000,
        });
        let sim = simulator_identity();
        assert_eq!(
            (sim.vendor_id, sim.product_code),
            (od.get(index::IDENTITY, 1), od.get(index::IDENTITY, 2)),
            "what the simulated drive's 0x1018 answers"
        );
        ask(Some(sim)).expect("the simulator's identity is accepted");
    }

    #[test]
    fn another_drive_is_refused_naming_both_identities() {
        let other = DriveIdentity {
            vendor_id: 0x9A,
            product_code: 0x0003_0924,
        };
        let text = ask(Some(other)).expect_err("refused").to_string();
        for part in [
            "enable_on_start = true is refused",
            "node 1",
            "vendor 0x0000009a, product 0x00030924",
            "product 0x5ea00001",
            "enable_on_start = false",
        ] {
            assert!(text.contains(part), "{part:?} missing in: {text}");
        }
        let same_product = DriveIdentity {
            vendor_id: 0x9A,
            ..simulator_identity()
        };
        assert!(ask(Some(same_product)).is_err(), "the vendor counts too");
    }

    #[test]
    fn a_silent_drive_is_refused_as_unreadable() {
        let text = ask(None).expect_err("refused").to_string();
        assert!(text.contains("could not be read"), "{text}");
        assert!(text.contains("0x1018:1 timed out"), "{text}");
    }
}
