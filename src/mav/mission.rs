//! The mission microservice of one vehicle (sans-IO), for the mission, the
//! fence and the rally points (mission_type 0, 1, 2): upload with staging,
//! download, clear, set-current, with the item timeouts and retries of
//! <https://mavlink.io/en/services/mission.html>. An upload is kept in a
//! staging area and swapped in only when the last item arrived and the
//! whole plan validated; any failure leaves the stored mission untouched.

// Deprecated messages and frames (MISSION_ITEM, MISSION_REQUEST, SET_MODE,
// GET_HOME_POSITION, the *_INT frames) are what real clients still send;
// serving them is the point, so the lint is off here.
#![allow(deprecated)]

use ::mavlink::dialects::common::*;

use super::fence;
pub use super::time::{Micros, Peer};

/// How long the vehicle waits for the next item before asking again.
pub const ITEM_TIMEOUT_US: Micros = 500_000;
/// Requests per item before the upload is abandoned: 5 s of silence
/// (ArduPilot waits 8 s). Enough that an upload over a link losing 30% of
/// the datagrams each way fails about once in a thousand 8-item missions
/// (each request-and-item round trip gets through with p = 0.49).
pub const MAX_RETRIES: u32 = 10;
/// Longest mission accepted; longer uploads get MAV_MISSION_NO_SPACE.
pub const MAX_ITEMS: u16 = 1000;

/// The plan types a vehicle stores.
const STORED: [MavMissionType; 3] = [
    MavMissionType::MAV_MISSION_TYPE_MISSION,
    MavMissionType::MAV_MISSION_TYPE_FENCE,
    MavMissionType::MAV_MISSION_TYPE_RALLY,
];

#[derive(Debug, Clone)]
struct Upload {
    peer: Peer,
    count: u16,
    items: Vec<MISSION_ITEM_INT_DATA>,
    /// Link time of the last request sent.
    sent_at: Micros,
    retries: u32,
    /// The GCS speaks the float MISSION_ITEM protocol (answer in kind).
    legacy: bool,
    /// MISSION, FENCE or RALLY.
    kind: MavMissionType,
}

/// What the vehicle should do after an input.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A new plan is stored (its length).
    Stored(usize),
    Cleared,
    CurrentChanged(u16),
    /// The fence or the rally points changed (stored or cleared).
    GeoChanged(MavMissionType),
}

#[derive(Debug, Default)]
pub struct Missions {
    /// The stored mission (the one flown and downloaded).
    pub items: Vec<MISSION_ITEM_INT_DATA>,
    /// The active item.
    pub current: u16,
    /// The stored fence (mission_type FENCE), validated as a plan.
    pub fence: Vec<MISSION_ITEM_INT_DATA>,
    /// The stored rally points (mission_type RALLY).
    pub rally: Vec<MISSION_ITEM_INT_DATA>,
    upload: Option<Upload>,
    /// Bumped on every stored change, reported as MISSION_CURRENT.mission_id.
    pub plan_id: u32,
    out: Vec<(Peer, MavMessage)>,
    events: Vec<Event>,
    /// The last upload stored, by whom, of which type and how long: its
    /// final item sent again means the ACK was lost.
    last_accepted: Option<(Peer, MavMissionType, u16)>,
    /// Counters for the vehicle's status report.
    pub uploads_ok: u64,
    pub uploads_refused: u64,
    pub uploads_timed_out: u64,
}

/// Frames a mission item may use.
fn frame_ok(cmd: MavCmd, frame: MavFrame) -> bool {
    use MavFrame::*;
    let nav = matches!(
        frame,
        MAV_FRAME_GLOBAL
            | MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MAV_FRAME_GLOBAL_INT
            | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MAV_FRAME_LOCAL_NED
    );
    match cmd {
        MavCmd::MAV_CMD_DO_CHANGE_SPEED => nav || frame == MAV_FRAME_MISSION,
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => nav || frame == MAV_FRAME_MISSION,
        _ => nav,
    }
}

/// A stored mission as text for a state file: each item as its MAVLink 2
/// frame in hex (the codec is the schema, so every field survives).
pub fn items_to_hex(sysid: u8, compid: u8, items: &[MISSION_ITEM_INT_DATA]) -> Vec<String> {
    let header = ::mavlink::MavHeader {
        system_id: sysid as u32,
        component_id: compid,
        sequence: 0,
    };
    items
        .iter()
        .map(|it| {
            crate::mav::codec::encode(header, &MavMessage::MISSION_ITEM_INT(it.clone()))
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect()
        })
        .collect()
}

/// The inverse of [`items_to_hex`]; the error names the item.
pub fn items_from_hex(hex: &[String]) -> Result<Vec<MISSION_ITEM_INT_DATA>, String> {
    let mut items = vec![];
    for (k, h) in hex.iter().enumerate() {
        let bytes: Result<Vec<u8>, _> = (0..h.len() / 2)
            .map(|i| u8::from_str_radix(h.get(2 * i..2 * i + 2).unwrap_or("zz"), 16))
            .collect();
        let bytes = bytes.map_err(|_| format!("mission item {k}: not hex"))?;
        let frames = crate::mav::codec::parse_datagram(
            &bytes,
            &mut crate::mav::codec::ParseStats::default(),
        );
        match frames.first().map(|f| f.decode()) {
            Some(Ok(MavMessage::MISSION_ITEM_INT(it))) if it.seq as usize == k => items.push(it),
            _ => {
                return Err(format!(
                    "mission item {k}: not a MISSION_ITEM_INT frame of seq {k}"
                ))
            }
        }
    }
    Ok(items)
}

pub fn is_global(frame: MavFrame) -> bool {
    use MavFrame::*;
    matches!(
        frame,
        MAV_FRAME_GLOBAL
            | MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MAV_FRAME_GLOBAL_INT
            | MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    )
}

/// Checks one item; the error is the MAV_MISSION_RESULT to answer.
pub fn validate(it: &MISSION_ITEM_INT_DATA) -> Result<(), MavMissionResult> {
    use MavCmd::*;
    use MavMissionResult::*;
    let supported = matches!(
        it.command,
        MAV_CMD_NAV_WAYPOINT
            | MAV_CMD_NAV_LOITER_UNLIM
            | MAV_CMD_NAV_LOITER_TIME
            | MAV_CMD_NAV_LOITER_TURNS
            | MAV_CMD_NAV_LOITER_TO_ALT
            | MAV_CMD_NAV_SPLINE_WAYPOINT
            | MAV_CMD_NAV_RETURN_TO_LAUNCH
            | MAV_CMD_NAV_LAND
            | MAV_CMD_NAV_TAKEOFF
            | MAV_CMD_DO_CHANGE_SPEED
    );
    if !supported {
        return Err(MAV_MISSION_UNSUPPORTED);
    }
    if !frame_ok(it.command, it.frame) {
        return Err(MAV_MISSION_UNSUPPORTED_FRAME);
    }
    let positional = !matches!(
        it.command,
        MAV_CMD_DO_CHANGE_SPEED | MAV_CMD_NAV_RETURN_TO_LAUNCH
    );
    if positional {
        if is_global(it.frame) {
            // NAV_LAND / TAKEOFF at 0,0 mean "here", as ArduPilot reads them.
            if !(-900_000_000..=900_000_000).contains(&it.x) {
                return Err(MAV_MISSION_INVALID_PARAM5_X);
            }
            if !(-1_800_000_000..=1_800_000_000).contains(&it.y) {
                return Err(MAV_MISSION_INVALID_PARAM6_Y);
            }
        }
        if !it.z.is_finite() {
            return Err(MAV_MISSION_INVALID_PARAM7);
        }
    }
    if it.command == MAV_CMD_DO_CHANGE_SPEED
        && !(it.param2.is_finite() && (it.param2 > 0.0 || it.param2 == -1.0))
    {
        return Err(MAV_MISSION_INVALID_PARAM2);
    }
    if it.command == MAV_CMD_NAV_LOITER_TIME && !(it.param1.is_finite() && it.param1 >= 0.0) {
        return Err(MAV_MISSION_INVALID_PARAM1);
    }
    Ok(())
}

/// The float MISSION_ITEM as its integer twin.
pub fn from_legacy(m: &MISSION_ITEM_DATA) -> MISSION_ITEM_INT_DATA {
    let global = is_global(m.frame);
    let (x, y) = if global {
        // Out-of-range or NaN coordinates saturate and fail validation.
        ((m.x as f64 * 1e7) as i32, (m.y as f64 * 1e7) as i32)
    } else {
        ((m.x as f64 * 1e4) as i32, (m.y as f64 * 1e4) as i32)
    };
    let bad = !(m.x.is_finite() && m.y.is_finite());
    MISSION_ITEM_INT_DATA {
        param1: m.param1,
        param2: m.param2,
        param3: m.param3,
        param4: m.param4,
        x: if bad { i32::MAX } else { x },
        y: if bad { i32::MAX } else { y },
        z: m.z,
        seq: m.seq,
        command: m.command,
        target_system: m.target_system,
        target_component: m.target_component,
        frame: m.frame,
        current: m.current,
        autocontinue: m.autocontinue,
        mission_type: m.mission_type,
    }
}

fn to_legacy(m: &MISSION_ITEM_INT_DATA) -> MISSION_ITEM_DATA {
    let s = if is_global(m.frame) { 1e-7 } else { 1e-4 };
    MISSION_ITEM_DATA {
        param1: m.param1,
        param2: m.param2,
        param3: m.param3,
        param4: m.param4,
        x: (m.x as f64 * s) as f32,
        y: (m.y as f64 * s) as f32,
        z: m.z,
        seq: m.seq,
        command: m.command,
        target_system: m.target_system,
        target_component: m.target_component,
        frame: m.frame,
        current: m.current,
        autocontinue: m.autocontinue,
        mission_type: m.mission_type,
    }
}

fn ack(p: Peer, r: MavMissionResult, t: MavMissionType) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: p.sysid,
        target_component: p.compid,
        mavtype: r,
        mission_type: t,
        opaque_id: 0,
    })
}

impl Missions {
    /// Messages to send, each to its peer.
    pub fn poll_transmit(&mut self) -> Option<(Peer, MavMessage)> {
        if self.out.is_empty() {
            None
        } else {
            Some(self.out.remove(0))
        }
    }
    pub fn poll_event(&mut self) -> Option<Event> {
        if self.events.is_empty() {
            None
        } else {
            Some(self.events.remove(0))
        }
    }
    /// When the machine next needs `handle_timeout`.
    pub fn poll_timeout(&self) -> Option<Micros> {
        self.upload.as_ref().map(|u| u.sent_at + ITEM_TIMEOUT_US)
    }
    pub fn uploading(&self) -> bool {
        self.upload.is_some()
    }

    fn request(&mut self, now: Micros) {
        let Some(u) = self.upload.as_mut() else {
            return;
        };
        let seq = u.items.len() as u16;
        u.sent_at = now;
        let msg = if u.legacy {
            MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq,
                target_system: u.peer.sysid,
                target_component: u.peer.compid,
                mission_type: u.kind,
            })
        } else {
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: u.peer.sysid,
                target_component: u.peer.compid,
                mission_type: u.kind,
            })
        };
        let peer = u.peer;
        self.out.push((peer, msg));
    }

    pub fn handle_timeout(&mut self, now: Micros) {
        let Some(u) = self.upload.as_mut() else {
            return;
        };
        if now < u.sent_at + ITEM_TIMEOUT_US {
            return;
        }
        if u.retries >= MAX_RETRIES {
            let (peer, kind) = (u.peer, u.kind);
            self.upload = None;
            self.uploads_timed_out += 1;
            self.out.push((
                peer,
                ack(
                    peer,
                    MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
                    kind,
                ),
            ));
            return;
        }
        u.retries += 1;
        self.request(now);
    }

    /// Feeds one message addressed to this vehicle. Returns false if the
    /// message is not part of the mission protocol.
    pub fn handle(&mut self, now: Micros, from: Peer, msg: &MavMessage) -> bool {
        use MavMissionType::*;
        match msg {
            MavMessage::MISSION_COUNT(m) => {
                if !STORED.contains(&m.mission_type) {
                    self.out.push((
                        from,
                        ack(
                            from,
                            MavMissionResult::MAV_MISSION_UNSUPPORTED,
                            m.mission_type,
                        ),
                    ));
                    return true;
                }
                if m.count > MAX_ITEMS {
                    self.uploads_refused += 1;
                    self.out.push((
                        from,
                        ack(from, MavMissionResult::MAV_MISSION_NO_SPACE, m.mission_type),
                    ));
                    return true;
                }
                if m.count == 0 {
                    self.upload = None;
                    self.clear(m.mission_type);
                    self.out.push((
                        from,
                        ack(from, MavMissionResult::MAV_MISSION_ACCEPTED, m.mission_type),
                    ));
                    return true;
                }
                // A new count restarts any transfer in progress (the GCS gave up on it).
                self.upload = Some(Upload {
                    peer: from,
                    count: m.count,
                    items: Vec::with_capacity(m.count as usize),
                    sent_at: now,
                    retries: 0,
                    legacy: false,
                    kind: m.mission_type,
                });
                self.request(now);
                true
            }
            MavMessage::MISSION_ITEM_INT(m) => {
                self.on_item(now, from, m.clone(), false);
                true
            }
            MavMessage::MISSION_ITEM(m) => {
                self.on_item(now, from, from_legacy(m), true);
                true
            }
            MavMessage::MISSION_REQUEST_LIST(m) => {
                let count = self.stored(m.mission_type).map_or(0, |v| v.len() as u16);
                self.out.push((
                    from,
                    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                        count,
                        target_system: from.sysid,
                        target_component: from.compid,
                        mission_type: m.mission_type,
                        opaque_id: 0,
                    }),
                ));
                true
            }
            MavMessage::MISSION_REQUEST_INT(m) => {
                self.send_item(from, m.seq, m.mission_type, false);
                true
            }
            MavMessage::MISSION_REQUEST(m) => {
                self.send_item(from, m.seq, m.mission_type, true);
                true
            }
            MavMessage::MISSION_ACK(_) => true, // end of a download: nothing to do
            MavMessage::MISSION_CLEAR_ALL(m) => {
                self.clear_all(from, m.mission_type);
                true
            }
            MavMessage::MISSION_SET_CURRENT(m) => {
                if !self.set_current(m.seq) {
                    self.out.push((
                        from,
                        ack(
                            from,
                            MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                            MAV_MISSION_TYPE_MISSION,
                        ),
                    ));
                }
                true
            }
            _ => false,
        }
    }

    /// MISSION_CLEAR_ALL of one type, or of all three.
    fn clear_all(&mut self, from: Peer, t: MavMissionType) {
        let code = if t == MavMissionType::MAV_MISSION_TYPE_ALL {
            self.upload = None;
            for k in STORED {
                self.clear(k);
            }
            MavMissionResult::MAV_MISSION_ACCEPTED
        } else if STORED.contains(&t) {
            self.upload = None;
            self.clear(t);
            MavMissionResult::MAV_MISSION_ACCEPTED
        } else {
            MavMissionResult::MAV_MISSION_UNSUPPORTED
        };
        self.out.push((from, ack(from, code, t)));
    }

    /// An item that did not decode (unknown command or frame): refuse the
    /// upload it belongs to with the code the field calls for.
    pub fn handle_undecodable_item(&mut self, from: Peer, what: &str) {
        if let Some(kind) = self
            .upload
            .as_ref()
            .filter(|u| u.peer == from)
            .map(|u| u.kind)
        {
            self.upload = None;
            self.uploads_refused += 1;
            let code = if what == "MavFrame" {
                MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME
            } else {
                MavMissionResult::MAV_MISSION_UNSUPPORTED
            };
            self.out.push((from, ack(from, code, kind)));
        }
    }

    /// The stored plan of a type, if the vehicle keeps that type.
    pub fn stored(&self, t: MavMissionType) -> Option<&Vec<MISSION_ITEM_INT_DATA>> {
        match t {
            MavMissionType::MAV_MISSION_TYPE_MISSION => Some(&self.items),
            MavMissionType::MAV_MISSION_TYPE_FENCE => Some(&self.fence),
            MavMissionType::MAV_MISSION_TYPE_RALLY => Some(&self.rally),
            _ => None,
        }
    }

    pub fn set_current(&mut self, seq: u16) -> bool {
        if (seq as usize) < self.items.len() {
            self.current = seq;
            self.events.push(Event::CurrentChanged(seq));
            true
        } else {
            false
        }
    }

    fn clear(&mut self, t: MavMissionType) {
        match t {
            MavMissionType::MAV_MISSION_TYPE_FENCE => self.fence.clear(),
            MavMissionType::MAV_MISSION_TYPE_RALLY => self.rally.clear(),
            _ => {
                self.items.clear();
                self.current = 0;
                self.plan_id = self.plan_id.wrapping_add(1);
                self.events.push(Event::Cleared);
                return;
            }
        }
        self.events.push(Event::GeoChanged(t));
    }

    fn on_item(&mut self, now: Micros, from: Peer, it: MISSION_ITEM_INT_DATA, legacy: bool) {
        let Some(u) = self.upload.as_mut() else {
            // The last item again, from the peer whose upload just ended:
            // our MISSION_ACK was lost and the GCS is retrying. Ack again.
            if let Some((peer, kind, count)) = self.last_accepted {
                if peer == from && kind == it.mission_type && it.seq as u32 + 1 == count as u32 {
                    self.out.push((
                        from,
                        ack(
                            from,
                            MavMissionResult::MAV_MISSION_ACCEPTED,
                            it.mission_type,
                        ),
                    ));
                }
            }
            // Anything else is a late duplicate: the spec says ignore it.
            return;
        };
        if u.peer != from {
            self.out.push((
                from,
                ack(from, MavMissionResult::MAV_MISSION_DENIED, it.mission_type),
            ));
            return;
        }
        u.legacy = legacy;
        let expected = u.items.len() as u16;
        if it.seq != expected {
            // Out of order or a duplicate of an item already stored: ask
            // again for the one we need (no retry counted: the GCS is alive).
            self.request(now);
            return;
        }
        let kind = u.kind;
        let checked = if it.mission_type != kind {
            Err(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)
        } else {
            match kind {
                MavMissionType::MAV_MISSION_TYPE_FENCE => fence::validate_fence_item(&it),
                MavMissionType::MAV_MISSION_TYPE_RALLY => fence::validate_rally_item(&it),
                _ => validate(&it),
            }
        };
        if let Err(code) = checked {
            self.refuse(from, code, kind);
            return;
        }
        u.items.push(it);
        u.retries = 0;
        if u.items.len() < u.count as usize {
            self.request(now);
            return;
        }
        // Complete and valid: swap it in.
        let u = self.upload.take().expect("upload in progress");
        if kind == MavMissionType::MAV_MISSION_TYPE_FENCE {
            if let Err(code) = fence::validate_fence_plan(&u.items) {
                self.refuse(from, code, kind);
                return;
            }
        }
        self.last_accepted = Some((from, kind, u.count));
        self.uploads_ok += 1;
        match kind {
            MavMissionType::MAV_MISSION_TYPE_FENCE => {
                self.fence = u.items;
                self.events.push(Event::GeoChanged(kind));
            }
            MavMissionType::MAV_MISSION_TYPE_RALLY => {
                self.rally = u.items;
                self.events.push(Event::GeoChanged(kind));
            }
            _ => {
                self.items = u.items;
                self.current = 0;
                self.plan_id = self.plan_id.wrapping_add(1);
                self.events.push(Event::Stored(self.items.len()));
            }
        }
        self.out.push((
            from,
            ack(from, MavMissionResult::MAV_MISSION_ACCEPTED, kind),
        ));
    }

    /// Ends the upload in progress with a refusal; what is stored stays.
    fn refuse(&mut self, from: Peer, code: MavMissionResult, kind: MavMissionType) {
        self.upload = None;
        self.uploads_refused += 1;
        self.out.push((from, ack(from, code, kind)));
    }

    fn send_item(&mut self, to: Peer, seq: u16, t: MavMissionType, legacy: bool) {
        let Some(mut it) = self.stored(t).and_then(|v| v.get(seq as usize)).cloned() else {
            self.out.push((
                to,
                ack(to, MavMissionResult::MAV_MISSION_INVALID_SEQUENCE, t),
            ));
            return;
        };
        it.target_system = to.sysid;
        it.target_component = to.compid;
        it.current = u8::from(t == MavMissionType::MAV_MISSION_TYPE_MISSION && seq == self.current);
        let msg = if legacy {
            MavMessage::MISSION_ITEM(to_legacy(&it))
        } else {
            MavMessage::MISSION_ITEM_INT(it)
        };
        self.out.push((to, msg));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GCS: Peer = Peer {
        sysid: 255,
        compid: 190,
    };

    pub fn wp(seq: u16, lat: i32) -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            seq,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            x: lat,
            y: 85_455_940,
            z: 10.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }
    }

    fn count(n: u16) -> MavMessage {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: n,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    }

    fn drain(m: &mut Missions) -> Vec<MavMessage> {
        std::iter::from_fn(|| m.poll_transmit())
            .map(|(_, x)| x)
            .collect()
    }

    fn upload(m: &mut Missions, items: &[MISSION_ITEM_INT_DATA]) -> Vec<MavMessage> {
        let mut out = Vec::new();
        m.handle(0, GCS, &count(items.len() as u16));
        out.extend(drain(m));
        for it in items {
            m.handle(1, GCS, &MavMessage::MISSION_ITEM_INT(it.clone()));
            out.extend(drain(m));
        }
        out
    }

    fn last_ack(out: &[MavMessage]) -> Option<MavMissionResult> {
        out.iter().rev().find_map(|m| match m {
            MavMessage::MISSION_ACK(a) => Some(a.mavtype),
            _ => None,
        })
    }

    #[test]
    fn upload_then_download() {
        let mut m = Missions::default();
        let items: Vec<_> = (0..3)
            .map(|i| wp(i, 473_977_420 + i as i32 * 1000))
            .collect();
        let out = upload(&mut m, &items);
        assert_eq!(last_ack(&out), Some(MavMissionResult::MAV_MISSION_ACCEPTED));
        let reqs = out
            .iter()
            .filter(|x| matches!(x, MavMessage::MISSION_REQUEST_INT(_)))
            .count();
        assert_eq!(reqs, 3);
        assert_eq!(m.items.len(), 3);
        m.handle(
            2,
            GCS,
            &MavMessage::MISSION_REQUEST_LIST(Default::default()),
        );
        match &drain(&mut m)[..] {
            [MavMessage::MISSION_COUNT(c)] => assert_eq!(c.count, 3),
            o => panic!("{o:?}"),
        }
        m.handle(
            3,
            GCS,
            &MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq: 2,
                ..Default::default()
            }),
        );
        match &drain(&mut m)[..] {
            [MavMessage::MISSION_ITEM_INT(i)] => {
                assert_eq!((i.seq, i.x, i.target_system), (2, 473_979_420, 255))
            }
            o => panic!("{o:?}"),
        }
    }

    #[test]
    fn regression_last_item_resent_after_a_lost_ack_was_not_acked_again() {
        let mut m = Missions::default();
        let items: Vec<_> = (0..2).map(|i| wp(i, 1 + i as i32)).collect();
        upload(&mut m, &items);
        let plan = m.plan_id;
        m.handle(9, GCS, &MavMessage::MISSION_ITEM_INT(items[1].clone()));
        assert_eq!(
            last_ack(&drain(&mut m)),
            Some(MavMissionResult::MAV_MISSION_ACCEPTED)
        );
        assert_eq!(m.plan_id, plan, "not stored twice");
        // Another item, or another peer: ignored as late duplicates.
        m.handle(9, GCS, &MavMessage::MISSION_ITEM_INT(items[0].clone()));
        let other = Peer {
            sysid: 254,
            compid: 190,
        };
        m.handle(9, other, &MavMessage::MISSION_ITEM_INT(items[1].clone()));
        assert!(drain(&mut m).is_empty());
    }

    /// Found by `cargo fuzz run missions`: seq 65535 after an upload
    /// overflowed the lost-ACK check.
    #[test]
    fn regression_fuzz_item_seq_65535_after_an_upload() {
        let mut m = Missions::default();
        upload(&mut m, &[wp(0, 1)]);
        let mut it = wp(0, 1);
        it.seq = u16::MAX;
        m.handle(9, GCS, &MavMessage::MISSION_ITEM_INT(it));
        assert!(drain(&mut m).is_empty());
    }

    #[test]
    fn invalid_upload_keeps_the_old_mission() {
        let mut m = Missions::default();
        upload(&mut m, &[wp(0, 1), wp(1, 2)]);
        let mut bad = vec![wp(0, 5), wp(1, 6), wp(2, 7)];
        bad[2].x = 950_000_000; // latitude 95 degrees
        let out = upload(&mut m, &bad);
        assert_eq!(
            last_ack(&out),
            Some(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X)
        );
        assert_eq!(m.items.iter().map(|i| i.x).collect::<Vec<_>>(), vec![1, 2]);
        bad[2] = wp(2, 7);
        bad[2].frame = MavFrame::MAV_FRAME_BODY_FRD;
        assert_eq!(
            last_ack(&upload(&mut m, &bad)),
            Some(MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME)
        );
        bad[2] = wp(2, 7);
        bad[2].command = MavCmd::MAV_CMD_DO_SET_SERVO;
        assert_eq!(
            last_ack(&upload(&mut m, &bad)),
            Some(MavMissionResult::MAV_MISSION_UNSUPPORTED)
        );
        bad[2] = wp(2, 7);
        bad[2].z = f32::NAN;
        assert_eq!(
            last_ack(&upload(&mut m, &bad)),
            Some(MavMissionResult::MAV_MISSION_INVALID_PARAM7)
        );
        m.handle(0, GCS, &count(MAX_ITEMS + 1));
        assert_eq!(
            last_ack(&drain(&mut m)),
            Some(MavMissionResult::MAV_MISSION_NO_SPACE)
        );
        assert_eq!(m.items.len(), 2);
    }

    #[test]
    fn lost_items_are_requested_again_then_the_upload_is_cancelled() {
        let mut m = Missions::default();
        m.handle(0, GCS, &count(2));
        assert_eq!(drain(&mut m).len(), 1);
        assert_eq!(m.poll_timeout(), Some(ITEM_TIMEOUT_US));
        // Nothing answers: one re-request per timeout, then a cancel.
        let mut now = 0;
        let mut re = 0;
        while let Some(t) = m.poll_timeout() {
            now = t;
            m.handle_timeout(now);
            for x in drain(&mut m) {
                match x {
                    MavMessage::MISSION_REQUEST_INT(r) => {
                        assert_eq!(r.seq, 0);
                        re += 1
                    }
                    MavMessage::MISSION_ACK(a) => {
                        assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED)
                    }
                    o => panic!("{o:?}"),
                }
            }
        }
        assert_eq!(re, MAX_RETRIES);
        assert_eq!(now, (MAX_RETRIES as u64 + 1) * ITEM_TIMEOUT_US);
        assert!(m.items.is_empty() && !m.uploading());
    }

    #[test]
    fn duplicate_and_out_of_order_items_are_re_requested() {
        let mut m = Missions::default();
        m.handle(0, GCS, &count(2));
        drain(&mut m);
        m.handle(1, GCS, &MavMessage::MISSION_ITEM_INT(wp(1, 9)));
        match &drain(&mut m)[..] {
            [MavMessage::MISSION_REQUEST_INT(r)] => assert_eq!(r.seq, 0),
            o => panic!("{o:?}"),
        }
        m.handle(2, GCS, &MavMessage::MISSION_ITEM_INT(wp(0, 8)));
        m.handle(3, GCS, &MavMessage::MISSION_ITEM_INT(wp(0, 8)));
        m.handle(4, GCS, &MavMessage::MISSION_ITEM_INT(wp(1, 9)));
        assert_eq!(
            last_ack(&drain(&mut m)),
            Some(MavMissionResult::MAV_MISSION_ACCEPTED)
        );
        assert_eq!(m.items.iter().map(|i| i.x).collect::<Vec<_>>(), vec![8, 9]);
    }

    #[test]
    fn fence_and_rally_lists_are_empty() {
        let mut m = Missions::default();
        m.handle(
            0,
            GCS,
            &MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
                mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
                ..Default::default()
            }),
        );
        match &drain(&mut m)[..] {
            [MavMessage::MISSION_COUNT(c)] => assert_eq!(
                (c.count, c.mission_type),
                (0, MavMissionType::MAV_MISSION_TYPE_FENCE)
            ),
            o => panic!("{o:?}"),
        }
    }
}
