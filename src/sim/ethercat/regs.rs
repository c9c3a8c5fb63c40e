//! ESC register addresses (ETG.1000.4 §6, the ET1100 register map) and the bits the emulation uses.

/// Type (u8).
pub const TYPE: u16 = 0x0000;
/// Revision (u8).
pub const REVISION: u16 = 0x0001;
/// Build (u16).
pub const BUILD: u16 = 0x0002;
/// Number of FMMUs supported (u8).
pub const FMMU_COUNT: u16 = 0x0004;
/// Number of SyncManagers supported (u8).
pub const SM_COUNT: u16 = 0x0005;
/// Process memory size in KiB (u8).
pub const RAM_SIZE: u16 = 0x0006;
/// Port descriptor (u8).
pub const PORT_DESC: u16 = 0x0007;
/// ESC features supported (u16).
pub const FEATURES: u16 = 0x0008;
/// Configured station address (u16).
pub const STATION_ADDRESS: u16 = 0x0010;
/// Configured station alias (u16, loaded from SII word 4).
pub const STATION_ALIAS: u16 = 0x0012;
/// DL control (u32).
pub const DL_CONTROL: u16 = 0x0100;
/// DL status (u16).
pub const DL_STATUS: u16 = 0x0110;
/// `DL_STATUS` bits of port 1: link, loop closed, communication.
pub const DL_LINK_PORT1: u16 = 0x0020;
pub const DL_LOOP_PORT1: u16 = 0x0400;
pub const DL_SIGNAL_PORT1: u16 = 0x0800;
/// AL control (u16).
pub const AL_CONTROL: u16 = 0x0120;
/// AL status (u16).
pub const AL_STATUS: u16 = 0x0130;
/// AL status code (u16).
pub const AL_STATUS_CODE: u16 = 0x0134;
/// Watchdog divider (u16): one watchdog tick is (divider + 2) × 40 ns.
pub const WD_DIVIDER: u16 = 0x0400;
/// PDI watchdog time (u16, ticks).
pub const WD_PDI: u16 = 0x0410;
/// Process-data (SyncManager) watchdog time (u16, ticks; 0 = off).
pub const WD_SM: u16 = 0x0420;
/// Process-data watchdog status (u16, bit 0: 1 = not expired).
pub const WD_SM_STATUS: u16 = 0x0440;
/// Process-data watchdog expiry counter (u8).
pub const WD_SM_COUNTER: u16 = 0x0442;
/// SII EEPROM configuration: bit 0 = assigned to PDI, bit 1 = force ECAT access (u8).
pub const SII_CONFIG: u16 = 0x0500;
/// SII PDI access state (u8).
pub const SII_PDI_ACCESS: u16 = 0x0501;
/// SII control/status (u16).
pub const SII_CONTROL: u16 = 0x0502;
/// SII word address (u32).
pub const SII_ADDRESS: u16 = 0x0504;
/// SII data (4 or 8 bytes).
pub const SII_DATA: u16 = 0x0508;
/// FMMU 0; FMMU n at `FMMU_BASE + 16 n`.
pub const FMMU_BASE: u16 = 0x0600;
/// Size of one FMMU register block.
pub const FMMU_LEN: u16 = 16;
/// SyncManager 0; SM n at `SM_BASE + 8 n`.
pub const SM_BASE: u16 = 0x0800;
/// Size of one SyncManager register block.
pub const SM_LEN: u16 = 8;
/// DC receive time port 0 (u32); a write here latches the receive times of all ports.
pub const DC_TIME_PORT0: u16 = 0x0900;
/// DC system time (u64): read = local copy of the system time; write = compare (drift control).
pub const DC_SYSTEM_TIME: u16 = 0x0910;
/// DC receive time of the ECAT processing unit (u64, local time at the latch).
pub const DC_RECEIVE_TIME_EPU: u16 = 0x0918;
/// DC system time offset (u64): system time = local time + offset.
pub const DC_SYSTEM_TIME_OFFSET: u16 = 0x0920;
/// DC system time (propagation) delay (u32).
pub const DC_SYSTEM_TIME_DELAY: u16 = 0x0928;
/// DC system time difference (u32: bits 0-30 magnitude, bit 31 = local copy smaller than received).
pub const DC_SYSTEM_TIME_DIFF: u16 = 0x092C;
/// DC cyclic unit control (u8).
pub const DC_CYCLIC_CONTROL: u16 = 0x0980;
/// DC activation (u8): bit 0 cyclic operation, bit 1 SYNC0, bit 2 SYNC1.
pub const DC_ACTIVATION: u16 = 0x0981;
/// SYNC0 status (u8).
pub const DC_SYNC0_STATUS: u16 = 0x098E;
/// DC start time of cyclic operation (u64, system time).
pub const DC_START_TIME: u16 = 0x0990;
/// SYNC0 cycle time (u32, ns).
pub const DC_SYNC0_CYCLE: u16 = 0x09A0;
/// SYNC1 cycle time (u32, ns).
pub const DC_SYNC1_CYCLE: u16 = 0x09A4;
/// Start of the process memory.
pub const PROCESS_RAM: u16 = 0x1000;

/// `DC_ACTIVATION` bits.
pub const DC_ACT_CYCLIC: u8 = 0x01;
pub const DC_ACT_SYNC0: u8 = 0x02;

/// SII control bits (0x0502).
pub const SII_CTL_WRITE_ENABLE: u16 = 0x0001;
pub const SII_CTL_READ_8: u16 = 0x0040;
pub const SII_CTL_ADDR_16: u16 = 0x0080;
pub const SII_CTL_READ: u16 = 0x0100;
pub const SII_CTL_WRITE: u16 = 0x0200;
pub const SII_CTL_RELOAD: u16 = 0x0400;
pub const SII_CTL_CMD_ERROR: u16 = 0x2000;
pub const SII_CTL_WRITE_ERROR: u16 = 0x4000;
pub const SII_CTL_BUSY: u16 = 0x8000;

/// SyncManager control byte (+4): operation mode (bits 0-1), direction (bits 2-3), watchdog (bit 6).
pub const SM_CTL_MODE_MASK: u8 = 0x03;
pub const SM_CTL_MODE_BUFFERED: u8 = 0x00;
pub const SM_CTL_MODE_MAILBOX: u8 = 0x02;
pub const SM_CTL_DIR_MASK: u8 = 0x0C;
pub const SM_CTL_DIR_READ: u8 = 0x00;
pub const SM_CTL_DIR_WRITE: u8 = 0x04;
pub const SM_CTL_WATCHDOG: u8 = 0x40;
/// SyncManager status byte (+5).
pub const SM_STS_IRQ_WRITE: u8 = 0x01;
pub const SM_STS_IRQ_READ: u8 = 0x02;
pub const SM_STS_MBX_FULL: u8 = 0x08;
/// SyncManager activate byte (+6).
pub const SM_ACT_ENABLE: u8 = 0x01;

/// FMMU type byte (+11).
pub const FMMU_TYPE_READ: u8 = 0x01;
pub const FMMU_TYPE_WRITE: u8 = 0x02;
