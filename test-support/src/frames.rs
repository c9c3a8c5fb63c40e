//! Frame-level helpers for driving `SimBus` as a CiA 301/402 master would, one frame at a time, with the
//! shared codecs (SDO expedited read/write, one cycle = RPDO1 + SYNC, TPDO1 decode). Used by
//! `tests/sim_safety.rs` (`#[path]`-included there).

use sead::io::can::{Bus, BusEvent, CanFrame};
use sead::io::canopen::NodeId;
use sead::io::canopen::emcy::Emcy;
use sead::io::canopen::nmt::{
    NmtCommand, NmtState, NmtTarget, encode_heartbeat, encode_nmt, encode_sync,
};
use sead::io::canopen::pdo::{Rpdo1, Tpdo1};
use sead::io::canopen::sdo::{Expedited, Initiate, ObjAddr, SdoAbort, SdoRequest, SdoResponse};
use sead::io::cia402::{Cia402State, Command};
use sead::sim::SimBus;

pub const NODE: u8 = 1;
/// The master's node id (sead's `[drive] master_node_id` default).
pub const MASTER: u8 = 0x7F;

pub fn node() -> NodeId {
    NodeId::new(NODE).unwrap()
}

pub fn drain(bus: &mut SimBus) -> Vec<BusEvent> {
    let mut v = Vec::new();
    while let Some(r) = bus.try_recv().unwrap() {
        v.push(r.event);
    }
    v
}

pub fn frames_with_id(events: &[BusEvent], id: u32) -> Vec<CanFrame> {
    events
        .iter()
        .filter_map(|e| match e {
            BusEvent::Frame(f) if f.id() == id => Some(*f),
            _ => None,
        })
        .collect()
}

pub fn emcys(events: &[BusEvent]) -> Vec<Emcy> {
    frames_with_id(events, 0x080 + u32::from(NODE))
        .iter()
        .map(|f| Emcy::decode(f).unwrap())
        .collect()
}

/// One SDO request; `None` when the drive did not answer (it is off the bus).
pub fn try_sdo(bus: &mut SimBus, req: SdoRequest) -> Option<SdoResponse> {
    bus.send(&req.to_frame(node())).unwrap();
    let ev = drain(bus);
    let resp = frames_with_id(&ev, 0x580 + u32::from(NODE));
    assert!(
        resp.len() <= 1,
        "at most one SDO response per request: {ev:?}"
    );
    resp.first()
        .map(|f| SdoResponse::from_bytes(f.data()).unwrap())
}

pub fn sdo(bus: &mut SimBus, req: SdoRequest) -> SdoResponse {
    try_sdo(bus, req).expect("an SDO response")
}

pub fn read(bus: &mut SimBus, index: u16, sub: u8) -> Result<u32, SdoAbort> {
    let addr = ObjAddr::new(index, sub);
    uploaded(addr, sdo(bus, SdoRequest::InitiateUpload { addr }))
}

/// The answer to an expedited upload of `addr`: its value or its abort (anything else fails the test).
pub fn uploaded(addr: ObjAddr, response: SdoResponse) -> Result<u32, SdoAbort> {
    match response {
        SdoResponse::InitiateUpload {
            addr: a,
            init: Initiate::Expedited(e),
        } if a == addr => Ok(e.as_u32()),
        SdoResponse::Abort { addr: a, abort } if a == addr => Err(abort),
        other => panic!("unexpected response {other:?}"),
    }
}

pub fn write(bus: &mut SimBus, index: u16, sub: u8, data: &[u8]) -> Result<(), SdoAbort> {
    let addr = ObjAddr::new(index, sub);
    let init = Initiate::Expedited(Expedited::new(data).unwrap());
    match sdo(bus, SdoRequest::InitiateDownload { addr, init }) {
        SdoResponse::InitiateDownload { addr: a } if a == addr => Ok(()),
        SdoResponse::Abort { addr: a, abort } if a == addr => Err(abort),
        other => panic!("unexpected response {other:?}"),
    }
}

/// One cycle as the daemon runs it: RPDO (if given), SYNC; returns what came back.
pub fn cycle(bus: &mut SimBus, rpdo: Option<Rpdo1>) -> Vec<BusEvent> {
    if let Some(r) = rpdo {
        bus.send(&r.encode(node())).unwrap();
    }
    bus.send(&encode_sync()).unwrap();
    drain(bus)
}

pub fn run(target_torque: i16) -> Rpdo1 {
    Rpdo1 {
        controlword: Command::EnableOperation.controlword(),
        target_torque,
    }
}

pub fn tpdo(events: &[BusEvent]) -> Option<Tpdo1> {
    frames_with_id(events, 0x180 + u32::from(NODE))
        .first()
        .map(|f| Tpdo1::decode(f).unwrap())
}

pub fn state_of(events: &[BusEvent]) -> Cia402State {
    Cia402State::from_statusword(tpdo(events).expect("a TPDO1 each SYNC").statusword).unwrap()
}

/// The master's heartbeat (node `MASTER`, operational).
pub fn master_heartbeat(bus: &mut SimBus) {
    bus.send(&encode_heartbeat(
        NodeId::new(MASTER).unwrap(),
        NmtState::Operational,
    ))
    .unwrap();
}

pub fn nmt(bus: &mut SimBus, cmd: NmtCommand) {
    bus.send(&encode_nmt(cmd, NmtTarget::Node(node()))).unwrap();
}

/// CST mode, NMT start and the 402 enable sequence, one command per cycle; returns the state after each.
pub fn enable(bus: &mut SimBus) -> Vec<Cia402State> {
    write(bus, 0x6060, 0, &[10]).unwrap();
    nmt(bus, NmtCommand::Start);
    let mut seen = Vec::new();
    for cmd in [
        Command::Shutdown,
        Command::SwitchOn,
        Command::EnableOperation,
    ] {
        let r = Rpdo1 {
            controlword: cmd.controlword(),
            target_torque: 0,
        };
        seen.push(state_of(&cycle(bus, Some(r))));
    }
    seen
}
