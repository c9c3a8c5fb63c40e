//! The node's SDO server and RPDO1: expedited and segmented transfers against its object dictionary (an
//! object it lacks aborts 0x06020000), and what a write changes in the drive.

// A part of the node: it shares the node's state and vocabulary.
use super::*;

pub(super) fn visible_string(addr: ObjAddr) -> Option<Result<&'static [u8], OdError>> {
    let text = match addr.index {
        0x1008 => DEVICE_NAME,
        0x100A => SOFTWARE_VERSION,
        _ => return None,
    };
    Some(if addr.sub == 0 {
        Ok(text)
    } else {
        Err(OdError::NoSubIndex)
    })
}

/// A segmented upload in progress.
#[derive(Clone, Copy, Debug)]
pub(super) struct UploadTransfer {
    addr: ObjAddr,
    data: &'static [u8],
    sent: usize,
    toggle: bool,
}

impl SimNode {
    pub(super) fn on_rpdo(&mut self, frame: &CanFrame) {
        if !self.od.pdo_enabled(index::RPDO1_COMM, index::RPDO1_MAP) {
            return;
        }
        // CiA 301: a shorter PDO is not processed; of a longer one the mapped bytes are used.
        let d = frame.data();
        let code = match d.len() {
            RPDO1_LEN => None,
            n if n < RPDO1_LEN => Some(EMCY_PDO_LENGTH),
            _ => Some(EMCY_PDO_LENGTH_EXCEEDED),
        };
        if let Some(code) = code {
            // Communication error, and the generic bit CiA 301 sets with any error.
            let register = self.od.get(index::ERROR_REGISTER, 0) as u8 | 0x11;
            self.emcy(code, register);
        }
        let Some(mapped) = d.get(..RPDO1_LEN) else {
            return;
        };
        let Ok(r) = Rpdo1::decode(&CanFrame::std_from_parts(frame.id(), mapped)) else {
            return;
        };
        // CiA 301: a synchronous RPDO (transmission type 0..=240) is actuated at the next SYNC, not on
        // receipt; the latest one received before it counts. Event-driven types (254, 255) act at once.
        if self.outputs_on_sync || self.od.get(index::RPDO1_COMM, 2) <= u32::from(SYNC_TYPE_MAX) {
            self.pending_rpdo = Some(r);
        } else {
            self.actuate(r);
        }
    }

    /// RPDO1's objects written, with their side effects.
    pub(super) fn actuate(&mut self, r: Rpdo1) {
        self.od
            .set(index::TARGET_TORQUE, 0, u32::from(r.target_torque as u16));
        self.od.set(index::CONTROLWORD, 0, u32::from(r.controlword));
        self.after_write(index::CONTROLWORD);
    }

    /// Side effects of a value the master wrote.
    pub(super) fn after_write(&mut self, index: u16) {
        match index {
            index::CONTROLWORD => {
                let word = self.od.get(index::CONTROLWORD, 0) as u16;
                if self.drive.controlword(word) {
                    // Fault reset: the error is gone; say so with an EMCY "error reset".
                    self.master_fault = false;
                    self.od.set(index::ERROR_CODE, 0, 0);
                    self.od.set(index::ERROR_REGISTER, 0, 0);
                    self.emcy(0, 0);
                }
                self.refresh_status();
            }
            index::MODES_OF_OPERATION => {
                let mode = self.od.get(index::MODES_OF_OPERATION, 0);
                self.od.set(index::MODES_OF_OPERATION_DISPLAY, 0, mode);
            }
            index::PRODUCER_HEARTBEAT => self.next_heartbeat_ns = None,
            index::CONSUMER_HEARTBEAT => {
                let (producer, time_ms) = consumer_entry(self.od.get(index::CONSUMER_HEARTBEAT, 1));
                self.consumer.configure(producer, time_ms);
                self.update_fault_present();
            }
            _ => {}
        }
    }

    pub(super) fn on_sdo(&mut self, frame: &CanFrame) {
        self.stats.sdo_requests += 1;
        let request = SdoRequest::from_bytes(frame.data());
        // Any request but the next segment ends a segmented upload.
        let transfer = self.upload.take();
        let response = match request {
            Ok(SdoRequest::InitiateUpload { addr }) => {
                self.last_sdo_addr = addr;
                self.upload(addr)
            }
            Ok(SdoRequest::InitiateDownload { addr, init }) => {
                self.last_sdo_addr = addr;
                self.download(addr, init)
            }
            Ok(SdoRequest::UploadSegment { toggle }) => match transfer {
                Some(t) if t.toggle == toggle => self.upload_segment(t),
                Some(t) => SdoResponse::Abort {
                    addr: t.addr,
                    abort: SdoAbort::ToggleNotAlternated,
                },
                None => SdoResponse::Abort {
                    addr: self.last_sdo_addr,
                    abort: SdoAbort::BadCommandSpecifier,
                },
            },
            // No object here takes more than 4 bytes, so no segmented download is ever open.
            Ok(SdoRequest::DownloadSegment { .. }) => SdoResponse::Abort {
                addr: self.last_sdo_addr,
                abort: SdoAbort::BadCommandSpecifier,
            },
            Ok(SdoRequest::Abort { .. }) => return,
            Err(_) => {
                let d = frame.data();
                let addr = if d.len() >= 4 {
                    ObjAddr::new(u16::from_le_bytes([d[1], d[2]]), d[3])
                } else {
                    self.last_sdo_addr
                };
                SdoResponse::Abort {
                    addr,
                    abort: SdoAbort::BadCommandSpecifier,
                }
            }
        };
        self.push_frame(response.to_frame(self.node));
    }

    pub(super) fn upload(&mut self, addr: ObjAddr) -> SdoResponse {
        let abort = |e: OdError| SdoResponse::Abort {
            addr,
            abort: e.into(),
        };
        match visible_string(addr) {
            Some(Ok(data)) => {
                self.upload = Some(UploadTransfer {
                    addr,
                    data,
                    sent: 0,
                    toggle: false,
                });
                return SdoResponse::InitiateUpload {
                    addr,
                    init: Initiate::Segmented {
                        size: Some(data.len() as u32),
                    },
                };
            }
            Some(Err(e)) => return abort(e),
            None => {}
        }
        match self.od.read(addr.index, addr.sub) {
            Ok((value, size)) => {
                let bytes = value.to_le_bytes();
                match Expedited::new(&bytes[..usize::from(size)]) {
                    Some(e) => SdoResponse::InitiateUpload {
                        addr,
                        init: Initiate::Expedited(e),
                    },
                    None => SdoResponse::Abort {
                        addr,
                        abort: SdoAbort::General,
                    },
                }
            }
            Err(e) => abort(e),
        }
    }

    pub(super) fn upload_segment(&mut self, mut t: UploadTransfer) -> SdoResponse {
        let end = (t.sent + 7).min(t.data.len());
        let Some(seg) = Segment::new(&t.data[t.sent..end]) else {
            return SdoResponse::Abort {
                addr: t.addr,
                abort: SdoAbort::General,
            };
        };
        let toggle = t.toggle;
        let last = end == t.data.len();
        t.sent = end;
        t.toggle = !toggle;
        if !last {
            self.upload = Some(t);
        }
        SdoResponse::UploadSegment { toggle, seg, last }
    }

    pub(super) fn download(&mut self, addr: ObjAddr, init: Initiate) -> SdoResponse {
        if let Some(r) = visible_string(addr) {
            let abort = r.err().unwrap_or(OdError::ReadOnly).into();
            return SdoResponse::Abort { addr, abort };
        }
        let pre_op = self.nmt == NmtState::PreOperational;
        let result = match init {
            Initiate::Expedited(e) => {
                // Without a size indicated, the object's own size says how many of the 4 bytes count.
                let data = match self.od.read(addr.index, addr.sub) {
                    Ok((_, size)) if !e.size_indicated() => {
                        e.data().get(..usize::from(size)).unwrap_or(e.data())
                    }
                    _ => e.data(),
                };
                self.od.write(addr.index, addr.sub, data, pre_op)
            }
            // A segmented download is longer than any object here: the write of 5 bytes fails on
            // existence, access or length, in the order CiA 301 checks them, and changes nothing.
            Initiate::Segmented { .. } => self.od.write(addr.index, addr.sub, &[0; 5], pre_op),
        };
        match result {
            Ok(()) => {
                self.after_write(addr.index);
                SdoResponse::InitiateDownload { addr }
            }
            Err(e) => SdoResponse::Abort {
                addr,
                abort: e.into(),
            },
        }
    }
}
