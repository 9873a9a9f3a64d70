//! The MAVLink FTP server fed arbitrary request payloads and clock jumps.
//! Invariants: never more than MAX_SESSIONS sessions; every reply echoes
//! the request's session and opcode, is an ACK or a NAK, carries no more
//! data than a packet holds, and a NAK carries a known error code.
#![no_main]
use libfuzzer_sys::fuzz_target;
use swarmgate::mav::ftp::{Entry, Files, FtpServer, MAX_DATA, MAX_SESSIONS, PAYLOAD};

struct Fs;
impl Files for Fs {
    fn read(&self, path: &str) -> Option<Vec<u8>> {
        match path {
            "big" => Some(vec![7; 5000]),
            "small" => Some(vec![1, 2, 3]),
            "empty" => Some(vec![]),
            _ => None,
        }
    }
    fn list(&self, path: &str) -> Option<Vec<Entry>> {
        path.is_empty().then(|| {
            (0..40)
                .map(|i| Entry::File(format!("file-with-a-long-name-{i}"), i))
                .collect()
        })
    }
}

fuzz_target!(|data: &[u8]| {
    let mut s = FtpServer::default();
    let mut now = 0u64;
    for chunk in data.chunks(24) {
        let mut req = [0u8; PAYLOAD];
        let n = chunk.len().min(PAYLOAD);
        req[..n].copy_from_slice(&chunk[..n]);
        // Steer a few bytes towards real paths so opens and reads happen.
        if chunk.len() > 21 && chunk[20] % 2 == 0 {
            let name: &[u8] = [b"big" as &[u8], b"small", b"empty", b""][chunk[21] as usize % 4];
            req[12..12 + name.len()].copy_from_slice(name);
            req[4] = name.len() as u8;
        }
        now += u64::from(chunk[0] % 8) * 1_500_000;
        for r in s.handle(now, &req, &Fs) {
            assert_eq!(r[2], req[2], "session echoed");
            assert_eq!(r[5], req[3], "request opcode echoed");
            assert!(r[3] == 128 || r[3] == 129, "ACK or NAK");
            assert!(r[4] as usize <= MAX_DATA);
            if r[3] == 129 {
                assert!(matches!(r[12], 1 | 3 | 4 | 5 | 6 | 7 | 9 | 10), "error {}", r[12]);
            }
        }
        assert!(s.open_sessions() <= MAX_SESSIONS);
    }
});
