//! The ESC's clocks: distributed-clock local and system time, receive-time latches, SYNC0 activation and
//! the sync manager watchdog, advanced by `timers` with the time passed in.

// A part of the type above: it shares its state and vocabulary.
use super::*;

impl<A: EscApplication> Esc<A> {
    pub(super) fn timers(&mut self) {
        if let Some(t) = self.sii_busy_until
            && self.now >= t
        {
            self.sii_busy_until = None;
            self.sii_ctl &= !(SII_CTL_BUSY | SII_CTL_READ | SII_CTL_WRITE | SII_CTL_RELOAD);
            self.put16(SII_CONTROL, self.sii_ctl);
        }
        if self.al == AlState::Op
            && !self.wd_expired
            && let Some(limit) = self.sm_watchdog_ns()
            && self.now.saturating_sub(self.wd_last) > limit
        {
            self.wd_expired = true;
            self.stats.watchdog_expiries += 1;
            let s = self.get16(WD_SM_STATUS) & !0x0001;
            self.put16(WD_SM_STATUS, s);
            let c = usize::from(WD_SM_COUNTER);
            self.mem[c] = self.mem[c].saturating_add(1);
            self.app.watchdog_expired(self.now);
            self.drop_out_of_op(AlStatusCode::SM_WATCHDOG);
        }
        let cycle = u64::from(self.get32(DC_SYNC0_CYCLE));
        if let Some(mut t) = self.sync0_next
            && cycle > 0
        {
            let sys = self.system_time(self.now);
            if t <= sys {
                self.stats.sync0_pulses += 1;
                self.app.sync0(self.now);
                t += cycle;
                if t <= sys {
                    let missed = (sys - t) / cycle + 1;
                    self.stats.sync0_missed += missed;
                    t += missed * cycle;
                }
                self.sync0_next = Some(t);
            }
        }
    }

    /// The process-data watchdog time, if SM2 triggers it and it is not switched off.
    pub(super) fn sm_watchdog_ns(&self) -> Option<u64> {
        let sm = self.sm(2);
        let ticks = u64::from(self.get16(WD_SM));
        if !sm.enabled || sm.ctl & SM_CTL_WATCHDOG == 0 || ticks == 0 {
            return None;
        }
        Some((u64::from(self.get16(WD_DIVIDER)) + 2) * 40 * ticks)
    }

    pub(super) fn local_time(&self, now: u64) -> u64 {
        now.wrapping_add(self.local_offset)
    }

    pub(super) fn system_time(&self, now: u64) -> u64 {
        self.local_time(now)
            .wrapping_add(self.get64(DC_SYSTEM_TIME_OFFSET))
    }

    pub(super) fn latch_receive_times(&mut self) {
        let t = self.local_time(self.now);
        for p in 0..4u16 {
            self.put32(DC_TIME_PORT0 + 4 * p, t as u32);
        }
        self.put64(DC_RECEIVE_TIME_EPU, t);
    }

    /// A MainDevice (or the reference clock through ARMW/FRMW) wrote system time: record the difference.
    pub(super) fn system_time_write(&mut self, start: usize, data: &[u8]) {
        let mut v = self.get64(DC_SYSTEM_TIME).to_le_bytes();
        let base = usize::from(DC_SYSTEM_TIME);
        let mut wrote_high = false;
        for (i, b) in v.iter_mut().enumerate() {
            if let Some(&d) = (base + i).checked_sub(start).and_then(|k| data.get(k)) {
                *b = d;
                wrote_high |= i >= 4;
            }
        }
        let received = u64::from_le_bytes(v);
        let own = self
            .system_time(self.now)
            .wrapping_add(u64::from(self.get32(DC_SYSTEM_TIME_DELAY)));
        let diff = if wrote_high {
            own.wrapping_sub(received) as i64
        } else {
            i64::from((own as u32).wrapping_sub(received as u32) as i32)
        };
        let mag = diff.unsigned_abs().min(0x7FFF_FFFF) as u32;
        let reg = mag | if diff < 0 { 0x8000_0000 } else { 0 };
        self.put32(DC_SYSTEM_TIME_DIFF, reg);
    }

    pub(super) fn dc_activation(&mut self) {
        let act = self.get8(DC_ACTIVATION);
        if act & (DC_ACT_CYCLIC | DC_ACT_SYNC0) == DC_ACT_CYCLIC | DC_ACT_SYNC0 {
            self.sync0_next = Some(self.get64(DC_START_TIME));
        } else {
            self.sync0_next = None;
        }
    }
}
