//! Bytes -> frames -> typed messages, and back.
//!
//! The `mavlink` crate supplies the message definitions, CRC extras and
//! payload (de)serialisation; the framing is ours because a datagram must be
//! parsed on its own: garbage must not swallow the next datagram, and a
//! bogus length byte must not hide the valid frames after it. So the scanner
//! tries every start byte, accepts a frame only when its CRC checks, and on
//! any failure moves one byte on (not `len` bytes on).

use ::mavlink::dialects::common::MavMessage;
use ::mavlink::{calculate_crc, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};

/// MAVLink 2 start byte.
pub const STX_V2: u8 = 0xFD;
/// MAVLink 1 start byte.
pub const STX_V1: u8 = 0xFE;
/// Incompatibility flag: the frame carries a 13-byte signature.
pub const IFLAG_SIGNED: u8 = 0x01;
/// Longest frame (MAVLink 2, 255-byte payload, signed).
pub const MAX_FRAME: usize = 10 + 255 + 2 + 13;

/// One frame as it arrived: the raw bytes (forwarded unchanged, so
/// signatures stay valid) and what its header says.
#[derive(Debug, Clone, PartialEq)]
pub struct RawFrame {
    pub version: MavlinkVersion,
    pub sysid: u8,
    pub compid: u8,
    pub seq: u8,
    pub msgid: u32,
    pub signed: bool,
    /// The whole frame, start byte to checksum (and signature).
    pub bytes: Vec<u8>,
}

impl RawFrame {
    /// The payload as sent (MAVLink 2 trims trailing zeros).
    pub fn payload(&self) -> &[u8] {
        let (hdr, len) = match self.version {
            MavlinkVersion::V2 => (10, self.bytes[1] as usize),
            MavlinkVersion::V1 => (6, self.bytes[1] as usize),
        };
        &self.bytes[hdr..hdr + len]
    }

    /// Typed message. A payload the dialect rejects (an enum value it does
    /// not know, such as a new MAV_CMD) comes back as the error, so the
    /// protocol machines can still answer it from the raw payload.
    pub fn decode(&self) -> Result<MavMessage, ::mavlink::error::ParserError> {
        MavMessage::parse(self.version, self.msgid, self.payload())
    }

    pub fn header(&self) -> MavHeader {
        MavHeader {
            system_id: self.sysid as u32,
            component_id: self.compid,
            sequence: self.seq,
        }
    }

    /// Target system and component, read from the payload without a full
    /// decode (routers must route frames whose enums they cannot decode).
    pub fn target(&self) -> (Option<u8>, Option<u8>) {
        match self.decode() {
            Ok(m) => (m.target_system_id(), m.target_component_id()),
            Err(_) => raw_target(self.msgid, self.payload()),
        }
    }
}

/// Targets of the messages a vehicle may fail to decode because of an
/// unknown enum value: COMMAND_LONG/INT and the mission items. Offsets are
/// those of the wire layout (fields sorted by size); a trimmed payload reads
/// as zeros, as MAVLink 2 specifies.
pub fn raw_target(msgid: u32, payload: &[u8]) -> (Option<u8>, Option<u8>) {
    let at = |i: usize| payload.get(i).copied().unwrap_or(0);
    match msgid {
        // COMMAND_INT (75) and COMMAND_LONG (76): command u16 at 28, targets at 30, 31.
        75 | 76 => (Some(at(30)), Some(at(31))),
        // MISSION_ITEM (39) and MISSION_ITEM_INT (73): seq 28, command 30, targets 32, 33.
        39 | 73 => (Some(at(32)), Some(at(33))),
        _ => (None, None),
    }
}

/// Reads a little-endian u16 from a possibly trimmed payload.
pub fn raw_u16(payload: &[u8], at: usize) -> u16 {
    let b = |i: usize| payload.get(i).copied().unwrap_or(0);
    u16::from_le_bytes([b(at), b(at + 1)])
}

/// Why bytes were dropped.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct ParseStats {
    pub frames: u64,
    /// Start byte found, checksum wrong.
    pub crc_errors: u64,
    /// Start byte found, frame runs past the end of the datagram.
    pub truncated: u64,
    /// Checksum cannot be checked: message id not in the dialect.
    pub unknown_ids: u64,
    /// Incompatibility flags we do not implement.
    pub bad_flags: u64,
    /// Bytes skipped outside any frame.
    pub junk_bytes: u64,
    /// Refused by the endpoint's signing policy (MAVLink 2 signing).
    pub unsigned_rejected: u64,
    pub bad_signature: u64,
    /// Replayed (timestamp not newer than its stream's) or stale.
    pub replayed: u64,
}

impl ParseStats {
    pub fn add(&mut self, o: &ParseStats) {
        self.frames += o.frames;
        self.crc_errors += o.crc_errors;
        self.truncated += o.truncated;
        self.unknown_ids += o.unknown_ids;
        self.bad_flags += o.bad_flags;
        self.junk_bytes += o.junk_bytes;
        self.unsigned_rejected += o.unsigned_rejected;
        self.bad_signature += o.bad_signature;
        self.replayed += o.replayed;
    }
    /// Frames or frame candidates that were dropped.
    pub fn dropped(&self) -> u64 {
        self.crc_errors
            + self.truncated
            + self.unknown_ids
            + self.bad_flags
            + self.unsigned_rejected
            + self.bad_signature
            + self.replayed
    }
}

/// Outcome of trying a frame at one offset.
enum Try {
    Frame(RawFrame, usize),
    /// Not enough bytes yet (stream) / truncated (datagram).
    Short,
    Bad,
}

pub fn extra_crc(msgid: u32) -> Option<u8> {
    // The generated dialect answers 0 for unknown ids; 0 is also a real CRC
    // extra for no message in `common` that has id != 0, so use the id table.
    MavMessage::default_message_from_id(msgid).map(|_| MavMessage::extra_crc(msgid))
}

fn try_at(buf: &[u8], stats: &mut ParseStats) -> Try {
    match buf[0] {
        STX_V2 => {
            if buf.len() < 12 {
                return Try::Short;
            }
            let len = buf[1] as usize;
            let iflags = buf[2];
            if iflags & !IFLAG_SIGNED != 0 {
                stats.bad_flags += 1;
                return Try::Bad;
            }
            let signed = iflags & IFLAG_SIGNED != 0;
            let total = 10 + len + 2 + if signed { 13 } else { 0 };
            if buf.len() < total {
                return Try::Short;
            }
            let msgid = u32::from_le_bytes([buf[7], buf[8], buf[9], 0]);
            let Some(extra) = extra_crc(msgid) else {
                stats.unknown_ids += 1;
                return Try::Bad;
            };
            let crc = u16::from_le_bytes([buf[10 + len], buf[11 + len]]);
            if calculate_crc(&buf[1..10 + len], extra) != crc {
                stats.crc_errors += 1;
                return Try::Bad;
            }
            Try::Frame(
                RawFrame {
                    version: MavlinkVersion::V2,
                    sysid: buf[5],
                    compid: buf[6],
                    seq: buf[4],
                    msgid,
                    signed,
                    bytes: buf[..total].to_vec(),
                },
                total,
            )
        }
        STX_V1 => {
            if buf.len() < 8 {
                return Try::Short;
            }
            let len = buf[1] as usize;
            let total = 6 + len + 2;
            if buf.len() < total {
                return Try::Short;
            }
            let msgid = buf[5] as u32;
            let Some(extra) = extra_crc(msgid) else {
                stats.unknown_ids += 1;
                return Try::Bad;
            };
            let crc = u16::from_le_bytes([buf[6 + len], buf[7 + len]]);
            if calculate_crc(&buf[1..6 + len], extra) != crc {
                stats.crc_errors += 1;
                return Try::Bad;
            }
            Try::Frame(
                RawFrame {
                    version: MavlinkVersion::V1,
                    sysid: buf[3],
                    compid: buf[4],
                    seq: buf[2],
                    msgid,
                    signed: false,
                    bytes: buf[..total].to_vec(),
                },
                total,
            )
        }
        _ => Try::Bad,
    }
}

/// The largest datagram `pack_datagrams` builds: an Ethernet MTU less the
/// IPv4 and UDP headers, so a packed datagram is never fragmented.
pub const MAX_PACKED_DATAGRAM: usize = 1472;

/// One datagram `pack_datagrams` built.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packed<A> {
    pub to: A,
    pub bytes: Vec<u8>,
    /// How many frames it carries (what its loss would cost).
    pub frames: u64,
}

/// Frames bound for one address each, packed into as few datagrams as the
/// size cap allows. Each address's frames keep their order, a frame is
/// never split (one larger than the cap goes out alone), and the datagrams
/// of an address come out in the order their first frames were given.
/// Receivers already parse every frame of a datagram (`parse_datagram`,
/// pymavlink, MAVSDK, QGroundControl); it is what ArduPilot's UDP links
/// do, and it saves one system call per frame.
pub fn pack_datagrams<A: Copy + PartialEq>(frames: &[(A, &[u8])], cap: usize) -> Vec<Packed<A>> {
    let mut out: Vec<Packed<A>> = Vec::new();
    // The datagram each address is still filling, as an index into `out`.
    let mut open: Vec<(A, usize)> = Vec::new();
    for &(to, bytes) in frames {
        let slot = open.iter().position(|(a, _)| *a == to);
        match slot {
            Some(j) if out[open[j].1].bytes.len() + bytes.len() <= cap => {
                let d = &mut out[open[j].1];
                d.bytes.extend_from_slice(bytes);
                d.frames += 1;
            }
            _ => {
                out.push(Packed {
                    to,
                    bytes: bytes.to_vec(),
                    frames: 1,
                });
                let i = out.len() - 1;
                match slot {
                    Some(j) => open[j].1 = i,
                    None => open.push((to, i)),
                }
            }
        }
    }
    out
}

/// Every valid frame in one datagram. Nothing carries over to the next
/// datagram: a frame never spans datagrams.
pub fn parse_datagram(buf: &[u8], stats: &mut ParseStats) -> Vec<RawFrame> {
    let mut out = Vec::new();
    let mut p = 0;
    while p < buf.len() {
        if buf[p] != STX_V2 && buf[p] != STX_V1 {
            stats.junk_bytes += 1;
            p += 1;
            continue;
        }
        match try_at(&buf[p..], stats) {
            Try::Frame(f, n) => {
                stats.frames += 1;
                out.push(f);
                p += n;
            }
            Try::Short => {
                stats.truncated += 1;
                p += 1;
            }
            Try::Bad => p += 1,
        }
    }
    out
}

/// Incremental parser for byte streams (TCP): keeps a partial frame until
/// more bytes arrive. "Not enough bytes yet" is a normal outcome.
#[derive(Debug, Default)]
pub struct StreamParser {
    buf: Vec<u8>,
    pub stats: ParseStats,
}

impl StreamParser {
    pub fn push(&mut self, data: &[u8]) -> Vec<RawFrame> {
        self.buf.extend_from_slice(data);
        let mut out = Vec::new();
        let mut p = 0;
        while p < self.buf.len() {
            let b = self.buf[p];
            if b != STX_V2 && b != STX_V1 {
                self.stats.junk_bytes += 1;
                p += 1;
                continue;
            }
            match try_at(&self.buf[p..], &mut self.stats) {
                Try::Frame(f, n) => {
                    self.stats.frames += 1;
                    out.push(f);
                    p += n;
                }
                // Wait for more bytes, unless this candidate can no longer
                // be a frame (a longer-than-maximum wait means junk).
                Try::Short if self.buf.len() - p < MAX_FRAME => break,
                Try::Short | Try::Bad => p += 1,
            }
        }
        self.buf.drain(..p);
        out
    }
}

/// Serialises one message as MAVLink 2 with the given header.
pub fn encode(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, msg);
    raw.raw_bytes().to_vec()
}

/// Serialises and wraps as a [`RawFrame`] (what the router forwards).
pub fn encode_frame(header: MavHeader, msg: &MavMessage) -> RawFrame {
    let bytes = encode(header, msg);
    RawFrame {
        version: MavlinkVersion::V2,
        sysid: header.system_id as u8,
        compid: header.component_id,
        seq: header.sequence,
        msgid: msg.message_id(),
        signed: false,
        bytes,
    }
}

/// Builds a MAVLink 2 frame from a raw payload (for payloads the typed
/// API cannot express, such as an ack for a command id the dialect lacks).
/// Trailing zeros are trimmed as MAVLink 2 requires.
pub fn encode_raw(header: MavHeader, msgid: u32, payload: &[u8]) -> Option<Vec<u8>> {
    let extra = extra_crc(msgid)?;
    let mut len = payload.len().min(255);
    while len > 1 && payload[len - 1] == 0 {
        len -= 1;
    }
    let mut f = Vec::with_capacity(12 + len);
    f.extend_from_slice(&[
        STX_V2,
        len as u8,
        0,
        0,
        header.sequence,
        header.system_id as u8,
        header.component_id,
    ]);
    f.extend_from_slice(&msgid.to_le_bytes()[..3]);
    f.extend_from_slice(&payload[..len]);
    let crc = calculate_crc(&f[1..], extra);
    f.extend_from_slice(&crc.to_le_bytes());
    Some(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::mavlink::dialects::common::*;

    fn hb(sys: u8, seq: u8) -> Vec<u8> {
        encode(
            MavHeader {
                system_id: sys as u32,
                component_id: 1,
                sequence: seq,
            },
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        )
    }

    #[test]
    fn round_trip_and_several_frames_per_datagram() {
        let mut d = hb(1, 7);
        d.extend(hb(2, 8));
        let mut st = ParseStats::default();
        let f = parse_datagram(&d, &mut st);
        assert_eq!(f.len(), 2);
        assert_eq!((f[0].sysid, f[0].seq, f[1].sysid), (1, 7, 2));
        assert!(matches!(f[1].decode().unwrap(), MavMessage::HEARTBEAT(_)));
        assert_eq!(st.dropped(), 0);
    }

    #[test]
    fn bogus_length_does_not_hide_later_frames() {
        // A fake start byte with a huge length, then a real frame.
        let mut d = vec![STX_V2, 250, 0, 0, 0, 9, 9, 0, 0, 0, 1, 2];
        d.extend(hb(3, 1));
        let mut st = ParseStats::default();
        let f = parse_datagram(&d, &mut st);
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].sysid, 3);
        assert!(st.truncated >= 1);
    }

    #[test]
    fn bad_crc_counted_and_dropped() {
        let mut d = hb(1, 0);
        let n = d.len();
        d[n - 1] ^= 0xff;
        let mut st = ParseStats::default();
        assert!(parse_datagram(&d, &mut st).is_empty());
        assert_eq!(st.crc_errors, 1);
    }

    #[test]
    fn stream_parser_accepts_every_chunk_size() {
        let mut all = Vec::new();
        for i in 0..5 {
            all.extend(hb(i + 1, i));
            all.extend([0x00, 0x13, STX_V2]); // junk between frames
        }
        for chunk in 1..all.len() {
            let mut p = StreamParser::default();
            let mut got = Vec::new();
            for c in all.chunks(chunk) {
                got.extend(p.push(c).into_iter().map(|f| f.sysid));
            }
            assert_eq!(got, vec![1, 2, 3, 4, 5], "chunk {chunk}");
        }
    }

    #[test]
    fn unknown_message_ids_are_counted_and_skipped() {
        // A well-formed frame whose id (60123) is in no dialect we know:
        // its CRC cannot be checked, so it is dropped, and the real frame
        // after it still parses.
        let mut d = vec![STX_V2, 2, 0, 0, 0, 9, 1, 0xDB, 0xEA, 0x00, 1, 2, 0x11, 0x22];
        d.extend(hb(4, 0));
        let mut st = ParseStats::default();
        let f = parse_datagram(&d, &mut st);
        assert_eq!(f.len(), 1);
        assert_eq!(f[0].sysid, 4);
        assert_eq!(st.unknown_ids, 1);
    }

    #[test]
    fn v1_frames_parse() {
        let mut raw = ::mavlink::MAVLinkV1MessageRaw::new();
        raw.serialize_message(
            MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: 4,
            },
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        );
        let mut st = ParseStats::default();
        let f = parse_datagram(raw.raw_bytes(), &mut st);
        assert_eq!(f.len(), 1);
        assert_eq!((f[0].version, f[0].sysid), (MavlinkVersion::V1, 255));
    }

    #[test]
    fn raw_encoding_parses_back() {
        let h = MavHeader {
            system_id: 4,
            component_id: 1,
            sequence: 9,
        };
        // COMMAND_ACK for command 60000, result UNSUPPORTED, to 255:190.
        let mut p = [0u8; 10];
        p[0..2].copy_from_slice(&60000u16.to_le_bytes());
        p[2] = 3;
        p[8] = 255;
        p[9] = 190;
        let bytes = encode_raw(h, 77, &p).unwrap();
        let mut st = ParseStats::default();
        let f = parse_datagram(&bytes, &mut st);
        assert_eq!(f.len(), 1, "{st:?}");
        assert_eq!(raw_u16(f[0].payload(), 0), 60000);
        assert_eq!(f[0].payload()[8], 255);
    }

    #[test]
    fn unknown_command_still_yields_targets() {
        // COMMAND_LONG with command id 60000 (no such MAV_CMD).
        let mut payload = [0u8; 33];
        payload[28..30].copy_from_slice(&60000u16.to_le_bytes());
        payload[30] = 4;
        payload[31] = 1;
        assert_eq!(raw_target(76, &payload), (Some(4), Some(1)));
        assert_eq!(raw_u16(&payload, 28), 60000);
    }

    #[test]
    fn packed_datagrams_keep_every_frame_in_order_and_split_none() {
        // Frames of three sizes for two addresses, interleaved.
        let mut frames: Vec<(u8, Vec<u8>)> = Vec::new();
        for i in 0..200u16 {
            let h = MavHeader {
                system_id: 1 + (i % 7) as u32,
                component_id: 1,
                sequence: i as u8,
            };
            let m = match i % 3 {
                0 => MavMessage::HEARTBEAT(Default::default()),
                1 => MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                    text: "a status text of some length".into(),
                    ..Default::default()
                }),
                _ => MavMessage::SYS_STATUS(Default::default()),
            };
            frames.push(((i % 5 == 0) as u8, encode(h, &m)));
        }
        for cap in [0, 60, 300, MAX_PACKED_DATAGRAM] {
            let given: Vec<(u8, &[u8])> = frames.iter().map(|(a, b)| (*a, b.as_slice())).collect();
            let packed = pack_datagrams(&given, cap);
            for to in [0u8, 1] {
                let want: Vec<&[u8]> = given.iter().filter(|f| f.0 == to).map(|f| f.1).collect();
                let mut got: Vec<Vec<u8>> = Vec::new();
                for p in &packed {
                    if p.to != to {
                        continue;
                    }
                    let d = &p.bytes;
                    let mut st = ParseStats::default();
                    let fr = parse_datagram(d, &mut st);
                    assert_eq!(fr.len() as u64, p.frames);
                    assert_eq!(st.dropped(), 0, "clean parse, cap {cap}");
                    // Over the cap only as a lone frame.
                    assert!(
                        d.len() <= cap || fr.len() == 1,
                        "cap {cap}: {} bytes",
                        d.len()
                    );
                    got.extend(fr.iter().map(|f| f.bytes.to_vec()));
                }
                let want: Vec<Vec<u8>> = want.iter().map(|b| b.to_vec()).collect();
                assert_eq!(got, want, "cap {cap}, address {to}");
            }
            if cap == MAX_PACKED_DATAGRAM {
                // Full datagrams: far fewer than one per frame.
                assert!(
                    packed.len() * 10 < frames.len(),
                    "{} datagrams",
                    packed.len()
                );
            }
        }
    }
}
