//! Hand-written fixtures from the fact sheet's kinds of facts (not the vendors' files): a commissioned DCF,
//! CompactSubObj, `$NODEID`, Latin-1 and CRLF, an ESI with two devices and an Ingenia-like Sm/0x1C12
//! disagreement; and malformed files whose errors name the line or element and what was expected.

use sead_od::units::{TorqueScaleSource, torque_scale};
use sead_od::{
    Access, AssignmentSource, DataType, Error, InitCmdFate, Location, Mode, ObjectKind,
    PdoDirection, Value, ValueSel, eds, esi, parse_eds_value,
};

/// A DCF in the shape of a commissioned maxon file: device defaults and one node's parameter values.
const DCF: &str = "\
; a comment line\n\
[FileInfo]\n\
FileName=fixture.dcf\n\
CreatedBy=sead\n\
\n\
[DeviceInfo]\n\
VendorName=Test ÄG\n\
VendorNumber=0x000000FB\n\
ProductName=Fixture Drive\n\
ProductNumber=0x65520000\n\
RevisionNumber=0x01700000\n\
NrOfRXPDO=1\n\
NrOfTXPDO=1\n\
\n\
[DeviceComissioning]\n\
NodeID=5\n\
NodeName=axis\n\
LSS_SerialNumber=0x29001321\n\
\n\
[VendorSection]\n\
Anything=goes here\n\
\n\
[MandatoryObjects]\n\
SupportedObjects=1\n\
1=0x1000\n\
\n\
[OptionalObjects]\n\
SupportedObjects=6\n\
1=0x1003\n\
2=0x1400\n\
3=0x1600\n\
4=0x6076\n\
5=0x6502\n\
6=0x60C2\n\
\n\
[ManufacturerObjects]\n\
SupportedObjects=2\n\
1=0x3001\n\
2=0x2000\n\
\n\
[1000]\n\
ParameterName=Device type\n\
DataType=0x0007\n\
AccessType=ro\n\
DefaultValue=0x00020192\n\
PDOMapping=0\n\
\n\
[1003]\n\
ParameterName=Error history\n\
ObjectType=0x8\n\
DataType=0x0007\n\
AccessType=ro\n\
CompactSubObj=3\n\
PDOMapping=0\n\
\n\
[1003Name]\n\
NrOfEntries=1\n\
2=Second error\n\
\n\
[1003Value]\n\
NrOfEntries=1\n\
1=0x1234\n\
\n\
[1400]\n\
ParameterName=RPDO1 communication\n\
ObjectType=0x9\n\
SubNumber=3\n\
\n\
[1400sub0]\n\
ParameterName=Highest sub-index\n\
DataType=0x0005\n\
AccessType=ro\n\
DefaultValue=2\n\
\n\
[1400sub1]\n\
ParameterName=COB-ID\n\
DataType=0x0007\n\
AccessType=rw\n\
DefaultValue=$NODEID+0x200\n\
\n\
[1400sub2]\n\
ParameterName=Transmission type\n\
DataType=0x0005\n\
AccessType=rw\n\
DefaultValue=0xFF\n\
ParameterValue=1\n\
\n\
[1600]\n\
ParameterName=RPDO1 mapping\n\
ObjectType=0x9\n\
SubNumber=3\n\
\n\
[1600sub0]\n\
ParameterName=Number of entries\n\
DataType=0x0005\n\
AccessType=rw\n\
DefaultValue=1\n\
ParameterValue=2\n\
LowLimit=0\n\
HighLimit=8\n\
\n\
[1600sub1]\n\
ParameterName=Entry 1\n\
DataType=0x0007\n\
AccessType=rw\n\
DefaultValue=0x60400010\n\
ParameterValue=0x60710010\n\
\n\
[1600sub2]\n\
ParameterName=Entry 2\n\
DataType=0x0007\n\
AccessType=rw\n\
ParameterValue=0x60600008\n\
\n\
[6076]\n\
ParameterName=Motor rated torque\n\
DataType=0x0007\n\
AccessType=rw\n\
DefaultValue=0\n\
ParameterValue=512871\n\
ObjFlags=1\n\
\n\
[6502]\n\
ParameterName=Supported drive modes\n\
DataType=0x0007\n\
AccessType=ro\n\
PDOMapping=1\n\
ParameterValue=0x000003A5\n\
\n\
[60C2]\n\
ParameterName=Interpolation time period\n\
ObjectType=0x9\n\
SubNumber=2\n\
\n\
[60C2sub1]\n\
ParameterName=Period\n\
DataType=0x0005\n\
AccessType=rww\n\
DefaultValue=0\n\
PDOMapping=1\n\
\n\
[60C2sub2]\n\
ParameterName=Index\n\
DataType=0x0002\n\
AccessType=rww\n\
DefaultValue=-3\n\
\n\
[3001]\n\
ParameterName=Motor data\n\
ObjectType=0x9\n\
\n\
[3001sub1]\n\
ParameterName=Nominal current\n\
DataType=0x0007\n\
AccessType=rw\n\
DefaultValue=15000\n\
ParameterValue=4760\n\
\n\
[3001sub5]\n\
ParameterName=Torque constant\n\
DataType=0x0007\n\
AccessType=rw\n\
DefaultValue=0\n\
ParameterValue=107746\n\
\n\
[2000]\n\
ParameterName=Drehmoment-Überwachung µNm\n\
DataType=0x0003\n\
AccessType=rw\n\
DefaultValue=0xF040\n\
LowLimit=-4000\n\
HighLimit=0x0FA0\n\
";

fn latin1_crlf(s: &str) -> Vec<u8> {
    s.replace('\n', "\r\n")
        .chars()
        .map(|c| u8::try_from(u32::from(c)).unwrap_or(b'?'))
        .collect()
}

#[test]
fn commissioned_dcf_keeps_default_and_parameter_values() {
    let bytes = latin1_crlf(DCF);
    assert!(
        std::str::from_utf8(&bytes).is_err(),
        "the fixture really is Latin-1"
    );
    let od = eds::parse_bytes(&bytes, "fixture.dcf").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(od.identity.vendor_name.as_deref(), Some("Test ÄG"));
    assert_eq!(od.identity.serial, Some(0x2900_1321));
    assert_eq!(od.node_id(), Some(5));
    assert_eq!(
        od.sub(0x2000, 0).map(|s| s.name.as_str()),
        Some("Drehmoment-Überwachung µNm")
    );
    // A hex literal in INTEGER16 is its bit pattern; limits are typed like the value.
    let s = od.sub(0x2000, 0).unwrap_or_else(|| panic!("0x2000"));
    assert_eq!(
        (s.default.clone(), s.low_limit.clone(), s.high_limit.clone()),
        (
            Some(Value::Signed(-4032)),
            Some(Value::Signed(-4000)),
            Some(Value::Signed(4000))
        )
    );
    let rt = od.sub(0x6076, 0).unwrap_or_else(|| panic!("0x6076"));
    assert_eq!(
        (rt.default.clone(), rt.parameter.clone(), rt.obj_flags),
        (Some(Value::Unsigned(0)), Some(Value::Unsigned(512_871)), 1)
    );
    assert_eq!(
        od.supported_modes(ValueSel::Default),
        None,
        "no DefaultValue"
    );
    let m = od
        .supported_modes(ValueSel::Commissioned)
        .map(|m| m.modes())
        .unwrap_or_default();
    assert!(m.contains(&Mode::CyclicSyncTorque) && !m.contains(&Mode::ProfileTorque));
    assert_eq!(
        od.value(0x60C2, 2, ValueSel::Default),
        Some(&Value::Signed(-3))
    );
    assert_eq!(
        od.sub(0x60C2, 1).map(|s| (s.access, s.pdo_mappable())),
        Some((Access::Rww, true))
    );
    // $NODEID stays an expression in the model; the DCF's node id resolves it.
    assert_eq!(
        od.value(0x1400, 1, ValueSel::Default),
        Some(&Value::NodeIdPlus(0x200))
    );
    assert_eq!(od.uint(0x1400, 1, ValueSel::Default), Some(0x205));
    assert_eq!(
        od.resolve(9).value(0x1400, 1, ValueSel::Default),
        Some(&Value::Unsigned(0x209))
    );
    let def = od
        .canopen_pdos(ValueSel::Default, "fixture")
        .unwrap_or_else(|e| panic!("{e}"));
    let pv = od
        .canopen_pdos(ValueSel::Commissioned, "fixture")
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(def[0].objects(), [(0x6040, 0)]);
    assert_eq!(
        def[0].comm.as_ref().and_then(|c| c.transmission_type),
        Some(0xFF)
    );
    let offsets: Vec<(u16, u32, u16)> = pv[0]
        .entries
        .iter()
        .map(|e| (e.index, e.bit_offset, e.bit_len))
        .collect();
    assert_eq!(offsets, [(0x6071, 0, 16), (0x6060, 16, 8)]);
    assert_eq!(
        pv[0].comm.as_ref().and_then(|c| c.transmission_type),
        Some(1)
    );
    assert_eq!(
        pv[0].comm.as_ref().and_then(|c| c.cob_id.clone()),
        Some(Value::Unsigned(0x205))
    );
    assert_eq!(pv[0].byte_len(), 3);
    // The maxon rule applies (vendor 0xFB with 0x3001 motor data): µNm.
    let t = torque_scale(&od, ValueSel::Commissioned);
    assert_eq!(
        t.source,
        TorqueScaleSource::RatedTorqueMaxonMicroNm {
            value: 512_871,
            motor_data_agrees: Some(true)
        }
    );
}

#[test]
fn compact_sub_objects_expand() {
    let od = eds::parse(DCF, "fixture.dcf").unwrap_or_else(|e| panic!("{e}"));
    let o = od.object(0x1003).unwrap_or_else(|| panic!("0x1003"));
    assert_eq!(o.kind, ObjectKind::Array);
    assert_eq!(o.subs.len(), 4);
    assert_eq!(
        od.value(0x1003, 0, ValueSel::Default),
        Some(&Value::Unsigned(3))
    );
    assert_eq!(
        od.value(0x1003, 1, ValueSel::Default),
        Some(&Value::Unsigned(0x1234))
    );
    assert_eq!(
        od.sub(0x1003, 2).map(|s| s.name.as_str()),
        Some("Second error")
    );
    assert_eq!(
        od.sub(0x1003, 3)
            .map(|s| (s.name.as_str(), s.data_type, s.access)),
        Some(("Error history3", DataType::Unsigned32, Access::Ro))
    );
}

#[test]
fn eds_literals_follow_cia_306() {
    assert_eq!(
        parse_eds_value("010", DataType::Unsigned8),
        Ok(Value::Unsigned(8)),
        "leading 0 is octal"
    );
    assert_eq!(
        parse_eds_value("08", DataType::Unsigned8),
        Ok(Value::Unsigned(8)),
        "no valid octal: decimal"
    );
    assert_eq!(
        parse_eds_value("$NodeID + 0x180", DataType::Unsigned32),
        Ok(Value::NodeIdPlus(0x180))
    );
    assert_eq!(
        parse_eds_value("0x80+$NODEID", DataType::Unsigned32),
        Ok(Value::NodeIdPlus(0x80))
    );
    assert_eq!(
        parse_eds_value("$NODEID", DataType::Unsigned32),
        Ok(Value::NodeIdPlus(0))
    );
    assert_eq!(
        parse_eds_value("0xFF", DataType::Integer8),
        Ok(Value::Signed(-1))
    );
    assert_eq!(parse_eds_value("-129", DataType::Integer8).ok(), None);
    assert_eq!(parse_eds_value("256", DataType::Unsigned8).ok(), None);
    assert_eq!(
        parse_eds_value("0x3F800000", DataType::Real32),
        Ok(Value::Real(1.0))
    );
    assert_eq!(
        parse_eds_value("0102ff", DataType::OctetString),
        Ok(Value::Bytes(vec![1, 2, 0xFF]))
    );
}

/// Two devices, unknown elements, a comment, a DataType defined after its use, an array record,
/// Ingenia's kind of disagreement on one device and a fixed-map (PdoAssign false) device as the other.
const ESI: &str = r##"<?xml version="1.0" encoding="ISO-8859-1"?>
<!-- hand-written fixture -->
<EtherCATInfo Version="1.4">
  <Vendor><Id>#x0000029C</Id><Name>Vendör</Name><VendorSpecific><Foo/></VendorSpecific></Vendor>
  <Descriptions>
    <Groups><Group><Type>G</Type><Name>G</Name></Group></Groups>
    <Devices>
      <Device Physics="YY">
        <Type ProductCode="#x10" RevisionNo="#x1">Boot</Type>
        <Name LcId="1031">Urlader</Name>
        <Name LcId="1033">Bootloader</Name>
      </Device>
      <Device Physics="YY">
        <Type ProductCode="46338049" RevisionNo="327700">Drive</Type>
        <Name><![CDATA[Drive Rev:1]]></Name>
        <Profile>
          <ChannelInfo><ProfileNo>402</ProfileNo></ChannelInfo>
          <Dictionary>
            <DataTypes>
              <DataType><Name>DT1C12</Name><BitSize>48</BitSize>
                <SubItem><SubIdx>0</SubIdx><Name>Count</Name><Type>USINT</Type><BitSize>8</BitSize><BitOffs>0</BitOffs><Flags><Access>rw</Access></Flags></SubItem>
                <SubItem><Name>Elements</Name><Type>DT1C12ARR</Type><BitSize>32</BitSize><BitOffs>16</BitOffs><Flags><Access>rw</Access></Flags></SubItem>
              </DataType>
              <DataType><Name>DT1C12ARR</Name><BaseType>UINT</BaseType><BitSize>32</BitSize><ArrayInfo><LBound>1</LBound><Elements>2</Elements></ArrayInfo></DataType>
              <DataType><Name>DT60C2</Name><BitSize>24</BitSize>
                <SubItem><SubIdx>0</SubIdx><Name>Highest</Name><Type>USINT</Type><BitSize>8</BitSize><BitOffs>0</BitOffs></SubItem>
                <SubItem><SubIdx>1</SubIdx><Name>Period</Name><Type>USINT</Type><BitSize>8</BitSize><BitOffs>8</BitOffs><Flags><Access>rw</Access></Flags></SubItem>
                <SubItem><SubIdx>2</SubIdx><Name>Index</Name><Type>SINT</Type><BitSize>8</BitSize><BitOffs>16</BitOffs><Flags><Access>rw</Access></Flags></SubItem>
              </DataType>
              <DataType><Name>DT1C32</Name><BitSize>80</BitSize>
                <SubItem><SubIdx>0</SubIdx><Name>Count</Name><Type>USINT</Type><BitSize>8</BitSize><BitOffs>0</BitOffs></SubItem>
                <SubItem><SubIdx>2</SubIdx><Name>Cycle time</Name><Type>UDINT</Type><BitSize>32</BitSize><BitOffs>16</BitOffs></SubItem>
                <SubItem><SubIdx>5</SubIdx><Name>Minimum cycle time</Name><Type>UDINT</Type><BitSize>32</BitSize><BitOffs>48</BitOffs></SubItem>
              </DataType>
            </DataTypes>
            <Objects>
              <Object><Index>#x1c12</Index><Name>RxPDO assign</Name><Type>DT1C12</Type><BitSize>48</BitSize>
                <Info>
                  <SubItem><Name>Count</Name><Info><DefaultData>00</DefaultData></Info></SubItem>
                  <SubItem><Name>Assigned 1</Name><Info><DefaultData>0000</DefaultData></Info></SubItem>
                </Info>
              </Object>
              <Object><Index>#x1C32</Index><Name>SM output parameter</Name><Type>DT1C32</Type><BitSize>80</BitSize>
                <Info>
                  <SubItem><Name>Count</Name><Info><DefaultValue>5</DefaultValue></Info></SubItem>
                  <SubItem><Name>Cycle time</Name><Info><DefaultValue>#x000F4240</DefaultValue></Info></SubItem>
                  <SubItem><Name>Minimum cycle time</Name><Info><DefaultData>a0860100</DefaultData></Info></SubItem>
                </Info>
              </Object>
              <Object><Index>#x60C2</Index><Name>Interpolation time period</Name><Type>DT60C2</Type><BitSize>24</BitSize>
                <Info><SubItem><Name>Index</Name><Info><DefaultData>fd</DefaultData></Info></SubItem></Info>
              </Object>
              <Object><Index>#x6071</Index><Name>Target torque</Name><Type>INT</Type><BitSize>16</BitSize>
                <Info><MinValue>#xF060</MinValue><MaxValue>#x0FA0</MaxValue><DefaultData>18fc</DefaultData></Info>
                <Flags><Access>rw</Access><PdoMapping>R</PdoMapping></Flags>
              </Object>
              <Object><Index>#x6076</Index><Name>Motor rated torque</Name><Type>UDINT</Type><BitSize>32</BitSize>
                <Info><DefaultData>e8030000</DefaultData></Info><Flags><Access>rw</Access></Flags>
              </Object>
              <Object><Index>#x6502</Index><Name>Supported drive modes</Name><Type>UDINT</Type><BitSize>32</BitSize>
                <Info><DefaultData>e5030f00</DefaultData></Info><Flags><Access>ro</Access></Flags>
              </Object>
            </Objects>
          </Dictionary>
        </Profile>
        <Fmmu>Outputs</Fmmu>
        <Sm MinSize="34" DefaultSize="128" StartAddress="#x1000" ControlByte="#x26" Enable="1">MBoxOut</Sm>
        <Sm DefaultSize="6" StartAddress="#x1800" ControlByte="#x64" Enable="1">Outputs</Sm>
        <Sm DefaultSize="6" StartAddress="#x1c00" ControlByte="#x20" Enable="1">Inputs</Sm>
        <RxPdo Fixed="0" Sm="2">
          <Index DependOnSlot="true">#x1600</Index><Name>RPDO 1</Name><Exclude>#x1601</Exclude>
          <Entry><Index>#x6040</Index><SubIndex>0</SubIndex><BitLen>16</BitLen><Name>Controlword</Name><DataType>UINT</DataType></Entry>
          <Entry><Index>#x0</Index><BitLen>8</BitLen></Entry>
          <Entry><Index>#x6071</Index><SubIndex>#x00</SubIndex><BitLen>16</BitLen><Name>Target torque</Name><DataType>INT</DataType></Entry>
        </RxPdo>
        <RxPdo Fixed="1" Mandatory="true"><Index>#x1601</Index><Name>RPDO 2</Name><Exclude>#x1600</Exclude></RxPdo>
        <TxPdo Fixed="0" Sm="3"><Index>#x1A00</Index><Name>TPDO 1</Name>
          <Entry><Index>#x6041</Index><SubIndex>0</SubIndex><BitLen>16</BitLen><Name>Statusword</Name></Entry>
          <Entry><Index>#x6077</Index><SubIndex>0</SubIndex><BitLen>16</BitLen><Name>Torque actual value</Name></Entry>
        </TxPdo>
        <Mailbox DataLinkLayer="true">
          <EoE/>
          <CoE SdoInfo="true" PdoAssign="true" PdoConfig="1" CompleteAccess="false">
            <InitCmd><Transition>PS</Transition><Index>#x6060</Index><SubIndex>0</SubIndex><Data>08</Data><Comment>Op mode</Comment></InitCmd>
            <InitCmd><Transition>PS</Transition><Index>#x60C2</Index><SubIndex>1</SubIndex><Data>02</Data></InitCmd>
          </CoE>
        </Mailbox>
        <Dc>
          <OpMode><Name>Synchron</Name><Desc>SM-Synchron</Desc><AssignActivate>#x0</AssignActivate></OpMode>
          <OpMode><Name>DC</Name><AssignActivate>#x300</AssignActivate><CycleTimeSync0 Factor="1">0</CycleTimeSync0><ShiftTimeSync0 Factor="-3">0</ShiftTimeSync0></OpMode>
        </Dc>
        <Eeprom><ByteSize>2048</ByteSize></Eeprom>
      </Device>
    </Devices>
  </Descriptions>
</EtherCATInfo>
"##;

fn esi_fixture() -> esi::EsiFile {
    let bytes: Vec<u8> = latin1_crlf(ESI);
    esi::parse_bytes(&bytes, "fixture.xml").unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn esi_with_two_devices_picks_by_index() {
    let f = esi_fixture();
    assert_eq!(f.devices.len(), 2);
    let boot = f.device(0, "fixture.xml").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        boot.od.identity.product_name.as_deref(),
        Some("Bootloader"),
        "English name preferred"
    );
    assert!(boot.od.objects.is_empty());
    let d = f.device(1, "fixture.xml").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        d.od.identity.vendor_name.as_deref(),
        Some("Vendör"),
        "Latin-1 declared and decoded"
    );
    assert_eq!(d.od.identity.product_name.as_deref(), Some("Drive Rev:1"));
    assert_eq!(
        (
            d.od.identity.vendor_id,
            d.od.identity.product_code,
            d.od.identity.revision
        ),
        (Some(0x29C), Some(46_338_049), Some(327_700))
    );
    assert_eq!(d.profile_no, Some(402));
    assert!(matches!(
        f.device(2, "fixture.xml"),
        Err(Error::NoSuchDevice {
            requested: 2,
            count: 2,
            ..
        })
    ));
    assert_eq!(
        f.find(46_338_049, 327_700).map(|x| x.type_name.as_str()),
        Some("Drive")
    );
}

#[test]
fn esi_dictionary_types_values_and_extras() {
    let f = esi_fixture();
    let d = &f.devices[1];
    let od = &d.od;
    let def = ValueSel::Default;
    // Array record with its element type defined after it: sub 0 plus elements 1..2.
    let a = od.object(0x1C12).unwrap_or_else(|| panic!("0x1C12"));
    assert_eq!(a.kind, ObjectKind::Array);
    assert_eq!(a.subs.keys().copied().collect::<Vec<_>>(), [0, 1, 2]);
    assert_eq!(
        od.sub(0x1C12, 1)
            .map(|s| (s.name.as_str(), s.data_type, s.access)),
        Some(("Assigned 1", DataType::Unsigned16, Access::Rw))
    );
    // SubIdx gaps (no sub 1, 3, 4) follow the DataType, values the Info order.
    assert_eq!(od.uint(0x1C32, 2, def), Some(1_000_000));
    assert_eq!(d.min_cycle_time_ns(), Some(100_000));
    // An Info that names one member only: matched by name, not by position.
    assert_eq!(
        (od.value(0x60C2, 0, def), od.value(0x60C2, 1, def)),
        (None, None)
    );
    assert_eq!(od.value(0x60C2, 2, def), Some(&Value::Signed(-3)));
    let tt = od.sub(0x6071, 0).unwrap_or_else(|| panic!("0x6071"));
    assert_eq!(
        (
            tt.default.clone(),
            tt.low_limit.clone(),
            tt.high_limit.clone()
        ),
        (
            Some(Value::Signed(-1000)),
            Some(Value::Signed(-4000)),
            Some(Value::Signed(4000))
        )
    );
    assert_eq!(
        (tt.pdo_mapping, tt.bit_size),
        (Some(sead_od::PdoMapping::Rx), Some(16))
    );
    assert_eq!(
        od.supported_modes(def).map(|m| (m.0, m.vendor_bits())),
        Some((0xF03E5, 0xF))
    );
    assert_eq!(torque_scale(od, def).nm_per_unit(), Some(0.001));
    // PDOs: offsets count the padding entry.
    let rx = d.pdo(0x1600).unwrap_or_else(|| panic!("0x1600"));
    let e: Vec<(u16, u32)> = rx.entries.iter().map(|e| (e.index, e.bit_offset)).collect();
    assert_eq!(e, [(0x6040, 0), (0, 16), (0x6071, 24)]);
    assert_eq!(
        (rx.byte_len(), rx.fixed, rx.sm, rx.exclude.clone()),
        (5, false, Some(2), vec![0x1601])
    );
    let r2 = d.pdo(0x1601).unwrap_or_else(|| panic!("0x1601"));
    assert!(r2.fixed && r2.mandatory && r2.entries.is_empty());
    // Sm watchdog bit of the ControlByte.
    let wd: Vec<(&str, Option<bool>)> = d
        .sync_managers
        .iter()
        .map(|s| (s.kind.as_str(), s.watchdog()))
        .collect();
    assert_eq!(
        wd,
        [
            ("MBoxOut", Some(false)),
            ("Outputs", Some(true)),
            ("Inputs", Some(false))
        ]
    );
    let coe = d.mailbox.coe.unwrap_or_else(|| panic!("CoE"));
    assert!(
        coe.sdo_info
            && coe.pdo_assign
            && coe.pdo_config
            && !coe.complete_access
            && d.mailbox.eoe
            && !d.mailbox.foe
    );
    let cmds: Vec<(u16, u8, Option<u64>)> = d
        .init_cmds
        .iter()
        .map(|c| (c.index, c.sub, c.value_le()))
        .collect();
    assert_eq!(cmds, [(0x6060, 0, Some(8)), (0x60C2, 1, Some(2))]);
    assert_eq!(d.init_cmds[0].comment.as_deref(), Some("Op mode"));
    assert!(
        d.init_cmds[1].overridden_by(&[(0x60C2, 1)])
            && !d.init_cmds[1].overridden_by(&[(0x60C2, 2)])
    );
    let plan: Vec<(u16, InitCmdFate)> = d
        .init_cmd_plan(&[(0x6060, 0)])
        .into_iter()
        .map(|(c, f)| (c.index, f))
        .collect();
    assert_eq!(
        plan,
        [
            (0x6060, InitCmdFate::Overridden),
            (0x60C2, InitCmdFate::NotReplayed)
        ]
    );
    let shown = sead_od::dump::render_esi(d);
    assert!(
        shown.contains("0x6060:00 := Some(8) (Op mode): Overridden"),
        "{shown}"
    );
    assert!(shown.contains("@  24 bit  0x6071:00 16 bits"), "{shown}");
    assert!(shown.contains("0.001000000 Nm per unit"), "{shown}");
    let dc: Vec<(&str, u16, Option<i64>)> = d
        .dc_op_modes
        .iter()
        .map(|m| {
            (
                m.name.as_str(),
                m.assign_activate,
                m.shift_time_sync0.and_then(|t| t.factor),
            )
        })
        .collect();
    assert_eq!(dc, [("Synchron", 0, None), ("DC", 0x300, Some(-3))]);
}

#[test]
fn sm_attribute_wins_over_an_empty_1c12_default_with_pdo_assign() {
    let f = esi_fixture();
    let d = &f.devices[1];
    let a = d.default_assignment(PdoDirection::Rx);
    assert_eq!(a.pdos, [0x1600]);
    assert_eq!(a.source, AssignmentSource::SmAttribute);
    assert_eq!(a.disagreeing, Some((AssignmentSource::Dictionary, vec![])));
    // No 0x1C13 in the dictionary: nothing to disagree with.
    assert_eq!(d.default_assignment(PdoDirection::Tx).disagreeing, None);
    // Without PdoAssign the master cannot write 0x1C12: the device's own list wins where it names any.
    let mut fixed = d.clone();
    if let Some(c) = fixed.mailbox.coe.as_mut() {
        c.pdo_assign = false;
    }
    for (k, v) in [(0u8, 1u64), (1, 0x1601)] {
        if let Some(s) = fixed
            .od
            .objects
            .get_mut(&0x1C12)
            .and_then(|o| o.subs.get_mut(&k))
        {
            s.default = Some(Value::Unsigned(v));
        }
    }
    let a = fixed.default_assignment(PdoDirection::Rx);
    assert_eq!(
        (a.pdos, a.source),
        (vec![0x1601], AssignmentSource::Dictionary)
    );
    assert_eq!(
        a.disagreeing,
        Some((AssignmentSource::SmAttribute, vec![0x1600]))
    );
}

fn parse_err(text: &str) -> (Location, String, String) {
    match eds::parse(text, "bad.eds") {
        Err(Error::Parse {
            file,
            at,
            expected,
            found,
        }) => {
            assert_eq!(file, "bad.eds");
            (at, expected, found)
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

fn line_of(at: &Location) -> u32 {
    match at {
        Location::Line { line, .. } | Location::Element { line, .. } => *line,
        Location::Object(_) => 0,
    }
}

#[test]
fn eds_errors_name_the_line_and_what_was_expected() {
    let (at, exp, found) =
        parse_err("[1000]\r\nParameterName=x\r\nthis line has no equals sign\r\n");
    assert_eq!(line_of(&at), 3);
    assert!(exp.contains("key=value"), "{exp}");
    assert_eq!(found, "this line has no equals sign");
    let (at, exp, _) = parse_err("[1000]\nParameterName=x\nDataType=0x7\nAccessType=readwrite\n");
    assert_eq!(line_of(&at), 4);
    assert!(exp.contains("ro, wo, rw"), "{exp}");
    let (at, exp, found) =
        parse_err("[1000]\nParameterName=x\nDataType=0x5\nAccessType=ro\nDefaultValue=0x1FF\n");
    assert_eq!((line_of(&at), found.as_str()), (5, "0x1FF"));
    assert!(exp.contains("unsigned 8-bit"), "{exp}");
    let (at, exp, _) = parse_err("[DeviceInfo]\n[OptionalObjects]\nSupportedObjects=1\n1=0x6502\n");
    assert_eq!(line_of(&at), 4);
    assert!(exp.contains("[6502]"), "{exp}");
    let (at, exp, _) = parse_err("[1000\nParameterName=x\n");
    assert_eq!(line_of(&at), 1);
    assert!(exp.contains(']'), "{exp}");
    let (at, exp, _) = parse_err("\n[1000]\nParameterName=x\nAccessType=ro\n");
    assert_eq!(line_of(&at), 2, "the section's line when a key is missing");
    assert!(exp.contains("DataType"), "{exp}");
    // The same line in a vendor's free-text section or before the first section is noise.
    let od = eds::parse(
        "garbage first\n[Comments]\nfree text\n[1000]\nParameterName=x\nDataType=7\nAccessType=ro\n",
        "ok.eds",
    );
    assert!(od.is_ok_and(|od| od.contains(0x1000)));
    let (at, exp, _) = parse_err("# configuration\nvendor_id: 0xfb\n");
    assert_eq!(line_of(&at), 2);
    assert!(exp.contains("CiA 306"), "{exp}");
    let shown = eds::parse("[1000]\nx\n", "bad.eds")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(shown.starts_with("bad.eds: line 2"), "{shown}");
}

#[test]
fn esi_errors_name_the_element_path_and_line() {
    let bad_number = ESI.replace("<Index>#x6076</Index>", "<Index>#xZZ76</Index>");
    match esi::parse(&bad_number, "bad.xml") {
        Err(Error::Parse {
            at: Location::Element { path, line },
            expected,
            found,
            ..
        }) => {
            assert!(
                path.ends_with("Devices/Device[2]/Profile/Dictionary/Objects/Object[5]/Index"),
                "{path}"
            );
            let want = ESI
                .lines()
                .position(|l| l.contains("#x6076"))
                .map_or(0, |n| n + 1);
            assert_eq!(line as usize, want);
            assert!(expected.contains("number"), "{expected}");
            assert_eq!(found, "#xZZ76");
        }
        other => panic!("expected an element error, got {other:?}"),
    }
    let bad_bool = ESI.replace("PdoConfig=\"1\"", "PdoConfig=\"yes\"");
    let e = esi::parse(&bad_bool, "bad.xml")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        e.contains("Mailbox/CoE") && e.contains("PdoConfig") && e.contains("yes"),
        "{e}"
    );
    let unclosed = ESI.replace("</Vendor>", "");
    assert!(matches!(esi::parse(&unclosed, "bad.xml"), Err(Error::Xml { line, .. }) if line > 3));
    let no_index = ESI.replace(
        "<TxPdo Fixed=\"0\" Sm=\"3\"><Index>#x1A00</Index>",
        "<TxPdo Fixed=\"0\" Sm=\"3\">",
    );
    let e = esi::parse(&no_index, "bad.xml")
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("TxPdo") && e.contains("<Index>"), "{e}");
    assert!(matches!(
        esi::parse("<Other/>", "bad.xml"),
        Err(Error::Parse { .. })
    ));
}

/// What different EDS tools write: hex flags, `Sub` capitalised, decimal codes, upper-case access,
/// `n+$NODEID`, gaps in the sub-indices, unknown keys, a complex type, an array with neither subs nor
/// CompactSubObj, a list count that does not match its entries.
const TOOL_QUIRKS: &str = "\
[FileInfo]\n\
FileName=quirks.eds\n\
[Comments]\n\
Lines=1\n\
Line1=|--- do not panic ---|\n\
[DeviceInfo]\n\
VendorNumber=1\n\
[MandatoryObjects]\n\
SupportedObjects=1\n\
1=0x1000\n\
[ManufacturerObjects]\n\
SupportedObjects=0\n\
1=0x2020\n\
[1000]\n\
ParameterName=Device type\n\
ObjectType=7\n\
DataType=7\n\
AccessType=RO\n\
PDOMapping=0x0\n\
[1400]\n\
ParameterName=RPDO comm\n\
ObjectType=9\n\
[1400sub0]\n\
ParameterName=Count\n\
DataType=5\n\
AccessType=ro\n\
DefaultValue=2\n\
[1400sub1]\n\
ParameterName=COB-ID\n\
DataType=7\n\
AccessType=RW\n\
DefaultValue=1280+$NODEID\n\
[1400Sub3]\n\
ParameterName=Inhibit\n\
DataType=6\n\
AccessType=rw\n\
DefaultValue=0x64\n\
Factor=0.1\n\
Unit=100us\n\
[2020]\n\
ParameterName=Complex\n\
ObjectType=0x7\n\
DataType=0x40\n\
AccessType=rw\n\
DefaultValue=0x0\n\
[3002]\n\
ParameterName=Rate (Hz)\n\
DataType=0x0008\n\
AccessType=ro\n\
DefaultValue=5.2\n\
LowLimit=4.5\n\
[3003]\n\
ParameterName=Array without subs\n\
ObjectType=0x8\n\
DataType=0x0008\n\
AccessType=rw\n\
DefaultValue=\n\
[3004]\n\
CompactSubObj=2\n\
ParameterName=Status\n\
ObjectType=8\n\
DataType=0x0006\n\
AccessType=ro\n\
DefaultValue=3\n\
PDOMapping=1\n\
[3004Name]\n\
NrOfEntries=2\n\
1=Status one\n\
2=Status two\n\
[3040]\n\
ParameterName=Wide\n\
DataType=0x15\n\
AccessType=rw\n\
LowLimit=0xFFFFFFFFFFFFFFF6\n\
HighLimit=0x000000000000000A\n\
[3063]\n\
ParameterName=Domain\n\
ObjectType=0x2\n\
AccessType=rw\n\
";

#[test]
fn eds_tool_quirks_are_read() {
    let od = eds::parse(TOOL_QUIRKS, "quirks.eds").unwrap_or_else(|e| panic!("{e}"));
    let d = ValueSel::Default;
    assert_eq!(
        od.sub(0x1000, 0).map(|s| (s.access, s.pdo_mappable())),
        Some((Access::Ro, false))
    );
    assert_eq!(od.value(0x1400, 1, d), Some(&Value::NodeIdPlus(1280)));
    assert_eq!(
        od.object(0x1400)
            .map(|o| o.subs.keys().copied().collect::<Vec<_>>()),
        Some(vec![0, 1, 3])
    );
    let ps = od
        .canopen_pdos(d, "quirks")
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        ps.is_empty(),
        "a communication object without a mapping object is no PDO"
    );
    assert_eq!(od.value(0x1400, 3, d), Some(&Value::Unsigned(0x64)));
    assert_eq!(
        od.sub(0x2020, 0).map(|s| s.data_type),
        Some(DataType::Other(0x40))
    );
    assert_eq!(od.value(0x2020, 0, d), Some(&Value::Text("0x0".to_owned())));
    assert_eq!(od.value(0x3002, 0, d), Some(&Value::Real(5.2)));
    assert!(
        od.object(0x3003)
            .is_some_and(|o| o.kind == ObjectKind::Array && o.subs.is_empty())
    );
    let st = od.object(0x3004).unwrap_or_else(|| panic!("0x3004"));
    let names: Vec<&str> = st.subs.values().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["Number of entries", "Status one", "Status two"]);
    assert_eq!(
        od.value(0x3004, 2, d),
        Some(&Value::Unsigned(3)),
        "the object's DefaultValue for each entry"
    );
    assert!(
        od.sub(0x3004, 1)
            .is_some_and(|s| s.pdo_mappable() && s.access == Access::Ro)
    );
    let w = od.sub(0x3040, 0).unwrap_or_else(|| panic!("0x3040"));
    assert_eq!(
        (w.low_limit.clone(), w.high_limit.clone()),
        (Some(Value::Signed(-10)), Some(Value::Signed(10)))
    );
    assert_eq!(
        od.sub(0x3063, 0).map(|s| s.data_type),
        Some(DataType::Domain)
    );
}
