//! The ESC's AL control register: the requested state change checked against the sync manager and DC
//! set-up, entered or refused with an AL status code.

// A part of the type above: it shares its state and vocabulary.
use super::*;

impl<A: EscApplication> Esc<A> {
    pub(super) fn al_control(&mut self, value: u16) {
        let bits = (value & 0x0F) as u8;
        let ack = value & 0x10 != 0;
        let requested = AlState::from_bits(bits);
        if self.al_error {
            if ack {
                self.al_error = false;
                self.al_code = AlStatusCode::NO_ERROR;
            } else if !requested.is_some_and(|s| self.al.is_above(s)) {
                // With an error pending only a lower state is accepted without acknowledge.
                self.mirror_al();
                return;
            }
        }
        let Some(req) = requested else {
            self.set_error(AlStatusCode::UNKNOWN_STATE);
            return;
        };
        if let Err(code) = check_transition(self.al, req) {
            self.set_error(code);
            return;
        }
        if req == self.al {
            self.mirror_al();
            return;
        }
        let from = self.al;
        let checked = match (from, req) {
            (AlState::Init, AlState::PreOp) => self.check_mailbox_sms(),
            (AlState::PreOp, AlState::SafeOp) => self.check_pd_sms().and_then(|()| self.check_dc()),
            _ => Ok(()),
        };
        let upward = req.is_above(from);
        let app = self.app.al_state_change(from, req);
        match checked.and(if upward { app } else { Ok(()) }) {
            Err(code) => self.set_error(code),
            Ok(()) => self.enter(req),
        }
    }

    pub(super) fn enter(&mut self, to: AlState) {
        if to == AlState::Op {
            self.wd_last = self.now;
            self.wd_expired = false;
        }
        if to == AlState::Init {
            self.mbx.reset();
            self.mbx_request_pending = false;
            self.mbx_reply_len = None;
        }
        self.al = to;
        self.mirror_al();
    }

    pub(super) fn set_error(&mut self, code: AlStatusCode) {
        self.al_error = true;
        self.al_code = code;
        self.mirror_al();
    }

    pub(super) fn mirror_al(&mut self) {
        let status = u16::from(self.al.bits()) | if self.al_error { 0x10 } else { 0 };
        self.put16(AL_STATUS, status);
        self.put16(AL_STATUS_CODE, self.al_code.0);
    }

    pub(super) fn check_mailbox_sms(&self) -> Result<(), AlStatusCode> {
        let l = self.layout;
        let ok = |sm: Sm, start: u16, write: bool| {
            sm.enabled
                && sm.start == usize::from(start)
                && sm.len == usize::from(l.mbx_size)
                && sm.mailbox()
                && sm.ecat_writes() == write
        };
        if ok(self.sm(0), l.mbx_out_start, true) && ok(self.sm(1), l.mbx_in_start, false) {
            Ok(())
        } else {
            Err(AlStatusCode::INVALID_MAILBOX_CONFIG)
        }
    }

    pub(super) fn check_pd_sms(&self) -> Result<(), AlStatusCode> {
        let pd_ok = |sm: Sm, len: usize, write: bool| {
            len == 0 || (sm.enabled && sm.len == len && !sm.mailbox() && sm.ecat_writes() == write)
        };
        if !pd_ok(self.sm(2), self.app.output_len(), true) {
            return Err(AlStatusCode::INVALID_OUTPUT_CONFIG);
        }
        if !pd_ok(self.sm(3), self.app.input_len(), false) {
            return Err(AlStatusCode::INVALID_INPUT_CONFIG);
        }
        Ok(())
    }

    pub(super) fn check_dc(&self) -> Result<(), AlStatusCode> {
        let act = self.get8(DC_ACTIVATION);
        if act & DC_ACT_SYNC0 != 0 && self.get32(DC_SYNC0_CYCLE) == 0 {
            return Err(AlStatusCode::INVALID_DC_SYNC_CONFIG);
        }
        Ok(())
    }
}
