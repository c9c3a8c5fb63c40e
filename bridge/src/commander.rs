//! Not real-time. Who may command sead over zenoh: one commander at a time. A commander declares a
//! liveliness token `sead/<instance>/commander/<name>` and sends `<name>` as each command's attachment.
//! The bridge relays a command (taking sead's lease first) only while exactly that one token is live and the
//! commander has not fallen silent; silence beyond `max_silence`, its token's loss or a second live token
//! end the holding: the bridge stops renewing, sead's lease (taken for `max_silence`) lapses into its
//! `on_lease_expired` fallback, and a commander whose lease lapsed must declare a new token to command
//! again. Pure: time is passed in.

use std::collections::BTreeSet;
use std::time::Duration;

/// Why a command from the network was not relayed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error(
        "no commander is live: declare a liveliness token sead/<instance>/commander/<name> and send <name> as \
         the attachment"
    )]
    NoCommander,
    #[error("the command carries no commander name (its attachment)")]
    Unnamed,
    #[error("{} commanders are live ({}): exactly one may command", .0.len(), .0.join(", "))]
    Contested(Vec<String>),
    #[error("commander {from:?} is not the live one ({live:?})")]
    NotTheCommander { from: String, live: String },
    #[error(
        "commander {0:?} lost the lease (silent too long, or contested): it must declare a new liveliness \
         token to command again"
    )]
    Spent(String),
}

/// The holding ended: the bridge no longer renews sead's lease, which lapses into its fallback.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Lapse {
    Silent { name: String, silent: Duration },
    TokenLost { name: String },
    Contested { names: Vec<String> },
}

impl std::fmt::Display for Lapse {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Silent { name, silent } => write!(
                f,
                "commander {name:?} silent for {} ms: the lease lapses into sead's fallback",
                silent.as_millis()
            ),
            Self::TokenLost { name } => write!(
                f,
                "commander {name:?}'s liveliness token is gone: the lease lapses into sead's fallback"
            ),
            Self::Contested { names } => write!(
                f,
                "a second commander appeared ({}): refused, and the lease lapses into sead's fallback",
                names.join(", ")
            ),
        }
    }
}

/// A command may be relayed; `take_lease`: send sead a lease request first (the holding starts).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Relay {
    pub take_lease: bool,
}

#[derive(Clone, Debug)]
struct Holding {
    name: String,
    last: Duration,
}

#[derive(Clone, Debug)]
pub struct Commanders {
    max_silence: Duration,
    live: BTreeSet<String>,
    holding: Option<Holding>,
    /// Commanders whose holding ended while their token stayed up.
    spent: BTreeSet<String>,
}

impl Commanders {
    pub fn new(max_silence: Duration) -> Self {
        Self {
            max_silence,
            live: BTreeSet::new(),
            holding: None,
            spent: BTreeSet::new(),
        }
    }

    /// Live commander tokens.
    pub fn live(&self) -> usize {
        self.live.len()
    }

    pub fn token_up(&mut self, name: &str) -> Option<Lapse> {
        self.live.insert(name.to_string());
        if self.live.len() > 1 {
            let names: Vec<String> = self.live.iter().cloned().collect();
            if let Some(h) = self.holding.take() {
                self.spent.insert(h.name);
                return Some(Lapse::Contested { names });
            }
        }
        None
    }

    pub fn token_down(&mut self, name: &str) -> Option<Lapse> {
        self.live.remove(name);
        // A token declared again later is a new commander.
        self.spent.remove(name);
        match self.holding.take_if(|h| h.name == name) {
            Some(h) => Some(Lapse::TokenLost { name: h.name }),
            None => None,
        }
    }

    /// A lease-owned command (setpoint, mode, enable, reset) from `from` at `now`.
    pub fn command(&mut self, from: Option<&str>, now: Duration) -> Result<Relay, Refusal> {
        let from = from.ok_or(Refusal::Unnamed)?;
        if self.spent.contains(from) {
            return Err(Refusal::Spent(from.to_string()));
        }
        let live = match self.live.len() {
            0 => return Err(Refusal::NoCommander),
            1 => self.live.first().cloned().unwrap_or_default(),
            _ => return Err(Refusal::Contested(self.live.iter().cloned().collect())),
        };
        if live != from {
            return Err(Refusal::NotTheCommander {
                from: from.to_string(),
                live,
            });
        }
        let take_lease = self.holding.is_none();
        self.holding = Some(Holding {
            name: live,
            last: now,
        });
        Ok(Relay { take_lease })
    }

    /// sead refused the lease (a local client holds it): the holding did not start.
    pub fn lease_refused(&mut self) {
        self.holding = None;
    }

    /// sead refused a command for its lease (it expired, or the bridge's connection was renewed): the
    /// holding is over, as if the commander had fallen silent.
    pub fn lease_lost(&mut self) {
        if let Some(h) = self.holding.take() {
            self.spent.insert(h.name);
        }
    }

    /// Called often (every few ms): the holding ends once the commander has been silent `max_silence`.
    pub fn tick(&mut self, now: Duration) -> Option<Lapse> {
        let silent = now.saturating_sub(self.holding.as_ref()?.last);
        if silent < self.max_silence {
            return None;
        }
        let h = self.holding.take()?;
        self.spent.insert(h.name.clone());
        Some(Lapse::Silent {
            name: h.name,
            silent,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SILENCE: Duration = Duration::from_millis(100);

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn one_live_commander_holds_the_lease_while_it_keeps_talking() {
        let mut c = Commanders::new(SILENCE);
        assert_eq!(c.command(Some("planner"), ms(0)), Err(Refusal::NoCommander));
        assert_eq!(c.token_up("planner"), None);
        assert_eq!(c.command(None, ms(0)), Err(Refusal::Unnamed));
        assert_eq!(
            c.command(Some("planner"), ms(0)),
            Ok(Relay { take_lease: true })
        );
        for t in (10..1000).step_by(50) {
            assert_eq!(c.tick(ms(t)), None);
            assert_eq!(
                c.command(Some("planner"), ms(t)),
                Ok(Relay { take_lease: false })
            );
        }
        assert!(matches!(
            c.command(Some("other"), ms(1000)),
            Err(Refusal::NotTheCommander { .. })
        ));
    }

    #[test]
    fn silence_ends_the_holding_and_the_commander_needs_a_new_token() {
        let mut c = Commanders::new(SILENCE);
        c.token_up("planner");
        c.command(Some("planner"), ms(0)).unwrap();
        assert_eq!(c.tick(ms(99)), None);
        assert_eq!(
            c.tick(ms(100)),
            Some(Lapse::Silent {
                name: "planner".into(),
                silent: ms(100)
            })
        );
        assert_eq!(c.tick(ms(500)), None, "reported once");
        // Resumed (SIGCONT) with the same token: refused.
        assert_eq!(
            c.command(Some("planner"), ms(600)),
            Err(Refusal::Spent("planner".into()))
        );
        // A new token (same name after the old one went, or another name) takes the lease again.
        assert_eq!(c.token_down("planner"), None);
        c.token_up("planner");
        assert_eq!(
            c.command(Some("planner"), ms(700)),
            Ok(Relay { take_lease: true })
        );
    }

    #[test]
    fn a_second_commander_is_refused_and_ends_the_holding() {
        let mut c = Commanders::new(SILENCE);
        c.token_up("a");
        c.command(Some("a"), ms(0)).unwrap();
        assert_eq!(
            c.token_up("b"),
            Some(Lapse::Contested {
                names: vec!["a".into(), "b".into()]
            })
        );
        assert_eq!(c.live(), 2);
        assert_eq!(
            c.command(Some("b"), ms(10)),
            Err(Refusal::Contested(vec!["a".into(), "b".into()]))
        );
        assert_eq!(
            c.command(Some("a"), ms(10)),
            Err(Refusal::Spent("a".into()))
        );
        assert_eq!(c.tick(ms(1000)), None, "nothing held: no second lapse");
        // The intruder leaves: the first, whose lease lapsed, still needs a new token.
        c.token_down("b");
        assert_eq!(
            c.command(Some("a"), ms(20)),
            Err(Refusal::Spent("a".into()))
        );
    }

    #[test]
    fn a_lost_token_ends_the_holding() {
        let mut c = Commanders::new(SILENCE);
        c.token_up("a");
        c.command(Some("a"), ms(0)).unwrap();
        assert_eq!(
            c.token_down("a"),
            Some(Lapse::TokenLost { name: "a".into() })
        );
        assert_eq!(c.command(Some("a"), ms(1)), Err(Refusal::NoCommander));
        assert_eq!(c.tick(ms(1000)), None);
    }

    #[test]
    fn a_refused_lease_starts_no_holding() {
        let mut c = Commanders::new(SILENCE);
        c.token_up("a");
        assert!(c.command(Some("a"), ms(0)).unwrap().take_lease);
        c.lease_refused();
        assert!(c.command(Some("a"), ms(1)).unwrap().take_lease);
        c.lease_lost();
        assert_eq!(c.command(Some("a"), ms(2)), Err(Refusal::Spent("a".into())));
    }
}
