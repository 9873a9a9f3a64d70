//! Routing as a MAVLink router does it (sans-IO): learn which systems sit
//! behind which link from the frames they send; vehicle traffic goes to
//! every link; a targeted frame goes only where its system is (target 0 is
//! broadcast); traffic between links is forwarded; nothing goes back to
//! the link it came from.

use std::collections::{BTreeMap, BTreeSet};

use super::codec::RawFrame;

/// Component id of our own vehicles (autopilots).
pub const LOCAL_COMPID: u8 = 1;

/// One link: an endpoint, or one peer of a `udpin`/`tcpin` endpoint.
pub type LinkId = u32;

/// Where an incoming frame goes inside this process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Local {
    None,
    /// Every local vehicle (broadcast).
    All,
    One(u8),
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Route {
    pub local: Local,
    pub links: Vec<LinkId>,
}

#[derive(Debug, Default, Clone, Copy)]
pub struct RouterStats {
    pub forwarded: u64,
    /// Targeted at a system nobody has heard of: dropped.
    pub unknown_target: u64,
    /// A remote frame that claims one of our own vehicles' system ids
    /// (a loop or an impostor): dropped.
    pub sysid_conflicts: u64,
}

#[derive(Debug, Default)]
pub struct Router {
    links: BTreeMap<LinkId, BTreeSet<u8>>,
    local: BTreeSet<u8>,
    pub stats: RouterStats,
}

impl Router {
    pub fn new(local: impl IntoIterator<Item = u8>) -> Router {
        Router {
            local: local.into_iter().collect(),
            ..Default::default()
        }
    }
    pub fn add_link(&mut self, id: LinkId) {
        self.links.entry(id).or_default();
    }
    pub fn remove_link(&mut self, id: LinkId) {
        self.links.remove(&id);
    }
    pub fn links(&self) -> impl Iterator<Item = LinkId> + '_ {
        self.links.keys().copied()
    }
    /// Systems heard on a link.
    pub fn systems(&self, id: LinkId) -> Vec<u8> {
        self.links
            .get(&id)
            .map(|s| s.iter().copied().collect())
            .unwrap_or_default()
    }
    pub fn is_local(&self, sysid: u8) -> bool {
        self.local.contains(&sysid)
    }

    fn links_of(&self, sysid: u8, except: Option<LinkId>) -> Vec<LinkId> {
        self.links
            .iter()
            .filter(|(id, s)| Some(**id) != except && s.contains(&sysid))
            .map(|(id, _)| *id)
            .collect()
    }
    fn all_but(&self, except: Option<LinkId>) -> Vec<LinkId> {
        self.links
            .keys()
            .copied()
            .filter(|id| Some(*id) != except)
            .collect()
    }

    /// A frame arrived on `from`.
    pub fn route_in(&mut self, from: LinkId, f: &RawFrame) -> Route {
        // Another component of one of our systems (a companion computer
        // running `swarmgate agent`: same sysid, component 191) is fine;
        // a frame claiming to be the autopilot itself is a loop or an impostor.
        if self.local.contains(&f.sysid) && f.compid == LOCAL_COMPID {
            self.stats.sysid_conflicts += 1;
            return Route {
                local: Local::None,
                links: vec![],
            };
        }
        self.links.entry(from).or_default().insert(f.sysid);
        let (ts, tc) = f.target();
        let r = match ts {
            None | Some(0) => Route {
                local: Local::All,
                links: self.all_but(Some(from)),
            },
            // For one of our systems: the autopilot (component 1) here; any
            // other component of it lives behind the links it was heard on;
            // component 0 is both.
            Some(t) if self.local.contains(&t) => {
                let remote = match tc {
                    Some(c) if c == LOCAL_COMPID => vec![],
                    _ => self.links_of(t, Some(from)),
                };
                let local = match tc {
                    Some(c) if c != 0 && c != LOCAL_COMPID && !remote.is_empty() => Local::None,
                    _ => Local::One(t),
                };
                Route {
                    local,
                    links: remote,
                }
            }
            Some(t) => {
                let links = self.links_of(t, Some(from));
                if links.is_empty() {
                    self.stats.unknown_target += 1;
                }
                Route {
                    local: Local::None,
                    links,
                }
            }
        };
        self.stats.forwarded += r.links.len() as u64;
        r
    }

    /// Links for a frame from a local vehicle with this target system.
    /// A target nobody has heard of yet goes everywhere: the GCS may only
    /// be listening (udpout).
    pub fn route_local(&self, target: Option<u8>) -> Vec<LinkId> {
        match target {
            None | Some(0) => self.all_but(None),
            Some(t) => {
                let l = self.links_of(t, None);
                if l.is_empty() {
                    self.all_but(None)
                } else {
                    l
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mav::codec::encode_frame;
    use ::mavlink::dialects::common::*;
    use ::mavlink::MavHeader;

    fn frame(sys: u8, msg: MavMessage) -> RawFrame {
        encode_frame(
            MavHeader {
                system_id: sys as u32,
                component_id: 190,
                sequence: 0,
            },
            &msg,
        )
    }
    fn cmd(target: u8) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: target,
            ..Default::default()
        })
    }

    #[test]
    fn routes_like_a_mavlink_router() {
        let mut r = Router::new([1, 2, 3]);
        for l in [10, 11, 12] {
            r.add_link(l);
        }
        // A GCS heartbeat on link 10 goes to the vehicles and the other links.
        let hb = frame(255, MavMessage::HEARTBEAT(Default::default()));
        assert_eq!(
            r.route_in(10, &hb),
            Route {
                local: Local::All,
                links: vec![11, 12]
            }
        );
        // A command to vehicle 2 stays local.
        assert_eq!(
            r.route_in(11, &frame(254, cmd(2))),
            Route {
                local: Local::One(2),
                links: vec![]
            }
        );
        // A command to system 255 from link 11 goes to link 10 only.
        assert_eq!(
            r.route_in(11, &frame(254, cmd(255))),
            Route {
                local: Local::None,
                links: vec![10]
            }
        );
        // Unknown target: dropped and counted.
        assert_eq!(
            r.route_in(11, &frame(254, cmd(77))).links,
            Vec::<LinkId>::new()
        );
        assert_eq!(r.stats.unknown_target, 1);
        // Broadcast command: all vehicles, other links.
        assert_eq!(
            r.route_in(12, &frame(200, cmd(0))),
            Route {
                local: Local::All,
                links: vec![10, 11]
            }
        );
        // Vehicle replies to 255 go to link 10; telemetry everywhere.
        assert_eq!(r.route_local(Some(255)), vec![10]);
        assert_eq!(r.route_local(None), vec![10, 11, 12]);
        assert_eq!(r.route_local(Some(99)), vec![10, 11, 12]);
        // A remote frame claiming a local autopilot (sysid 2, component 1) is dropped.
        let mut own = frame(2, cmd(0));
        own = encode_frame(
            MavHeader {
                system_id: 2,
                component_id: 1,
                sequence: 0,
            },
            &own.decode().unwrap(),
        );
        assert_eq!(r.route_in(10, &own).local, Local::None);
        assert_eq!(r.stats.sysid_conflicts, 1);
        // A companion of vehicle 3 (3:190 here) on link 12 is learnt; a
        // command to 3:190 goes there, one to 3:1 stays local.
        r.route_in(12, &frame(3, MavMessage::HEARTBEAT(Default::default())));
        let to = |c: u8| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                target_system: 3,
                target_component: c,
                ..Default::default()
            })
        };
        assert_eq!(
            r.route_in(10, &frame(255, to(190))),
            Route {
                local: Local::None,
                links: vec![12]
            }
        );
        assert_eq!(
            r.route_in(10, &frame(255, to(1))),
            Route {
                local: Local::One(3),
                links: vec![]
            }
        );
        assert_eq!(
            r.route_in(10, &frame(255, to(0))),
            Route {
                local: Local::One(3),
                links: vec![12]
            }
        );
    }
}
