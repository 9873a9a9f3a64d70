//! The MAVLink FTP server of one vehicle (<https://mavlink.io/en/services/ftp.html>),
//! sans-IO: a request payload and the time in, reply payloads out. The
//! files are virtual and read-only (a [`Files`] answers for them): an
//! ArduPilot-flavour vehicle serves its parameters as `@PARAM/param.pck`,
//! the packed file MAVProxy, QGroundControl and pymavlink's `mavftp`
//! download instead of PARAM_REQUEST_LIST.
//!
//! Every request is idempotent, which is what makes the server correct
//! under loss and reordering: clients retry with a new sequence number
//! (pymavlink and MAVProxy resend an open on a fresh session, re-read gaps
//! with ReadFile at their offsets), so a request repeated because its reply
//! was lost gets the same answer again. Memory is bounded: at most
//! [`MAX_SESSIONS`] sessions, each holding one file of at most
//! [`MAX_FILE`] bytes, and a session idle for [`SESSION_IDLE_US`] is closed.

/// Payload of FILE_TRANSFER_PROTOCOL.
pub const PAYLOAD: usize = 251;
const HEADER: usize = 12;
/// Data bytes per packet.
pub const MAX_DATA: usize = PAYLOAD - HEADER;
/// Sessions open at once per vehicle.
pub const MAX_SESSIONS: usize = 4;
/// A session without a request for this long is closed.
pub const SESSION_IDLE_US: u64 = 10_000_000;
/// Largest file a session holds.
pub const MAX_FILE: usize = 1 << 20;
/// Packets per burst read (then the client asks for the next burst).
pub const BURST_PACKETS: usize = 32;

/// Opcodes.
mod op {
    pub const NONE: u8 = 0;
    pub const TERMINATE_SESSION: u8 = 1;
    pub const RESET_SESSIONS: u8 = 2;
    pub const LIST_DIRECTORY: u8 = 3;
    pub const OPEN_FILE_RO: u8 = 4;
    pub const READ_FILE: u8 = 5;
    pub const CREATE_FILE: u8 = 6;
    pub const WRITE_FILE: u8 = 7;
    pub const REMOVE_FILE: u8 = 8;
    pub const CREATE_DIRECTORY: u8 = 9;
    pub const REMOVE_DIRECTORY: u8 = 10;
    pub const OPEN_FILE_WO: u8 = 11;
    pub const TRUNCATE_FILE: u8 = 12;
    pub const RENAME: u8 = 13;
    pub const BURST_READ_FILE: u8 = 15;
    pub const ACK: u8 = 128;
    pub const NAK: u8 = 129;
}

/// NAK error codes (the first data byte of a NAK).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum FtpError {
    Fail = 1,
    InvalidDataSize = 3,
    InvalidSession = 4,
    NoSessionsAvailable = 5,
    EndOfFile = 6,
    UnknownCommand = 7,
    FileProtected = 9,
    FileNotFound = 10,
}

/// One directory entry.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Entry {
    Dir(String),
    File(String, usize),
}

/// The read-only files a vehicle serves.
pub trait Files {
    /// The contents of `path` (without the leading slash, query included,
    /// e.g. `@PARAM/param.pck?withdefaults=1`).
    fn read(&self, path: &str) -> Option<Vec<u8>>;
    /// The entries of directory `path` ("" is the root).
    fn list(&self, path: &str) -> Option<Vec<Entry>>;
}

struct Session {
    id: u8,
    path: String,
    data: Vec<u8>,
    last_us: u64,
}

/// What the server has counted, for the vehicle's statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FtpStats {
    pub requests: u64,
    pub naks: u64,
    pub opened: u64,
}

#[derive(Default)]
pub struct FtpServer {
    sessions: Vec<Session>,
    pub stats: FtpStats,
}

/// The header fields of a request.
#[derive(Debug, Clone, Copy)]
struct Header {
    seq: u16,
    session: u8,
    opcode: u8,
    size: u8,
    offset: u32,
}

fn header(p: &[u8; PAYLOAD]) -> Header {
    Header {
        seq: u16::from_le_bytes([p[0], p[1]]),
        session: p[2],
        opcode: p[3],
        size: p[4],
        offset: u32::from_le_bytes([p[8], p[9], p[10], p[11]]),
    }
}

fn reply(h: &Header, opcode: u8, offset: u32, data: &[u8], burst_complete: bool) -> [u8; PAYLOAD] {
    let mut p = [0u8; PAYLOAD];
    p[0..2].copy_from_slice(&h.seq.wrapping_add(1).to_le_bytes());
    p[2] = h.session;
    p[3] = opcode;
    p[4] = data.len() as u8;
    p[5] = h.opcode;
    p[6] = u8::from(burst_complete);
    p[8..12].copy_from_slice(&offset.to_le_bytes());
    p[HEADER..HEADER + data.len()].copy_from_slice(data);
    p
}

fn nak(h: &Header, e: FtpError) -> [u8; PAYLOAD] {
    reply(h, op::NAK, h.offset, &[e as u8], false)
}

/// Data bytes a read asks for: its size, or a full packet for size 0.
fn packet_size(h: &Header) -> usize {
    match h.size as usize {
        0 => MAX_DATA,
        n => n.min(MAX_DATA),
    }
}

/// A path as clients send it: NUL-terminated or not, a leading slash or not.
fn path_of(p: &[u8; PAYLOAD], h: &Header) -> Option<String> {
    let raw = &p[HEADER..HEADER + (h.size as usize).min(MAX_DATA)];
    let raw = raw.split(|b| *b == 0).next().unwrap_or(&[]);
    let s = std::str::from_utf8(raw).ok()?;
    Some(s.trim_start_matches('/').trim_end_matches('/').to_string())
}

impl FtpServer {
    pub fn open_sessions(&self) -> usize {
        self.sessions.len()
    }

    /// Answers one request payload at time `now_us`.
    pub fn handle(
        &mut self,
        now_us: u64,
        p: &[u8; PAYLOAD],
        files: &dyn Files,
    ) -> Vec<[u8; PAYLOAD]> {
        self.stats.requests += 1;
        self.sessions
            .retain(|s| now_us.saturating_sub(s.last_us) < SESSION_IDLE_US);
        let h = header(p);
        let out = self.answer(now_us, p, &h, files);
        self.stats.naks += out.iter().filter(|r| r[3] == op::NAK).count() as u64;
        out
    }

    fn session(&mut self, h: &Header, now_us: u64) -> Option<&mut Session> {
        let s = self.sessions.iter_mut().find(|s| s.id == h.session)?;
        s.last_us = now_us;
        Some(s)
    }

    fn answer(
        &mut self,
        now_us: u64,
        p: &[u8; PAYLOAD],
        h: &Header,
        files: &dyn Files,
    ) -> Vec<[u8; PAYLOAD]> {
        match h.opcode {
            op::NONE => vec![reply(h, op::ACK, 0, &[], false)],
            op::TERMINATE_SESSION => {
                let before = self.sessions.len();
                self.sessions.retain(|s| s.id != h.session);
                if self.sessions.len() < before {
                    vec![reply(h, op::ACK, 0, &[], false)]
                } else {
                    vec![nak(h, FtpError::InvalidSession)]
                }
            }
            op::RESET_SESSIONS => {
                self.sessions.clear();
                vec![reply(h, op::ACK, 0, &[], false)]
            }
            op::LIST_DIRECTORY => vec![self.list(p, h, files)],
            op::OPEN_FILE_RO => vec![self.open(now_us, p, h, files)],
            op::READ_FILE => vec![self.read(now_us, h)],
            op::BURST_READ_FILE => self.burst(now_us, h),
            op::CREATE_FILE
            | op::WRITE_FILE
            | op::REMOVE_FILE
            | op::CREATE_DIRECTORY
            | op::REMOVE_DIRECTORY
            | op::OPEN_FILE_WO
            | op::TRUNCATE_FILE
            | op::RENAME => vec![nak(h, FtpError::FileProtected)],
            _ => vec![nak(h, FtpError::UnknownCommand)],
        }
    }

    fn list(&self, p: &[u8; PAYLOAD], h: &Header, files: &dyn Files) -> [u8; PAYLOAD] {
        let Some(path) = path_of(p, h) else {
            return nak(h, FtpError::FileNotFound);
        };
        let Some(entries) = files.list(&path) else {
            return nak(h, FtpError::FileNotFound);
        };
        let first = h.offset as usize;
        if first >= entries.len() {
            return nak(h, FtpError::EndOfFile);
        }
        let mut data = Vec::new();
        for e in &entries[first..] {
            let text = match e {
                Entry::Dir(n) => format!("D{n}"),
                Entry::File(n, size) => format!("F{n}\t{size}"),
            };
            if data.len() + text.len() + 1 > MAX_DATA {
                break;
            }
            data.extend_from_slice(text.as_bytes());
            data.push(0);
        }
        reply(h, op::ACK, h.offset, &data, false)
    }

    fn open(
        &mut self,
        now_us: u64,
        p: &[u8; PAYLOAD],
        h: &Header,
        files: &dyn Files,
    ) -> [u8; PAYLOAD] {
        let Some(path) = path_of(p, h).filter(|s| !s.is_empty()) else {
            return nak(h, FtpError::InvalidDataSize);
        };
        // The same open again (its ACK was lost): the same answer.
        if let Some(s) = self.session(h, now_us) {
            if s.path == path {
                let len = (s.data.len() as u32).to_le_bytes();
                return reply(h, op::ACK, 0, &len, false);
            }
            return nak(h, FtpError::Fail);
        }
        if self.sessions.len() >= MAX_SESSIONS {
            return nak(h, FtpError::NoSessionsAvailable);
        }
        let Some(data) = files.read(&path) else {
            return nak(h, FtpError::FileNotFound);
        };
        if data.len() > MAX_FILE {
            return nak(h, FtpError::Fail);
        }
        let len = (data.len() as u32).to_le_bytes();
        self.sessions.push(Session {
            id: h.session,
            path,
            data,
            last_us: now_us,
        });
        self.stats.opened += 1;
        reply(h, op::ACK, 0, &len, false)
    }

    /// The chunk of the open file at the request's offset, or the NAK.
    fn chunk(&mut self, now_us: u64, h: &Header, offset: usize) -> Result<Vec<u8>, FtpError> {
        let want = packet_size(h);
        let s = self.session(h, now_us).ok_or(FtpError::InvalidSession)?;
        if offset >= s.data.len() {
            return Err(FtpError::EndOfFile);
        }
        let end = (offset + want).min(s.data.len());
        Ok(s.data[offset..end].to_vec())
    }

    fn read(&mut self, now_us: u64, h: &Header) -> [u8; PAYLOAD] {
        match self.chunk(now_us, h, h.offset as usize) {
            Ok(d) => reply(h, op::ACK, h.offset, &d, false),
            Err(e) => nak(h, e),
        }
    }

    /// Up to [`BURST_PACKETS`] packets from the offset; the last one says
    /// the burst is complete (a short one: the end of the file). A burst
    /// that starts at or reaches the end exactly ends with NAK EndOfFile.
    fn burst(&mut self, now_us: u64, h: &Header) -> Vec<[u8; PAYLOAD]> {
        let mut out = Vec::new();
        let mut offset = h.offset as usize;
        for i in 0..BURST_PACKETS {
            match self.chunk(now_us, h, offset) {
                Ok(d) => {
                    let n = d.len();
                    let last = i + 1 == BURST_PACKETS || n < packet_size(h);
                    out.push(reply(h, op::ACK, offset as u32, &d, last));
                    offset += n;
                    if last {
                        break;
                    }
                }
                Err(e) => {
                    out.push(reply(h, op::NAK, offset as u32, &[e as u8], true));
                    break;
                }
            }
        }
        out
    }
}

/// The parameters as ArduPilot's `@PARAM/param.pck`: a header (magic
/// 0x671b, or 0x671c with defaults; the count twice), then per parameter
/// one byte of type (low nibble: 1 int8, 2 int16, 3 int32, 4 float) and
/// flags (high nibble; bit 0: a default follows the value), one byte of
/// name lengths (high nibble: new characters - 1; low nibble: characters in
/// common with the previous name), the new characters, the value and, when
/// flagged, the default. Parameters are in name order so neighbours share
/// prefixes.
pub struct PackedParam<'a> {
    pub name: &'a str,
    /// 1 int8, 2 int16, 3 int32, 4 float.
    pub kind: u8,
    pub value: f64,
    pub default: f64,
}

pub fn param_pck(params: &[PackedParam<'_>], with_defaults: bool) -> Vec<u8> {
    let magic: u16 = if with_defaults { 0x671c } else { 0x671b };
    let n = params.len() as u16;
    let mut out = Vec::with_capacity(6 + params.len() * 16);
    out.extend_from_slice(&magic.to_le_bytes());
    out.extend_from_slice(&n.to_le_bytes());
    out.extend_from_slice(&n.to_le_bytes());
    let mut last: &[u8] = &[];
    for p in params {
        let name = &p.name.as_bytes()[..p.name.len().min(16)];
        let common = name
            .iter()
            .zip(last)
            .take_while(|(a, b)| a == b)
            .count()
            .min(15)
            .min(name.len() - 1);
        let new = &name[common..];
        let has_default = with_defaults && p.value != p.default;
        out.push(p.kind | if has_default { 0x10 } else { 0 });
        out.push((((new.len() - 1) as u8) << 4) | common as u8);
        out.extend_from_slice(new);
        encode(&mut out, p.kind, p.value);
        if has_default {
            encode(&mut out, p.kind, p.default);
        }
        last = name;
    }
    out
}

fn encode(out: &mut Vec<u8>, kind: u8, v: f64) {
    match kind {
        1 => out.push(v as i8 as u8),
        2 => out.extend_from_slice(&(v as i16).to_le_bytes()),
        3 => out.extend_from_slice(&(v as i32).to_le_bytes()),
        _ => out.extend_from_slice(&(v as f32).to_le_bytes()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Two;
    impl Files for Two {
        fn read(&self, path: &str) -> Option<Vec<u8>> {
            match path {
                "a.bin" => Some((0..=255u8).cycle().take(1000).collect()),
                "empty" => Some(vec![]),
                _ => None,
            }
        }
        fn list(&self, path: &str) -> Option<Vec<Entry>> {
            (path.is_empty()).then(|| {
                vec![
                    Entry::Dir("@PARAM".into()),
                    Entry::File("a.bin".into(), 1000),
                    Entry::File("empty".into(), 0),
                ]
            })
        }
    }

    fn req(seq: u16, session: u8, opcode: u8, offset: u32, data: &[u8], size: u8) -> [u8; PAYLOAD] {
        let mut p = [0u8; PAYLOAD];
        p[0..2].copy_from_slice(&seq.to_le_bytes());
        p[2] = session;
        p[3] = opcode;
        p[4] = size;
        p[8..12].copy_from_slice(&offset.to_le_bytes());
        p[HEADER..HEADER + data.len()].copy_from_slice(data);
        p
    }

    fn path(seq: u16, session: u8, opcode: u8, path: &str) -> [u8; PAYLOAD] {
        req(seq, session, opcode, 0, path.as_bytes(), path.len() as u8)
    }

    fn data(r: &[u8; PAYLOAD]) -> &[u8] {
        &r[HEADER..HEADER + r[4] as usize]
    }

    #[test]
    fn open_burst_read_and_terminate_return_the_file() {
        let mut s = FtpServer::default();
        let r = s.handle(0, &path(7, 3, op::OPEN_FILE_RO, "/a.bin"), &Two);
        assert_eq!((r[0][3], r[0][5], r[0][2]), (op::ACK, op::OPEN_FILE_RO, 3));
        assert_eq!(u16::from_le_bytes([r[0][0], r[0][1]]), 8, "seq + 1");
        assert_eq!(data(&r[0]), &1000u32.to_le_bytes());
        let r = s.handle(1, &req(8, 3, op::BURST_READ_FILE, 0, &[], 80), &Two);
        let mut got = vec![];
        for p in &r {
            assert_eq!(p[3], op::ACK);
            assert_eq!(
                u32::from_le_bytes([p[8], p[9], p[10], p[11]]) as usize,
                got.len()
            );
            got.extend_from_slice(data(p));
        }
        assert_eq!(r.last().unwrap()[6], 1, "burst complete");
        assert_eq!(got, Two.read("a.bin").unwrap());
        // Past the end: EOF; a gap re-read anywhere: that chunk.
        let r = s.handle(2, &req(9, 3, op::READ_FILE, 1000, &[], 80), &Two);
        assert_eq!(
            (r[0][3], data(&r[0])),
            (op::NAK, &[FtpError::EndOfFile as u8][..])
        );
        let r = s.handle(2, &req(10, 3, op::READ_FILE, 160, &[], 80), &Two);
        assert_eq!(data(&r[0]), &got[160..240]);
        let r = s.handle(3, &req(11, 3, op::TERMINATE_SESSION, 0, &[], 0), &Two);
        assert_eq!(r[0][3], op::ACK);
        let r = s.handle(3, &req(12, 3, op::READ_FILE, 0, &[], 80), &Two);
        assert_eq!(data(&r[0]), &[FtpError::InvalidSession as u8]);
    }

    #[test]
    fn a_burst_that_ends_on_a_packet_boundary_ends_with_eof() {
        let mut s = FtpServer::default();
        s.handle(0, &path(0, 0, op::OPEN_FILE_RO, "a.bin"), &Two);
        // 1000 = 5 x 200: five full packets, then NAK EOF at 1000
        let r = s.handle(0, &req(1, 0, op::BURST_READ_FILE, 0, &[], 200), &Two);
        assert_eq!(r.len(), 6);
        assert!(r[..5]
            .iter()
            .all(|p| p[3] == op::ACK && p[4] == 200 && p[6] == 0));
        let end = &r[5];
        assert_eq!(
            (end[3], end[6], data(end)),
            (op::NAK, 1, &[FtpError::EndOfFile as u8][..])
        );
        assert_eq!(u32::from_le_bytes([end[8], end[9], end[10], end[11]]), 1000);
        // Size 0 means as much as fits: 239-byte packets, the last short.
        let r = s.handle(0, &req(2, 0, op::BURST_READ_FILE, 0, &[], 0), &Two);
        assert_eq!(
            r.iter().map(|p| p[4] as usize).collect::<Vec<_>>(),
            vec![239, 239, 239, 239, 44]
        );
    }

    #[test]
    fn listing_pages_by_entry_index_and_ends_with_eof() {
        let mut s = FtpServer::default();
        let r = s.handle(0, &path(0, 0, op::LIST_DIRECTORY, "/"), &Two);
        assert_eq!(data(&r[0]), b"D@PARAM\0Fa.bin\t1000\0Fempty\t0\0");
        let r = s.handle(0, &req(1, 0, op::LIST_DIRECTORY, 3, b"/", 1), &Two);
        assert_eq!(data(&r[0]), &[FtpError::EndOfFile as u8]);
        let r = s.handle(0, &path(2, 0, op::LIST_DIRECTORY, "nowhere"), &Two);
        assert_eq!(data(&r[0]), &[FtpError::FileNotFound as u8]);
    }

    #[test]
    fn a_repeated_open_gets_the_same_answer_and_a_flood_is_bounded() {
        let mut s = FtpServer::default();
        let a = s.handle(0, &path(0, 1, op::OPEN_FILE_RO, "a.bin"), &Two);
        let b = s.handle(0, &path(5, 1, op::OPEN_FILE_RO, "a.bin"), &Two);
        assert_eq!(data(&a[0]), data(&b[0]));
        assert_eq!(s.open_sessions(), 1);
        for k in 2..200u8 {
            s.handle(0, &path(0, k, op::OPEN_FILE_RO, "a.bin"), &Two);
        }
        assert_eq!(s.open_sessions(), MAX_SESSIONS);
        let r = s.handle(0, &path(0, 250, op::OPEN_FILE_RO, "a.bin"), &Two);
        assert_eq!(data(&r[0]), &[FtpError::NoSessionsAvailable as u8]);
        // Idle sessions expire; reset closes them all.
        s.handle(
            SESSION_IDLE_US + 1,
            &path(0, 9, op::OPEN_FILE_RO, "a.bin"),
            &Two,
        );
        assert_eq!(s.open_sessions(), 1);
        s.handle(
            SESSION_IDLE_US + 1,
            &req(0, 0, op::RESET_SESSIONS, 0, &[], 0),
            &Two,
        );
        assert_eq!(s.open_sessions(), 0);
    }

    #[test]
    fn everything_else_gets_the_right_nak() {
        let mut s = FtpServer::default();
        let code = |s: &mut FtpServer, p: [u8; PAYLOAD]| data(&s.handle(0, &p, &Two)[0])[0];
        assert_eq!(
            code(&mut s, path(0, 0, op::OPEN_FILE_RO, "missing")),
            FtpError::FileNotFound as u8
        );
        assert_eq!(
            code(&mut s, path(0, 0, op::OPEN_FILE_RO, "")),
            FtpError::InvalidDataSize as u8
        );
        assert_eq!(
            code(&mut s, path(0, 0, op::CREATE_FILE, "x")),
            FtpError::FileProtected as u8
        );
        assert_eq!(
            code(&mut s, path(0, 0, op::REMOVE_FILE, "a.bin")),
            FtpError::FileProtected as u8
        );
        assert_eq!(
            code(&mut s, req(0, 0, 14, 0, b"a.bin", 5)),
            FtpError::UnknownCommand as u8
        );
        assert_eq!(
            code(&mut s, req(0, 0, 77, 0, &[], 0)),
            FtpError::UnknownCommand as u8
        );
        assert_eq!(
            code(&mut s, req(0, 0, op::TERMINATE_SESSION, 0, &[], 0)),
            FtpError::InvalidSession as u8
        );
        assert_eq!(
            code(&mut s, req(0, 0, op::BURST_READ_FILE, 0, &[], 0)),
            FtpError::InvalidSession as u8
        );
        // A size byte larger than the payload is clipped, never read past it.
        let r = s.handle(0, &req(0, 0, op::OPEN_FILE_RO, 0, b"a.bin", 255), &Two);
        assert_eq!(r[0][3], op::ACK);
    }

    #[test]
    fn param_pck_packs_names_against_their_neighbour() {
        let ps = [
            PackedParam {
                name: "FENCE_ENABLE",
                kind: 3,
                value: 1.0,
                default: 0.0,
            },
            PackedParam {
                name: "FENCE_RADIUS",
                kind: 4,
                value: 300.0,
                default: 300.0,
            },
        ];
        let b = param_pck(&ps, true);
        assert_eq!(&b[0..6], &[0x1c, 0x67, 2, 0, 2, 0]);
        // FENCE_ENABLE: int32 with a default, 12 new characters, none in common
        assert_eq!(b[6], 0x13);
        assert_eq!(b[7], 11 << 4);
        assert_eq!(&b[8..20], b"FENCE_ENABLE");
        assert_eq!(&b[20..24], &1i32.to_le_bytes());
        assert_eq!(&b[24..28], &0i32.to_le_bytes());
        // FENCE_RADIUS: float at its default, "RADIUS" new, 6 in common
        assert_eq!(b[28], 0x04);
        assert_eq!(b[29], (5 << 4) | 6);
        assert_eq!(&b[30..36], b"RADIUS");
        assert_eq!(&b[36..40], &300f32.to_le_bytes());
        assert_eq!(b.len(), 40);
        assert_eq!(&param_pck(&ps, false)[0..2], &[0x1b, 0x67]);
    }
}
