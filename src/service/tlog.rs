//! `.tlog` files as MAVProxy and QGroundControl write them (and
//! pymavlink's mavlogdump reads): for each packet, 8 bytes of big-endian
//! microseconds since the Unix epoch, then the raw MAVLink packet.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::Context;

pub struct Tlog {
    w: BufWriter<File>,
    pub packets: u64,
}

impl Tlog {
    pub fn create(path: &Path) -> anyhow::Result<Tlog> {
        let f =
            File::create(path).with_context(|| format!("cannot create tlog {}", path.display()))?;
        Ok(Tlog {
            w: BufWriter::with_capacity(1 << 16, f),
            packets: 0,
        })
    }

    /// Appends one packet stamped with the wall clock (the service, not
    /// the simulation, owns wall time).
    pub fn write(&mut self, packet: &[u8]) -> anyhow::Result<()> {
        let t = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0);
        self.w.write_all(&t.to_be_bytes())?;
        self.w.write_all(packet)?;
        self.packets += 1;
        Ok(())
    }

    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.w.flush()?;
        self.w.get_ref().sync_data()?;
        Ok(())
    }
}
