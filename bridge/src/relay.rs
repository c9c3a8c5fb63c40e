//! Not real-time. The one way a face commands sead: requests on one persistent connection of the control
//! socket, so sead's permissions, validation and command lease apply to them as to any client. Kept apart
//! from the status connection: a holder's requests renew its lease, and polling must not.

use std::path::PathBuf;
use std::sync::Mutex;

use crate::sead_client::{ClientError, Outgoing, SeadClient};
use crate::wire::Reply;

pub struct Relay {
    socket: PathBuf,
    conn: Mutex<Option<SeadClient>>,
}

impl Relay {
    pub fn new(socket: PathBuf) -> Self {
        Self {
            socket,
            conn: Mutex::new(None),
        }
    }

    /// Send one request and return sead's reply. The connection is opened on first use and again after
    /// sead closed it (a restart, or its idle timeout).
    pub fn request(&self, req: &impl Outgoing) -> Result<Reply, ClientError> {
        let mut guard = self.conn.lock().unwrap_or_else(|p| p.into_inner());
        if guard.as_ref().is_some_and(|c| !c.is_open()) {
            *guard = None;
        }
        let client = match guard.as_mut() {
            Some(c) => c,
            None => guard.insert(SeadClient::connect(&self.socket)?),
        };
        let result = client.request(req);
        if result.is_err() {
            *guard = None;
        }
        result
    }
}
