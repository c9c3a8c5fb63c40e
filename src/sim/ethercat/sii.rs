//! The SubDevice Information Interface (SII) EEPROM image (ETG.1000.6 §5.4, ETG.2010): identity, mailbox
//! settings and the categories Strings, General, FMMU and SyncManager. Built once from an [`SiiConfig`];
//! the ESC serves it word-addressed through registers 0x0500–0x050F.

use super::regs::{
    SM_CTL_DIR_READ, SM_CTL_DIR_WRITE, SM_CTL_MODE_BUFFERED, SM_CTL_MODE_MAILBOX, SM_CTL_WATCHDOG,
};

/// Vendor, product, revision and serial as SII words 0x0008–0x000F and object 0x1018 give them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Identity {
    pub vendor_id: u32,
    pub product_code: u32,
    pub revision: u32,
    pub serial: u32,
}

/// Mailbox protocol bits of SII word 0x001C.
pub const MBX_PROTO_COE: u16 = 0x0004;

/// SII category types.
pub const CAT_STRINGS: u16 = 10;
pub const CAT_GENERAL: u16 = 30;
pub const CAT_FMMU: u16 = 40;
pub const CAT_SYNCMANAGER: u16 = 41;
pub const CAT_END: u16 = 0xFFFF;

/// SyncManager usage types of the SyncManager category.
pub const SM_TYPE_MBX_OUT: u8 = 1;
pub const SM_TYPE_MBX_IN: u8 = 2;
pub const SM_TYPE_PD_OUT: u8 = 3;
pub const SM_TYPE_PD_IN: u8 = 4;

/// FMMU usages of the FMMU category.
pub const FMMU_USE_OUTPUTS: u8 = 1;
pub const FMMU_USE_INPUTS: u8 = 2;
pub const FMMU_USE_MBX_STATE: u8 = 3;

/// The SyncManager layout of the emulated SubDevice: SM0/SM1 mailboxes, SM2 outputs, SM3 inputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SmLayout {
    /// SM0: mailbox MainDevice → SubDevice.
    pub mbx_out_start: u16,
    /// SM1: mailbox SubDevice → MainDevice.
    pub mbx_in_start: u16,
    /// Both mailboxes' size in bytes.
    pub mbx_size: u16,
    /// SM2: process data outputs.
    pub pd_out_start: u16,
    /// SM3: process data inputs.
    pub pd_in_start: u16,
}

impl Default for SmLayout {
    fn default() -> Self {
        Self {
            mbx_out_start: 0x1000,
            mbx_in_start: 0x1080,
            mbx_size: 128,
            pd_out_start: 0x1100,
            pd_in_start: 0x1180,
        }
    }
}

/// SyncManager control bytes the SII proposes (and the ESC checks on INIT → PRE-OP / PRE-OP → SAFE-OP).
pub const SM0_CONTROL: u8 = SM_CTL_MODE_MAILBOX | SM_CTL_DIR_WRITE | 0x20;
pub const SM1_CONTROL: u8 = SM_CTL_MODE_MAILBOX | SM_CTL_DIR_READ | 0x20;
pub const SM2_CONTROL: u8 = SM_CTL_MODE_BUFFERED | SM_CTL_DIR_WRITE | SM_CTL_WATCHDOG;
pub const SM3_CONTROL: u8 = SM_CTL_MODE_BUFFERED | SM_CTL_DIR_READ | 0x20;

/// What goes into the image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SiiConfig {
    pub identity: Identity,
    /// Station alias (SII word 4, loaded into register 0x0012).
    pub alias: u16,
    /// Device name (the General category's name string).
    pub name: String,
    /// Order number string.
    pub order: String,
    pub sm: SmLayout,
    /// Image size in bytes (a power of two, at least 256).
    pub size_bytes: usize,
}

/// CRC-8 (polynomial 0x07, initial 0xFF) over SII words 0–6, stored in word 7 (ETG.2010 §2.3).
pub fn crc8(data: &[u8]) -> u8 {
    let mut crc: u8 = 0xFF;
    for &b in data {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x07
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// Errors building an image.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SiiError {
    #[error("SII image of {need} bytes does not fit in {size} bytes")]
    TooBig { need: usize, size: usize },
    #[error("SII size {0} is not a power of two between 256 and 65536 bytes")]
    BadSize(usize),
    #[error("SII string '{0}' is longer than 255 bytes")]
    StringTooLong(String),
}

/// Build the image. Unused words read 0xFFFF like a blank EEPROM.
pub fn build(cfg: &SiiConfig) -> Result<Box<[u8]>, SiiError> {
    let size = cfg.size_bytes;
    if !(256..=65536).contains(&size) || !size.is_power_of_two() {
        return Err(SiiError::BadSize(size));
    }
    let mut img = vec![0u8; 0x80];
    let put16 = |img: &mut Vec<u8>, word: usize, v: u16| {
        img[word * 2..word * 2 + 2].copy_from_slice(&v.to_le_bytes())
    };
    let put32 = |img: &mut Vec<u8>, word: usize, v: u32| {
        img[word * 2..word * 2 + 4].copy_from_slice(&v.to_le_bytes())
    };
    // Words 0-3: PDI control/configuration (SPI-less "no PDI" defaults), word 4 alias.
    put16(&mut img, 0, 0x0080);
    put16(&mut img, 4, cfg.alias);
    let crc = crc8(&img[0..14]);
    put16(&mut img, 7, u16::from(crc));
    let id = cfg.identity;
    put32(&mut img, 0x08, id.vendor_id);
    put32(&mut img, 0x0A, id.product_code);
    put32(&mut img, 0x0C, id.revision);
    put32(&mut img, 0x0E, id.serial);
    // Standard mailbox: receive (MainDevice → SubDevice, SM0) then send (SM1).
    put16(&mut img, 0x18, cfg.sm.mbx_out_start);
    put16(&mut img, 0x19, cfg.sm.mbx_size);
    put16(&mut img, 0x1A, cfg.sm.mbx_in_start);
    put16(&mut img, 0x1B, cfg.sm.mbx_size);
    put16(&mut img, 0x1C, MBX_PROTO_COE);
    // Size in kbit - 1, version 1.
    put16(
        &mut img,
        0x3E,
        u16::try_from(size * 8 / 1024 - 1).unwrap_or(u16::MAX),
    );
    put16(&mut img, 0x3F, 1);

    // Strings: 1 = name, 2 = order number, 3 = group.
    let strings = [cfg.name.as_str(), cfg.order.as_str(), "SEA"];
    let mut cat = vec![strings.len() as u8];
    for s in strings {
        let len = u8::try_from(s.len()).map_err(|_| SiiError::StringTooLong(s.to_string()))?;
        cat.push(len);
        cat.extend_from_slice(s.as_bytes());
    }
    push_category(&mut img, CAT_STRINGS, &cat);

    // General (ETG.2010 Table 7), 32 bytes.
    let mut general = [0u8; 32];
    general[0] = 3; // group string
    general[1] = 0; // image
    general[2] = 2; // order
    general[3] = 1; // name
    general[5] = 0x01 | 0x04; // CoE: SDO, PDO assign
    general[11] = 0; // flags
    general[16..18].copy_from_slice(&0x0011u16.to_le_bytes()); // physical ports: port 0 and 1 MII
    push_category(&mut img, CAT_GENERAL, &general);

    // FMMU usage: 0 outputs, 1 inputs, 2 mailbox state; padded to a word.
    push_category(
        &mut img,
        CAT_FMMU,
        &[FMMU_USE_OUTPUTS, FMMU_USE_INPUTS, FMMU_USE_MBX_STATE, 0xFF],
    );

    // SyncManagers: start, length, control, status, enable, type.
    let mut sms = Vec::with_capacity(32);
    let sm = cfg.sm;
    for (start, len, ctl, ty) in [
        (sm.mbx_out_start, sm.mbx_size, SM0_CONTROL, SM_TYPE_MBX_OUT),
        (sm.mbx_in_start, sm.mbx_size, SM1_CONTROL, SM_TYPE_MBX_IN),
        (sm.pd_out_start, 0, SM2_CONTROL, SM_TYPE_PD_OUT),
        (sm.pd_in_start, 0, SM3_CONTROL, SM_TYPE_PD_IN),
    ] {
        sms.extend_from_slice(&start.to_le_bytes());
        sms.extend_from_slice(&len.to_le_bytes());
        sms.extend_from_slice(&[ctl, 0, 0x01, ty]);
    }
    push_category(&mut img, CAT_SYNCMANAGER, &sms);
    img.extend_from_slice(&CAT_END.to_le_bytes());
    img.extend_from_slice(&0u16.to_le_bytes());

    if img.len() > size {
        return Err(SiiError::TooBig {
            need: img.len(),
            size,
        });
    }
    img.resize(size, 0xFF);
    Ok(img.into_boxed_slice())
}

fn push_category(img: &mut Vec<u8>, ty: u16, data: &[u8]) {
    let words = data.len().div_ceil(2);
    img.extend_from_slice(&ty.to_le_bytes());
    img.extend_from_slice(&(words as u16).to_le_bytes());
    img.extend_from_slice(data);
    if data.len() % 2 == 1 {
        img.push(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> SiiConfig {
        SiiConfig {
            identity: Identity {
                vendor_id: 1,
                product_code: 2,
                revision: 3,
                serial: 4,
            },
            alias: 7,
            name: "X".into(),
            order: "Y".into(),
            sm: SmLayout::default(),
            size_bytes: 512,
        }
    }

    #[test]
    fn layout() {
        let img = build(&cfg()).unwrap();
        assert_eq!(img.len(), 512);
        assert_eq!(u16::from_le_bytes([img[8], img[9]]), 7);
        assert_eq!(u32::from_le_bytes(img[0x10..0x14].try_into().unwrap()), 1);
        assert_eq!(u16::from_le_bytes([img[0x38], img[0x39]]), MBX_PROTO_COE);
        assert_eq!(u16::from_le_bytes([img[0x80], img[0x81]]), CAT_STRINGS);
        assert_eq!(u16::from_le_bytes([img[0x7C], img[0x7D]]), 3); // 4 kbit - 1
        assert_eq!(crc8(&[0u8; 0]), 0xFF);
        // Word 7 holds the CRC-8 of words 0-6.
        assert_eq!(
            u16::from_le_bytes([img[14], img[15]]),
            u16::from(crc8(&img[0..14]))
        );
    }

    #[test]
    fn rejects_bad_size() {
        let mut c = cfg();
        c.size_bytes = 300;
        assert_eq!(build(&c), Err(SiiError::BadSize(300)));
        c.size_bytes = 256;
        c.name = "n".repeat(200);
        assert!(matches!(build(&c), Err(SiiError::TooBig { .. })));
    }
}
