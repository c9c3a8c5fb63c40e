//! The ESC's SII EEPROM interface (0x0502..0x050F): read commands served from the image, one word at a time.

// A part of the type above: it shares its state and vocabulary.
use super::*;

impl<A: EscApplication> Esc<A> {
    pub(super) fn sii_word(&self, word: usize) -> u16 {
        let b = |i: usize| self.sii.get(i).copied().unwrap_or(0xFF);
        u16::from_le_bytes([b(word * 2), b(word * 2 + 1)])
    }

    pub(super) fn sii_command(&mut self, written: u16) {
        const CMDS: u16 = SII_CTL_READ | SII_CTL_WRITE | SII_CTL_RELOAD;
        if self.sii_busy_until.is_some() {
            self.put16(SII_CONTROL, self.sii_ctl);
            return;
        }
        let command = written & CMDS;
        let mut ctl = (self.sii_ctl & !(CMDS | SII_CTL_BUSY | SII_CTL_WRITE_ENABLE))
            | (written & SII_CTL_WRITE_ENABLE);
        let pdi_owns = self.get8(SII_CONFIG) & 0x01 != 0;
        if command == 0 {
            ctl &= !(SII_CTL_CMD_ERROR | SII_CTL_WRITE_ERROR);
        } else if command.count_ones() > 1 || pdi_owns {
            ctl |= SII_CTL_CMD_ERROR;
        } else {
            ctl &= !(SII_CTL_CMD_ERROR | SII_CTL_WRITE_ERROR);
            let word = self.get32(SII_ADDRESS) as usize;
            match command {
                SII_CTL_READ => {
                    let n = if ctl & SII_CTL_READ_8 != 0 { 8 } else { 4 };
                    for i in 0..n {
                        let v = self.sii.get(word * 2 + i).copied().unwrap_or(0xFF);
                        self.mem[usize::from(SII_DATA) + i] = v;
                    }
                }
                SII_CTL_WRITE => {
                    if written & SII_CTL_WRITE_ENABLE == 0 || word * 2 + 2 > self.sii.len() {
                        ctl |= SII_CTL_CMD_ERROR;
                    } else {
                        let d = [self.get8(SII_DATA), self.get8(SII_DATA + 1)];
                        self.sii[word * 2..word * 2 + 2].copy_from_slice(&d);
                    }
                }
                _ => {
                    let alias = self.sii_word(4);
                    self.put16(STATION_ALIAS, alias);
                }
            }
            if self.sii_busy_ns > 0 && ctl & SII_CTL_CMD_ERROR == 0 {
                ctl |= SII_CTL_BUSY | command;
                self.sii_busy_until = Some(self.now.saturating_add(self.sii_busy_ns));
            }
        }
        self.sii_ctl = ctl;
        self.put16(SII_CONTROL, ctl);
    }
}
