//! 1 kHz path. The command lease: at most one client owns setpoints, mode and gains at a time, for as long
//! as it keeps talking. Pure state on the loop's clock (time passed in as ns of loop time); the service side
//! only forwards who asked and renewals. Transport-neutral: every front end (the socket today, bridges
//! later) reaches the loop through the same command path and so through this lease.

/// Who sent a command, as the front end numbers its clients. 0 is the daemon itself (SIGHUP reload),
/// which the lease never refuses.
pub type ClientId = u64;

/// The daemon itself (a signal, not a client).
pub const LOCAL: ClientId = 0;

/// Shortest and longest lease a client may ask for (ms).
pub const MIN_LEASE_MS: u32 = 10;
pub const MAX_LEASE_MS: u32 = 600_000;

/// What the axis does when a lease runs out or its holder goes away.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Fallback {
    /// Keep the drive enabled and follow zero interaction force.
    ZeroForce,
    /// Zero force and disable the drive.
    Disable,
}

impl Fallback {
    pub fn name(self) -> &'static str {
        match self {
            Fallback::ZeroForce => "zero-force",
            Fallback::Disable => "disable",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "zero-force" => Some(Fallback::ZeroForce),
            "disable" => Some(Fallback::Disable),
            _ => None,
        }
    }
}

/// Why a lease ended without being released.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Expiry {
    /// The holder sent nothing for the lease's duration.
    Timeout,
    /// The holder's connection closed.
    Disconnected,
}

impl Expiry {
    pub fn name(self) -> &'static str {
        match self {
            Expiry::Timeout => "timeout",
            Expiry::Disconnected => "disconnected",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LeaseParams {
    /// Lease taken implicitly by the first client that sends an owned command, and the duration of a
    /// `lease` request without `ms`; 0 = no implicit lease.
    pub default_ms: u32,
    pub fallback: Fallback,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum LeaseState {
    /// Nobody holds the lease: any client may command.
    Free,
    Held {
        holder: ClientId,
        pid: u32,
        ms: u32,
        deadline_ns: u64,
    },
    /// The lease ran out or its holder left; the axis is in its fallback until a client takes a new lease
    /// (or releases, `lease` with `ms = 0`).
    Expired {
        holder: ClientId,
        pid: u32,
        why: Expiry,
    },
}

/// Why the lease refused a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LeaseRefusal {
    #[error(
        "refused: the command lease is held by client {holder} (pid {pid}), expires in {expires_in_ms} ms unless renewed"
    )]
    HeldByOther {
        holder: ClientId,
        pid: u32,
        expires_in_ms: u64,
    },
    #[error(
        "refused: the command lease of client {holder} (pid {pid}) expired ({}) and the axis went to {}; take a new lease (lease) or release it (lease ms=0) first",
        why.name(),
        fallback.name()
    )]
    Expired {
        holder: ClientId,
        pid: u32,
        why: Expiry,
        fallback: Fallback,
    },
    #[error("lease ms = {0}: must be 0 (release) or {MIN_LEASE_MS} to {MAX_LEASE_MS}")]
    BadDuration(u32),
    #[error("a lease request needs ms (no [socket] lease_ms default is configured)")]
    NoDefault,
    #[error("refused: you do not hold the command lease")]
    NotHolder,
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Lease {
    params: LeaseParams,
    state: LeaseState,
}

const MS: u64 = 1_000_000;

impl Lease {
    pub fn new(params: LeaseParams) -> Self {
        Self {
            params,
            state: LeaseState::Free,
        }
    }

    pub fn state(&self) -> LeaseState {
        self.state
    }

    pub fn fallback(&self) -> Fallback {
        self.params.fallback
    }

    fn refusal(&self, now_ns: u64) -> LeaseRefusal {
        match self.state {
            LeaseState::Held {
                holder,
                pid,
                deadline_ns,
                ..
            } => LeaseRefusal::HeldByOther {
                holder,
                pid,
                expires_in_ms: deadline_ns.saturating_sub(now_ns) / MS,
            },
            LeaseState::Expired { holder, pid, why } => LeaseRefusal::Expired {
                holder,
                pid,
                why,
                fallback: self.params.fallback,
            },
            LeaseState::Free => LeaseRefusal::NotHolder,
        }
    }

    /// `lease`: take, extend or (ms = 0) release the lease. A free or expired lease may be taken by anyone;
    /// a held one only extended or released by its holder.
    pub fn request(
        &mut self,
        client: ClientId,
        pid: u32,
        ms: Option<u32>,
        now_ns: u64,
    ) -> Result<(), LeaseRefusal> {
        let ms = match ms {
            Some(ms) => ms,
            None if self.params.default_ms > 0 => self.params.default_ms,
            None => return Err(LeaseRefusal::NoDefault),
        };
        if ms != 0 && !(MIN_LEASE_MS..=MAX_LEASE_MS).contains(&ms) {
            return Err(LeaseRefusal::BadDuration(ms));
        }
        match self.state {
            LeaseState::Held { holder, .. } if holder != client => Err(self.refusal(now_ns)),
            _ if ms == 0 => {
                self.state = LeaseState::Free;
                Ok(())
            }
            _ => {
                self.state = LeaseState::Held {
                    holder: client,
                    pid,
                    ms,
                    deadline_ns: now_ns + u64::from(ms) * MS,
                };
                Ok(())
            }
        }
    }

    /// May `client` send an owned command (setpoint, sine, mode, gains)? A free lease is taken implicitly
    /// when a default duration is configured; the holder's command renews it.
    pub fn authorize(
        &mut self,
        client: ClientId,
        pid: u32,
        now_ns: u64,
    ) -> Result<(), LeaseRefusal> {
        if client == LOCAL {
            return Ok(());
        }
        match self.state {
            LeaseState::Free if self.params.default_ms > 0 => {
                self.request(client, pid, None, now_ns)
            }
            LeaseState::Free => Ok(()),
            LeaseState::Held { holder, .. } if holder == client => {
                self.renew(client, now_ns);
                Ok(())
            }
            _ => Err(self.refusal(now_ns)),
        }
    }

    /// Any request of the holder renews the lease; others' renewals are ignored.
    pub fn renew(&mut self, client: ClientId, now_ns: u64) {
        if let LeaseState::Held {
            holder,
            ms,
            ref mut deadline_ns,
            ..
        } = self.state
            && holder == client
            && client != LOCAL
        {
            *deadline_ns = now_ns + u64::from(ms) * MS;
        }
    }

    /// `client`'s connection closed: when it held the lease, the fallback applies now.
    pub fn gone(&mut self, client: ClientId) -> Option<Fallback> {
        match self.state {
            LeaseState::Held { holder, pid, .. } if holder == client && client != LOCAL => {
                self.state = LeaseState::Expired {
                    holder,
                    pid,
                    why: Expiry::Disconnected,
                };
                Some(self.params.fallback)
            }
            _ => None,
        }
    }

    /// Once per cycle: a held lease past its deadline expires; the fallback applies now.
    pub fn tick(&mut self, now_ns: u64) -> Option<Fallback> {
        match self.state {
            LeaseState::Held {
                holder,
                pid,
                deadline_ns,
                ..
            } if now_ns >= deadline_ns => {
                self.state = LeaseState::Expired {
                    holder,
                    pid,
                    why: Expiry::Timeout,
                };
                Some(self.params.fallback)
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: LeaseParams = LeaseParams {
        default_ms: 0,
        fallback: Fallback::ZeroForce,
    };

    #[test]
    fn a_held_lease_refuses_others_and_expires_without_renewal() {
        let mut l = Lease::new(P);
        assert_eq!(l.authorize(7, 70, 0), Ok(()), "free: anyone commands");
        l.request(1, 10, Some(200), 0).expect("take");
        assert!(matches!(
            l.authorize(2, 20, 50 * MS),
            Err(LeaseRefusal::HeldByOther {
                holder: 1,
                pid: 10,
                expires_in_ms: 150
            })
        ));
        assert!(l.request(2, 20, Some(100), 50 * MS).is_err());
        assert_eq!(l.authorize(1, 10, 150 * MS), Ok(()), "renews");
        assert_eq!(l.tick(349 * MS), None);
        assert_eq!(l.tick(350 * MS), Some(Fallback::ZeroForce));
        assert!(matches!(
            l.authorize(1, 10, 351 * MS),
            Err(LeaseRefusal::Expired {
                why: Expiry::Timeout,
                ..
            })
        ));
        assert_eq!(l.tick(400 * MS), None, "expires once");
        l.request(2, 20, Some(0), 400 * MS).expect("release");
        assert_eq!(l.state(), LeaseState::Free);
        assert_eq!(l.authorize(LOCAL, 0, 0), Ok(()));
    }

    #[test]
    fn a_disconnect_expires_at_once_and_a_default_lease_is_taken_implicitly() {
        let mut l = Lease::new(LeaseParams {
            default_ms: 100,
            fallback: Fallback::Disable,
        });
        assert_eq!(l.gone(3), None);
        l.authorize(3, 30, 0).expect("implicit lease");
        assert!(matches!(l.state(), LeaseState::Held { holder: 3, .. }));
        assert_eq!(l.gone(4), None, "not the holder");
        assert_eq!(l.gone(3), Some(Fallback::Disable));
        assert!(matches!(
            l.state(),
            LeaseState::Expired {
                why: Expiry::Disconnected,
                ..
            }
        ));
        assert_eq!(
            l.request(4, 40, Some(5), 0),
            Err(LeaseRefusal::BadDuration(5))
        );
        l.request(4, 40, None, 0).expect("default duration");
        assert!(matches!(
            l.state(),
            LeaseState::Held {
                holder: 4,
                ms: 100,
                ..
            }
        ));
    }
}
