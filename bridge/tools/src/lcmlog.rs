//! The standard LCM event log (what `lcm-logger` writes and `lcm-logplayer`
//! reads): a reader as an iterator over events and a writer.
//!
//! Per event, big-endian: sync word `0xEDA1DA01` (u32), event number (u64),
//! timestamp (i64, µs since the Unix epoch, when the logger received it),
//! channel length (u32), data length (u32), the channel's bytes, the data's
//! bytes. No file header. Checked against liblcm's `lcm/eventlog.c` and against
//! logs that Debian's `lcm-logger` 1.3.1 writes (`bridge/tests/plot_log.rs`).
//!
//! Why by hand: liblcm's reader (`lcm_eventlog_*`) is C, stops silently (NULL)
//! on a corrupt event, prints to stderr and allocates the declared data length
//! before reading it; the crates.io `lcm` crate binds the transport only and
//! `rust-lcm-codec` is a message codec. The format is five header fields, so a
//! short reader with typed errors beats an FFI for a file format.

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::Path;

/// The sync word that starts every event.
pub const SYNC: u32 = 0xEDA1_DA01;
/// Bytes of the fixed event header (sync, event number, timestamp, two lengths).
pub const HEADER_LEN: usize = 28;
/// liblcm's limit: a channel name is 1..=999 bytes (`eventlog.c`).
pub const MAX_CHANNEL_LEN: u32 = 999;
/// Default largest data length accepted (liblcm accepts up to `i32::MAX`).
pub const DEFAULT_MAX_DATA_LEN: u32 = 64 << 20;

/// One logged message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Event {
    /// Event number (the logger counts from 0).
    pub event_number: u64,
    /// Receive time, µs since the Unix epoch.
    pub timestamp_us: i64,
    pub channel: String,
    pub data: Vec<u8>,
}

/// What was wrong with the log. `offset` is the byte offset of the event's
/// sync word (or of the bytes in question) in the file.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("reading the log: {0}")]
    Io(#[from] io::Error),
    /// The file ends inside an event.
    #[error("truncated event at byte {offset}: needs {needed} bytes, {available} left")]
    Truncated {
        offset: u64,
        needed: u64,
        available: u64,
    },
    /// No sync word where an event should start (strict mode).
    #[error("bad sync word at byte {offset}: {found:#010x} (expected 0xeda1da01)")]
    BadSync { offset: u64, found: u32 },
    /// Channel length 0 or over [`MAX_CHANNEL_LEN`].
    #[error("event at byte {offset}: channel length {len} out of 1..={MAX_CHANNEL_LEN}")]
    ChannelLength { offset: u64, len: u32 },
    /// Data length over the reader's limit.
    #[error("event at byte {offset}: data length {len} over the limit {max}")]
    DataLength { offset: u64, len: u32, max: u32 },
    /// The channel name is not UTF-8.
    #[error("event at byte {offset}: channel name is not UTF-8")]
    ChannelUtf8 { offset: u64 },
    /// The writer was given a channel or data it cannot log.
    #[error("cannot write event: {0}")]
    Write(String),
}

/// Reads events from a log. In strict mode (the default) the first corrupt
/// event ends the iteration with its error; with [`LogReader::resync`] it
/// skips bytes up to the next sync word that starts a valid header (as liblcm
/// does for garbage between events) and counts them in
/// [`LogReader::skipped_bytes`]. A truncated last event is always an error.
pub struct LogReader<R> {
    inner: R,
    /// Bytes read but not consumed: `buf[pos..]`.
    buf: Vec<u8>,
    pos: usize,
    /// File offset of `buf[pos]`.
    offset: u64,
    eof: bool,
    done: bool,
    resync: bool,
    max_data: u32,
    skipped: u64,
    resyncs: u64,
}

impl LogReader<BufReader<File>> {
    /// Open a log file.
    pub fn open(path: &Path) -> Result<Self, LogError> {
        Ok(LogReader::new(BufReader::new(File::open(path)?)))
    }
}

impl<R: Read> LogReader<R> {
    /// A strict reader over `inner`.
    pub fn new(inner: R) -> Self {
        LogReader {
            inner,
            buf: Vec::new(),
            pos: 0,
            offset: 0,
            eof: false,
            done: false,
            resync: false,
            max_data: DEFAULT_MAX_DATA_LEN,
            skipped: 0,
            resyncs: 0,
        }
    }

    /// Skip corrupt bytes instead of stopping (see the type's documentation).
    pub fn resync(mut self, on: bool) -> Self {
        self.resync = on;
        self
    }

    /// Largest data length accepted (default [`DEFAULT_MAX_DATA_LEN`]).
    pub fn max_data_len(mut self, max: u32) -> Self {
        self.max_data = max;
        self
    }

    /// Bytes skipped while resynchronising.
    pub fn skipped_bytes(&self) -> u64 {
        self.skipped
    }

    /// Times the reader had to look for the next sync word.
    pub fn resyncs(&self) -> u64 {
        self.resyncs
    }

    /// Make `n` bytes available at `buf[pos..]` unless the input ends first;
    /// reads in chunks, so a bogus length in a short file allocates no more
    /// than the file holds.
    fn fill(&mut self, n: usize) -> io::Result<()> {
        if self.pos > 0 && self.pos >= self.buf.len() / 2 {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        let mut chunk = [0u8; 8192];
        while self.buf.len() - self.pos < n && !self.eof {
            match self.inner.read(&mut chunk) {
                Ok(0) => self.eof = true,
                Ok(k) => self.buf.extend_from_slice(&chunk[..k]),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    fn available(&self) -> usize {
        self.buf.len() - self.pos
    }

    fn consume(&mut self, n: usize) {
        self.pos += n;
        self.offset += n as u64;
    }

    /// Parse the header at `buf[pos..]` (28 bytes available): the lengths or
    /// what is wrong with it.
    fn header(&self) -> Result<(u64, i64, u32, u32), LogError> {
        let b = &self.buf[self.pos..self.pos + HEADER_LEN];
        let be32 = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        let be64 = |i: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&b[i..i + 8]);
            u64::from_be_bytes(a)
        };
        let offset = self.offset;
        let found = be32(0);
        if found != SYNC {
            return Err(LogError::BadSync { offset, found });
        }
        let (clen, dlen) = (be32(20), be32(24));
        if clen == 0 || clen > MAX_CHANNEL_LEN {
            return Err(LogError::ChannelLength { offset, len: clen });
        }
        if dlen > self.max_data {
            return Err(LogError::DataLength {
                offset,
                len: dlen,
                max: self.max_data,
            });
        }
        Ok((be64(4), be64(12) as i64, clen, dlen))
    }

    fn next_event(&mut self) -> Result<Option<Event>, LogError> {
        loop {
            self.fill(HEADER_LEN)?;
            if self.available() == 0 {
                return Ok(None);
            }
            if self.available() < HEADER_LEN {
                if self.resync && !self.buf[self.pos..].starts_with(&SYNC.to_be_bytes()) {
                    // Trailing garbage without a sync word: nothing to lose.
                    self.skipped += self.available() as u64;
                    let n = self.available();
                    self.consume(n);
                    return Ok(None);
                }
                return Err(LogError::Truncated {
                    offset: self.offset,
                    needed: HEADER_LEN as u64,
                    available: self.available() as u64,
                });
            }
            let (number, ts, clen, dlen) = match self.header() {
                Ok(h) => h,
                Err(e) if !self.resync => return Err(e),
                Err(_) => {
                    self.skip_to_sync()?;
                    continue;
                }
            };
            let total = HEADER_LEN + clen as usize + dlen as usize;
            self.fill(total)?;
            if self.available() < total {
                return Err(LogError::Truncated {
                    offset: self.offset,
                    needed: total as u64,
                    available: self.available() as u64,
                });
            }
            let c0 = self.pos + HEADER_LEN;
            let d0 = c0 + clen as usize;
            let channel = match std::str::from_utf8(&self.buf[c0..d0]) {
                Ok(c) => c.to_string(),
                Err(_) if !self.resync => {
                    return Err(LogError::ChannelUtf8 {
                        offset: self.offset,
                    })
                }
                Err(_) => {
                    self.skip_to_sync()?;
                    continue;
                }
            };
            let data = self.buf[d0..d0 + dlen as usize].to_vec();
            self.consume(total);
            return Ok(Some(Event {
                event_number: number,
                timestamp_us: ts,
                channel,
                data,
            }));
        }
    }

    /// Drop at least one byte, then up to the next sync word (or the end).
    fn skip_to_sync(&mut self) -> io::Result<()> {
        self.resyncs += 1;
        self.consume(1);
        self.skipped += 1;
        let sync = SYNC.to_be_bytes();
        loop {
            self.fill(4)?;
            if self.available() < 4 {
                return Ok(()); // the caller sees the short tail
            }
            if self.buf[self.pos..self.pos + 4] == sync {
                return Ok(());
            }
            self.consume(1);
            self.skipped += 1;
        }
    }
}

impl<R: Read> Iterator for LogReader<R> {
    type Item = Result<Event, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.next_event() {
            Ok(Some(e)) => Some(Ok(e)),
            Ok(None) => {
                self.done = true;
                None
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

/// Writes events in the same format, numbering them from 0 (as lcm-logger).
pub struct LogWriter<W: Write> {
    inner: W,
    next_number: u64,
}

impl LogWriter<BufWriter<File>> {
    /// Create (truncate) a log file.
    pub fn create(path: &Path) -> Result<Self, LogError> {
        Ok(LogWriter::new(BufWriter::new(File::create(path)?)))
    }
}

impl<W: Write> LogWriter<W> {
    pub fn new(inner: W) -> Self {
        LogWriter {
            inner,
            next_number: 0,
        }
    }

    /// Append one event; returns its event number.
    pub fn write_event(
        &mut self,
        timestamp_us: i64,
        channel: &str,
        data: &[u8],
    ) -> Result<u64, LogError> {
        let clen = channel.len();
        if clen == 0 || clen > MAX_CHANNEL_LEN as usize {
            return Err(LogError::Write(format!(
                "channel length {clen} out of 1..={MAX_CHANNEL_LEN}"
            )));
        }
        let dlen = u32::try_from(data.len())
            .ok()
            .filter(|&n| n <= i32::MAX as u32)
            .ok_or_else(|| LogError::Write(format!("data length {} too long", data.len())))?;
        let n = self.next_number;
        let mut h = [0u8; HEADER_LEN];
        h[0..4].copy_from_slice(&SYNC.to_be_bytes());
        h[4..12].copy_from_slice(&n.to_be_bytes());
        h[12..20].copy_from_slice(&timestamp_us.to_be_bytes());
        h[20..24].copy_from_slice(&(clen as u32).to_be_bytes());
        h[24..28].copy_from_slice(&dlen.to_be_bytes());
        self.inner.write_all(&h)?;
        self.inner.write_all(channel.as_bytes())?;
        self.inner.write_all(data)?;
        self.next_number += 1;
        Ok(n)
    }

    /// Flush and return the inner writer.
    pub fn finish(mut self) -> Result<W, LogError> {
        self.inner.flush()?;
        Ok(self.inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(events: &[(i64, &str, &[u8])]) -> Vec<u8> {
        let mut w = LogWriter::new(Vec::new());
        for (t, c, d) in events {
            w.write_event(*t, c, d).unwrap();
        }
        w.finish().unwrap()
    }

    #[test]
    fn round_trip_and_layout() {
        let bytes = log(&[(5, "A", b"xyz"), (-1, "MOCA_STATUS", b"")]);
        // The layout by hand: sync, number 0, timestamp 5, lengths 1 and 3.
        let mut first = vec![0xED, 0xA1, 0xDA, 0x01];
        first.extend_from_slice(&0u64.to_be_bytes());
        first.extend_from_slice(&5i64.to_be_bytes());
        first.extend_from_slice(&1u32.to_be_bytes());
        first.extend_from_slice(&3u32.to_be_bytes());
        first.extend_from_slice(b"Axyz");
        assert_eq!(&bytes[..first.len()], &first[..]);
        let ev: Vec<Event> = LogReader::new(&bytes[..]).map(|e| e.unwrap()).collect();
        assert_eq!(ev.len(), 2);
        assert_eq!(ev[1].event_number, 1);
        assert_eq!(ev[1].timestamp_us, -1);
        assert_eq!(ev[1].channel, "MOCA_STATUS");
        assert!(ev[1].data.is_empty());
        assert_eq!(ev[0].data, b"xyz");
    }

    #[test]
    fn truncated_is_an_error() {
        let bytes = log(&[(1, "A", b"0123456789")]);
        for cut in 1..bytes.len() {
            let r: Vec<_> = LogReader::new(&bytes[..cut]).collect();
            assert_eq!(r.len(), 1, "cut {cut}");
            assert!(
                matches!(r[0], Err(LogError::Truncated { offset: 0, .. })),
                "cut {cut}: {:?}",
                r[0]
            );
        }
    }

    #[test]
    fn bad_sync_strict_and_resync() {
        let good = log(&[(1, "A", b"1"), (2, "B", b"22")]);
        let mut bad = b"junk!".to_vec();
        bad.extend_from_slice(&good);
        let r: Vec<_> = LogReader::new(&bad[..]).collect();
        assert!(matches!(
            r[..],
            [Err(LogError::BadSync {
                offset: 0,
                found: 0x6a75_6e6b
            })]
        ));
        let mut rd = LogReader::new(&bad[..]).resync(true);
        let ev: Vec<Event> = rd.by_ref().map(|e| e.unwrap()).collect();
        assert_eq!(ev.len(), 2);
        assert_eq!(ev[1].channel, "B");
        assert_eq!(rd.skipped_bytes(), 5);
    }

    #[test]
    fn oversize_lengths() {
        let mut b = log(&[(1, "A", b"1")]);
        b[20..24].copy_from_slice(&1000u32.to_be_bytes());
        assert!(matches!(
            LogReader::new(&b[..]).next(),
            Some(Err(LogError::ChannelLength { len: 1000, .. }))
        ));
        let mut b = log(&[(1, "A", b"1")]);
        b[24..28].copy_from_slice(&u32::MAX.to_be_bytes());
        assert!(matches!(
            LogReader::new(&b[..]).next(),
            Some(Err(LogError::DataLength { len: u32::MAX, .. }))
        ));
        // A corrupt header between two good events: resync finds the second.
        let mut b = log(&[(1, "A", b"1")]);
        b[24..28].copy_from_slice(&u32::MAX.to_be_bytes());
        b.extend_from_slice(&log(&[(2, "B", b"2")]));
        let ev: Vec<_> = LogReader::new(&b[..]).resync(true).collect();
        assert_eq!(ev.len(), 1);
        assert_eq!(ev[0].as_ref().unwrap().channel, "B");
    }

    #[test]
    fn writer_rejects_bad_channel() {
        let mut w = LogWriter::new(Vec::new());
        assert!(matches!(w.write_event(0, "", b""), Err(LogError::Write(_))));
        assert!(w.write_event(0, &"x".repeat(1000), b"").is_err());
    }

    proptest::proptest! {
        #[test]
        fn never_panics(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..400),
                        resync in proptest::bool::ANY) {
            for e in LogReader::new(&bytes[..]).resync(resync).max_data_len(256) {
                let _ = e;
            }
        }

        #[test]
        fn events_survive_corruption_prefix(junk in proptest::collection::vec(proptest::num::u8::ANY, 0..64),
                                            data in proptest::collection::vec(proptest::num::u8::ANY, 0..64)) {
            // Junk before a good event never hides the event in resync mode,
            // unless the junk itself contains a complete valid event header.
            let mut b = junk.clone();
            b.extend_from_slice(&log(&[(7, "MOCA_STATUS", &data)]));
            let ev: Vec<_> = LogReader::new(&b[..]).resync(true).filter_map(|e| e.ok()).collect();
            proptest::prop_assert!(ev.iter().any(|e| e.channel == "MOCA_STATUS" && e.data == data)
                || junk.windows(4).any(|w| w == SYNC.to_be_bytes()));
        }
    }
}
