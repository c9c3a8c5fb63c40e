//! The object indices sead's master, EtherCAT start-up and simulator name: one vocabulary (CiA 301,
//! ETG.1000.6 CoE, CiA 402). What an object means and whether a given device has it is the device's
//! description (`model`); this is only how sead's code spells the index.

// CiA 301 communication profile.
pub const DEVICE_TYPE: u16 = 0x1000;
pub const ERROR_REGISTER: u16 = 0x1001;
pub const DEVICE_NAME: u16 = 0x1008;
pub const SOFTWARE_VERSION: u16 = 0x100A;
/// Consumer heartbeat time, one producer per sub-index: `(node id << 16) | ms`.
pub const CONSUMER_HEARTBEAT: u16 = 0x1016;
pub const PRODUCER_HEARTBEAT: u16 = 0x1017;
/// The identity record: 1 vendor id, 2 product code, 3 revision, 4 serial number.
pub const IDENTITY: u16 = 0x1018;
/// The first RPDO's communication and mapping parameters (the n-th at + n − 1).
pub const RPDO1_COMM: u16 = 0x1400;
pub const RPDO1_MAP: u16 = 0x1600;
/// The first TPDO's communication and mapping parameters (the n-th at + n − 1).
pub const TPDO1_COMM: u16 = 0x1800;
pub const TPDO1_MAP: u16 = 0x1A00;

// ETG.1000.6 CoE: sync manager communication types, PDO assignments and synchronisation.
pub const SM_COMM_TYPE: u16 = 0x1C00;
pub const SM2_PDO_ASSIGN: u16 = 0x1C12;
pub const SM3_PDO_ASSIGN: u16 = 0x1C13;
pub const SM2_SYNC: u16 = 0x1C32;
pub const SM3_SYNC: u16 = 0x1C33;

// CiA 402 drive profile.
pub const ABORT_CONNECTION_OPTION: u16 = 0x6007;
pub const ERROR_CODE: u16 = 0x603F;
pub const CONTROLWORD: u16 = 0x6040;
pub const STATUSWORD: u16 = 0x6041;
pub const QUICK_STOP_OPTION: u16 = 0x605A;
pub const FAULT_REACTION_OPTION: u16 = 0x605E;
pub const MODES_OF_OPERATION: u16 = 0x6060;
pub const MODES_OF_OPERATION_DISPLAY: u16 = 0x6061;
pub const POSITION_ACTUAL: u16 = 0x6064;
/// Per mille of the rated torque 0x6076, as are 0x6072 and 0x6077.
pub const TARGET_TORQUE: u16 = 0x6071;
pub const MAX_TORQUE: u16 = 0x6072;
pub const MAX_CURRENT: u16 = 0x6073;
pub const RATED_CURRENT: u16 = 0x6075;
/// Motor rated torque: mNm in CiA 402; some devices use another unit (`units`).
pub const RATED_TORQUE: u16 = 0x6076;
pub const TORQUE_ACTUAL: u16 = 0x6077;
pub const CURRENT_ACTUAL: u16 = 0x6078;
pub const TORQUE_SLOPE: u16 = 0x6087;
pub const INTERPOLATION_TIME_PERIOD: u16 = 0x60C2;
pub const SUPPORTED_MODES: u16 = 0x6502;
