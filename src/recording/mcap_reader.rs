//! Reads an MCAP recording as a stream, one record at a time, in bounded memory, and
//! salvages what a damaged file still holds.
//!
//! - **Limits.** A record this reader holds (a chunk, a message, a schema, a channel, the
//!   header) is at most [`MAX_RECORD_BYTES`]; a chunk inflates to at most
//!   [`MAX_CHUNK_BYTES`], and never to more than it claims (the decompressor gets exactly
//!   that room). A record claiming more is refused with a message, before anything is
//!   allocated for it. Records it does not use (indexes, attachments, metadata) are skipped
//!   in pieces, whatever their length. Memory is that of one chunk, whatever the file's
//!   length.
//! - **Damage.** Every chunk carries the CRC of its records: a chunk that fails it (or does
//!   not inflate, or holds a malformed record) is skipped and reported in [`Damage`], and
//!   every other chunk is used, as `mcap recover` does. A record whose framing is broken
//!   (a damaged length or opcode) is skipped by searching the bytes after it for the next
//!   whole chunk whose CRC holds. Damage outside the chunks (an index, the summary) is
//!   found by the data section's and the summary's CRCs and said, and costs no message.
//! - **A cut file** (a crash, a kill, a full disk) ends in an incomplete record: everything
//!   before it is used and the cut is reported (`Truncation`).

use std::collections::HashMap;

use crc::{CRC_32_ISO_HDLC, Crc};

use super::mcap::{McapRecordError, topics};

/// The longest record (its body) this reader holds: 64 MiB. The recorder closes a chunk
/// every second or at about 1 MiB, and writes no message over [`super::MAX_LINE_BYTES`].
pub const MAX_RECORD_BYTES: u64 = 64 << 20;
/// The most a chunk may inflate to: 64 MiB.
pub const MAX_CHUNK_BYTES: u64 = 64 << 20;

/// The MCAP magic at the start (and end) of a file.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

const HEADER: u8 = 0x01;
const FOOTER: u8 = 0x02;
const SCHEMA: u8 = 0x03;
const CHANNEL: u8 = 0x04;
const MESSAGE: u8 = 0x05;
const CHUNK: u8 = 0x06;
const DATA_END: u8 = 0x0F;
/// The highest opcode the MCAP specification defines.
const LAST_OPCODE: u8 = 0x0F;

static CRC32: Crc<u32> = Crc::<u32>::new(&CRC_32_ISO_HDLC);

/// How many damaged places a [`Damage`] describes one by one (the rest are counted).
const DESCRIBED: usize = 8;

/// A file read at offsets: a [`std::fs::File`] or bytes in memory.
pub trait Source {
    /// Its length in bytes.
    fn length(&self) -> u64;
    /// Fills `buf` from offset `at`.
    fn read_exact_at(&self, buf: &mut [u8], at: u64) -> std::io::Result<()>;
}

impl Source for std::fs::File {
    fn length(&self) -> u64 {
        self.metadata().map(|m| m.len()).unwrap_or(0)
    }
    #[cfg(unix)]
    fn read_exact_at(&self, buf: &mut [u8], at: u64) -> std::io::Result<()> {
        std::os::unix::fs::FileExt::read_exact_at(self, buf, at)
    }
    #[cfg(windows)]
    fn read_exact_at(&self, mut buf: &mut [u8], mut at: u64) -> std::io::Result<()> {
        while !buf.is_empty() {
            match std::os::windows::fs::FileExt::seek_read(self, buf, at)? {
                0 => return Err(std::io::ErrorKind::UnexpectedEof.into()),
                n => {
                    buf = &mut buf[n..];
                    at += n as u64;
                }
            }
        }
        Ok(())
    }
}

impl Source for &[u8] {
    fn length(&self) -> u64 {
        self.len() as u64
    }
    fn read_exact_at(&self, buf: &mut [u8], at: u64) -> std::io::Result<()> {
        let at = usize::try_from(at).map_err(|_| std::io::Error::from(std::io::ErrorKind::UnexpectedEof))?;
        let src = at
            .checked_add(buf.len())
            .and_then(|end| self.get(at..end))
            .ok_or(std::io::ErrorKind::UnexpectedEof)?;
        buf.copy_from_slice(src);
        Ok(())
    }
}

/// What a damaged MCAP file lost: the chunks and regions skipped, the rest used.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Damage {
    /// Chunks read whole, their CRC holding.
    pub good_chunks: u64,
    /// Chunks skipped: their CRC fails, they do not inflate, or they are malformed.
    pub bad_chunks: u64,
    /// Bytes skipped: the bad chunks and the regions whose framing was broken.
    pub skipped_bytes: u64,
    /// The first few damaged places, each with its byte offset and what was wrong.
    pub places: Vec<String>,
    /// Damaged places not described in `places`.
    pub more: u64,
    /// Damage outside the chunks (the data section's or the summary's CRC fails while no
    /// chunk was found damaged): said, no message lost.
    pub outside_chunks: Option<String>,
}

impl Damage {
    /// True when something was skipped or found damaged.
    pub fn any(&self) -> bool {
        self.bad_chunks > 0 || self.skipped_bytes > 0 || !self.places.is_empty() || self.outside_chunks.is_some()
    }

    fn place(&mut self, text: String) {
        if self.places.len() < DESCRIBED {
            self.places.push(text);
        } else {
            self.more += 1;
        }
    }
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.bad_chunks > 0 || self.skipped_bytes > 0 || !self.places.is_empty() {
            write!(
                f,
                "the file is damaged: {} of {} chunks skipped ({} bytes); the {} whole chunks are used",
                self.bad_chunks,
                self.bad_chunks + self.good_chunks,
                self.skipped_bytes,
                self.good_chunks
            )?;
            for p in &self.places {
                write!(f, "; {p}")?;
            }
            if self.more > 0 {
                write!(f, "; and {} more", self.more)?;
            }
        }
        if let Some(o) = &self.outside_chunks {
            if self.bad_chunks > 0 || !self.places.is_empty() {
                write!(f, "; ")?;
            }
            write!(f, "{o}")?;
        }
        Ok(())
    }
}

/// A topic this reader reads, with its message encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Topic {
    /// `/rodshape/header`.
    Header,
    /// `/wrench`.
    Wrench,
    /// `/shape`.
    Shape,
    /// Any other.
    Other,
}

/// One message of a topic this reader reads (its bytes valid until the next call).
pub(crate) struct Message<'a> {
    pub(crate) topic: Topic,
    pub(crate) encoding: &'a str,
    pub(crate) data: &'a [u8],
}

/// Reads an MCAP file's messages in file order (see the module's text).
pub(crate) struct McapReader<S> {
    src: S,
    len: u64,
    path: String,
    /// The next top-level record.
    at: u64,
    /// The CRC of every byte before `at`, while they were all read in order.
    crc: Option<crc::Digest<'static, u32>>,
    channels: HashMap<u16, (Topic, String)>,
    /// A record's body as read (a chunk's compressed records).
    body: Vec<u8>,
    /// The current chunk's records, inflated, and where the next one starts.
    records: Vec<u8>,
    in_chunk: usize,
    /// A top-level message held for the caller.
    top_message: Option<(u16, std::ops::Range<usize>)>,
    done: bool,
    truncated: Option<u64>,
    damage: Damage,
}

fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes(b.get(at..at + 2)?.try_into().ok()?))
}
fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}
fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
}
/// A string (u32 length, then its bytes) at `at`: the string and where it ends.
fn str_at(b: &[u8], at: usize) -> Option<(&str, usize)> {
    let n = u32_at(b, at)? as usize;
    let end = (at + 4).checked_add(n)?;
    Some((std::str::from_utf8(b.get(at + 4..end)?).ok()?, end))
}

/// A chunk's body parsed: what it claims and its compressed records.
struct ChunkBody<'a> {
    uncompressed_size: u64,
    uncompressed_crc: u32,
    compression: &'a str,
    records: &'a [u8],
}

/// A chunk record's body, its fields consistent with its length; `None` when they are not.
fn chunk_body(b: &[u8]) -> Option<ChunkBody<'_>> {
    let uncompressed_size = u64_at(b, 16)?;
    let uncompressed_crc = u32_at(b, 24)?;
    let (compression, at) = str_at(b, 28)?;
    let records_len = u64_at(b, at)?;
    let records = b.get(at + 8..)?;
    (records.len() as u64 == records_len).then_some(ChunkBody {
        uncompressed_size,
        uncompressed_crc,
        compression,
        records,
    })
}

impl<S: Source> McapReader<S> {
    /// Starts reading `src` (the file at `path`, for messages): its magic checked.
    pub(crate) fn new(src: S, path: &str) -> Result<Self, McapRecordError> {
        let len = src.length();
        let mut magic = [0u8; 8];
        if len < 8 || src.read_exact_at(&mut magic, 0).is_err() || &magic != MAGIC {
            return Err(McapRecordError::Io {
                path: path.to_owned(),
                message: "not an MCAP file (no MCAP magic at its start)".into(),
            });
        }
        let mut crc = CRC32.digest();
        crc.update(MAGIC);
        Ok(Self {
            src,
            len,
            path: path.to_owned(),
            at: 8,
            crc: Some(crc),
            channels: HashMap::new(),
            body: Vec::new(),
            records: Vec::new(),
            in_chunk: 0,
            top_message: None,
            done: false,
            truncated: None,
            damage: Damage::default(),
        })
    }

    /// Bytes of the incomplete record the file ends in, once read to its end (a cut file).
    pub(crate) fn truncated(&self) -> Option<u64> {
        self.truncated
    }

    /// What was found damaged and skipped (nothing: `Damage::any` false).
    pub(crate) fn damage(&self) -> &Damage {
        &self.damage
    }

    fn io(&self, message: String) -> McapRecordError {
        McapRecordError::Io {
            path: self.path.clone(),
            message,
        }
    }

    fn read_at(&self, buf: &mut [u8], at: u64) -> Result<(), McapRecordError> {
        self.src
            .read_exact_at(buf, at)
            .map_err(|e| self.io(format!("cannot read at byte {at}: {e}")))
    }

    /// The next message of a topic this reader knows, `None` at the file's end.
    pub(crate) fn next_message(&mut self) -> Result<Option<Message<'_>>, McapRecordError> {
        let (top, channel, range) = loop {
            if let Some((channel, range)) = self.top_message.take() {
                if self.channels.contains_key(&channel) {
                    break (true, channel, range);
                }
                continue;
            }
            if let Some((channel, range)) = self.next_in_chunk() {
                if self.channels.contains_key(&channel) {
                    break (false, channel, range);
                }
                continue;
            }
            if self.done {
                return Ok(None);
            }
            self.next_record()?;
        };
        let (topic, encoding) = &self.channels[&channel];
        let data = if top { &self.body[range] } else { &self.records[range] };
        Ok(Some(Message {
            topic: *topic,
            encoding,
            data,
        }))
    }

    /// The next record of the current chunk: a schema or channel is taken in, a message is
    /// returned as its channel and the range of its data in `records`.
    fn next_in_chunk(&mut self) -> Option<(u16, std::ops::Range<usize>)> {
        while self.in_chunk < self.records.len() {
            let at = self.in_chunk;
            // The chunk's framing was checked when it was opened.
            let op = self.records[at];
            let len = u64_at(&self.records, at + 1)? as usize;
            let body = at + 9..at + 9 + len;
            self.in_chunk = body.end;
            match op {
                CHANNEL => {
                    let b = self.records[body].to_vec();
                    self.channel(&b);
                }
                MESSAGE => {
                    let channel = u16_at(&self.records, body.start)?;
                    return Some((channel, body.start + 22..body.end));
                }
                _ => {}
            }
        }
        None
    }

    /// Takes in a channel record's body (a malformed one is ignored: its messages are then
    /// not read, and the chunk holding it was refused before).
    fn channel(&mut self, b: &[u8]) {
        let Some(id) = u16_at(b, 0) else { return };
        let Some((topic, at)) = str_at(b, 4) else { return };
        let Some((encoding, _)) = str_at(b, at) else { return };
        let kind = match topic {
            topics::HEADER => Topic::Header,
            topics::WRENCH => Topic::Wrench,
            topics::SHAPE => Topic::Shape,
            _ => Topic::Other,
        };
        if kind != Topic::Other {
            self.channels.insert(id, (kind, encoding.to_owned()));
        }
    }

    /// Reads the top-level record at `at` and moves past it (or past the damage it starts).
    fn next_record(&mut self) -> Result<(), McapRecordError> {
        let at = self.at;
        let rest = self.len - at;
        if rest < 9 {
            let mut tail = vec![0u8; rest as usize];
            self.read_at(&mut tail, at)?;
            if tail != MAGIC {
                self.truncated = Some(rest);
            }
            self.done = true;
            return Ok(());
        }
        let mut head = [0u8; 9];
        self.read_at(&mut head, at)?;
        let (op, claimed) = (head[0], u64::from_le_bytes(head[1..].try_into().expect("8 bytes")));
        let end = (at + 9).checked_add(claimed).filter(|e| *e <= self.len);
        let held = matches!(op, HEADER | SCHEMA | CHANNEL | MESSAGE | CHUNK);
        // The writer's placeholder while a chunk is open: a file cut inside its last chunk.
        if claimed == u64::MAX && self.resync(at + 1)?.is_none() {
            self.truncated = Some(rest);
            self.done = true;
            return Ok(());
        }
        let framing_broken = op == 0 || op > LAST_OPCODE || end.is_none() || (held && claimed > MAX_RECORD_BYTES);
        if framing_broken {
            let why = match end {
                None => format!("claims {claimed} bytes, beyond the file's end"),
                Some(_) if op == 0 || op > LAST_OPCODE => format!("has no MCAP opcode ({op:#04x})"),
                Some(_) => format!("claims {claimed} bytes, more than the limit of {MAX_RECORD_BYTES}"),
            };
            let refused = (held && claimed > MAX_RECORD_BYTES).then(|| {
                format!(
                    "the record at byte {at} (opcode {op:#04x}) claims {claimed} bytes, more than the limit of {MAX_RECORD_BYTES} ({} MiB): a damaged or hostile file, not read",
                    MAX_RECORD_BYTES >> 20
                )
            });
            return self.broken(at, why, refused);
        }
        let end = end.expect("checked above");
        // The data section's CRC covers everything before the data end record.
        if op != DATA_END
            && let Some(c) = &mut self.crc
        {
            c.update(&head);
        }
        match op {
            CHUNK | HEADER | SCHEMA | CHANNEL | MESSAGE => {
                let mut body = std::mem::take(&mut self.body);
                body.clear();
                body.resize(claimed as usize, 0);
                self.read_at(&mut body, at + 9)?;
                if let Some(c) = &mut self.crc {
                    c.update(&body);
                }
                if op == CHUNK && chunk_body(&body).is_none() {
                    // A damaged length: the bytes after it are not this chunk's.
                    self.body = body;
                    let why = format!("claims {claimed} bytes, which do not hold a chunk (a damaged length?)");
                    return self.broken(at, why, None);
                }
                match op {
                    CHUNK => match self.open_chunk(&body) {
                        Ok(()) => self.damage.good_chunks += 1,
                        Err(why) => {
                            self.damage.bad_chunks += 1;
                            self.damage.skipped_bytes += end - at;
                            self.damage.place(format!("the chunk at byte {at} {why}"));
                        }
                    },
                    CHANNEL => self.channel(&body),
                    MESSAGE if body.len() >= 22 => {
                        let channel = u16_at(&body, 0).expect("22 bytes");
                        self.top_message = Some((channel, 22..body.len()));
                    }
                    _ => {}
                }
                self.body = body;
            }
            DATA_END => {
                self.data_end(at, claimed)?;
                self.at = end;
                return self.summary();
            }
            _ => self.skip(at + 9, end)?,
        }
        self.at = end;
        Ok(())
    }

    /// The data end record at `at`: its saved CRC of the data section against the computed one.
    fn data_end(&mut self, at: u64, claimed: u64) -> Result<(), McapRecordError> {
        let mut body = [0u8; 4];
        if claimed >= 4 {
            self.read_at(&mut body, at + 9)?;
        }
        let saved = u32::from_le_bytes(body);
        if let Some(c) = self.crc.take() {
            let computed = c.finalize();
            if saved != 0 && saved != computed && !self.damage.any() {
                self.damage.outside_chunks = Some(format!(
                    "the data section's CRC fails (saved {saved:08X}, computed {computed:08X}) though every chunk's holds: the damage is outside the chunks (an index), no message is lost"
                ));
            }
        }
        Ok(())
    }

    /// The record at `at` whose framing is broken (`why`): the reader goes on at the next
    /// whole chunk after it; with none, the file ends there (cut), or `refused` is the error.
    fn broken(&mut self, at: u64, why: String, refused: Option<String>) -> Result<(), McapRecordError> {
        if let Some(next) = self.resync(at + 1)? {
            self.damage
                .place(format!("the record at byte {at} {why}: bytes {at} to {next} skipped"));
            self.damage.skipped_bytes += next - at;
            self.crc = None;
            self.at = next;
            return Ok(());
        }
        if let Some(refused) = refused {
            return Err(self.io(refused));
        }
        // An incomplete record at the end: the file was cut.
        self.truncated = Some(self.len - at);
        self.done = true;
        Ok(())
    }

    /// Bytes `from..to` read in pieces into the data section's CRC (a record not used).
    fn skip(&mut self, from: u64, to: u64) -> Result<(), McapRecordError> {
        if self.crc.is_none() {
            return Ok(());
        }
        let mut piece = vec![0u8; (to - from).min(64 << 10) as usize];
        let mut at = from;
        while at < to {
            let n = ((to - at) as usize).min(piece.len());
            self.read_at(&mut piece[..n], at)?;
            if let Some(c) = &mut self.crc {
                c.update(&piece[..n]);
            }
            at += n as u64;
        }
        Ok(())
    }

    /// After the data section: walks the summary's records to the closing magic (a file cut
    /// there is reported cut) and checks the summary's CRC (the footer's); no message is
    /// read from it.
    fn summary(&mut self) -> Result<(), McapRecordError> {
        self.done = true;
        let mut at = self.at;
        loop {
            let rest = self.len - at;
            let mut head = [0u8; 9];
            if rest < 9 {
                let mut tail = vec![0u8; rest as usize];
                self.read_at(&mut tail, at)?;
                if tail != MAGIC {
                    self.truncated = Some(rest);
                }
                return Ok(());
            }
            self.read_at(&mut head, at)?;
            let claimed = u64::from_le_bytes(head[1..].try_into().expect("8 bytes"));
            let Some(end) = (at + 9).checked_add(claimed).filter(|e| *e <= self.len) else {
                self.truncated = Some(rest);
                return Ok(());
            };
            if head[0] == FOOTER && claimed >= 20 {
                let mut footer = [0u8; 20];
                self.read_at(&mut footer, at + 9)?;
                let start = u64_at(&footer, 0).expect("20 bytes");
                let saved = u32_at(&footer, 16).expect("20 bytes");
                if saved != 0 && start > at {
                    self.note_outside(format!(
                        "the footer's summary offset ({start}) is past the footer: the footer is damaged; no message is lost"
                    ));
                }
                if saved != 0 && start > 0 && start <= at {
                    let mut crc = CRC32.digest();
                    let mut piece = vec![0u8; 64 << 10];
                    let (mut p, stop) = (start, at + 9 + 16);
                    while p < stop {
                        let n = ((stop - p) as usize).min(piece.len());
                        self.read_at(&mut piece[..n], p)?;
                        crc.update(&piece[..n]);
                        p += n as u64;
                    }
                    let computed = crc.finalize();
                    if computed != saved {
                        let text = format!(
                            "the summary section's CRC fails (saved {saved:08X}, computed {computed:08X}): its indexes are damaged; they are not used, no message is lost"
                        );
                        self.note_outside(text);
                    }
                }
            }
            at = end;
        }
    }

    /// Notes damage outside the chunks.
    fn note_outside(&mut self, text: String) {
        match &mut self.damage.outside_chunks {
            Some(o) => {
                o.push_str("; ");
                o.push_str(&text);
            }
            None => self.damage.outside_chunks = Some(text),
        }
    }

    /// Inflates a chunk's records into `records` and checks them: its CRC, its claimed
    /// size, the framing of every record in it. The error says what is wrong.
    fn open_chunk(&mut self, body: &[u8]) -> Result<(), String> {
        self.records.clear();
        self.in_chunk = 0;
        let chunk = chunk_body(body).ok_or("is malformed (its fields do not match its length)")?;
        let size = chunk.uncompressed_size;
        if size > MAX_CHUNK_BYTES {
            return Err(format!(
                "claims to inflate to {size} bytes, more than the limit of {MAX_CHUNK_BYTES} ({} MiB): refused",
                MAX_CHUNK_BYTES >> 20
            ));
        }
        match chunk.compression {
            "" => self.records.extend_from_slice(chunk.records),
            "zstd" => {
                // The room it claims (at most the limit): a chunk inflating to more than the
                // room is refused by the decompressor, never held.
                self.records.reserve_exact(size as usize);
                let mut d = zstd::bulk::Decompressor::new().map_err(|e| format!("cannot be inflated: {e}"))?;
                let mut out = std::mem::take(&mut self.records);
                let r = d.decompress_to_buffer(chunk.records, &mut out);
                self.records = out;
                if let Err(e) = r {
                    self.records.clear();
                    return Err(format!(
                        "does not inflate to the {size} bytes it claims (zstd: {e}): damaged, or a hostile file"
                    ));
                }
            }
            other => {
                return Err(format!(
                    "is compressed with {other:?}: this rodshape reads zstd and uncompressed chunks"
                ));
            }
        }
        let bad = |records: &mut Vec<u8>, why: String| {
            records.clear();
            Err(why)
        };
        if self.records.len() as u64 != size {
            let n = self.records.len();
            return bad(
                &mut self.records,
                format!("inflates to {n} bytes, not the {size} it claims"),
            );
        }
        let computed = CRC32.checksum(&self.records);
        if chunk.uncompressed_crc != 0 && computed != chunk.uncompressed_crc {
            return bad(
                &mut self.records,
                format!(
                    "fails its CRC (saved {:08X}, computed {computed:08X})",
                    chunk.uncompressed_crc
                ),
            );
        }
        let mut at = 0usize;
        while at < self.records.len() {
            let r = &self.records;
            let Some(len) = u64_at(r, at + 1) else {
                return bad(
                    &mut self.records,
                    format!("holds a record cut at byte {at} of its records"),
                );
            };
            let end = usize::try_from(len)
                .ok()
                .and_then(|l| (at + 9).checked_add(l))
                .filter(|e| *e <= r.len());
            let Some(end) = end else {
                return bad(
                    &mut self.records,
                    format!("holds a record at byte {at} of its records longer than the chunk"),
                );
            };
            if r[at] == MESSAGE && len < 22 {
                return bad(
                    &mut self.records,
                    format!("holds a message at byte {at} shorter than its header"),
                );
            }
            at = end;
        }
        Ok(())
    }

    /// The next place from `from` where a whole chunk (its fields consistent with its
    /// length, its CRC holding) or the data section's end starts; `None`: none before the
    /// file's end.
    fn resync(&mut self, from: u64) -> Result<Option<u64>, McapRecordError> {
        const WINDOW: usize = 1 << 20;
        let mut window = vec![0u8; WINDOW];
        let mut base = from;
        while base + 9 <= self.len {
            let n = ((self.len - base) as usize).min(WINDOW);
            self.read_at(&mut window[..n], base)?;
            let candidates: Vec<usize> = (0..n).filter(|&i| matches!(window[i], CHUNK | DATA_END)).collect();
            for i in candidates {
                let op = window[i];
                let p = base + i as u64;
                if p + 9 > self.len {
                    return Ok(None);
                }
                let mut head = [0u8; 9];
                self.read_at(&mut head, p)?;
                let claimed = u64::from_le_bytes(head[1..].try_into().expect("8 bytes"));
                if op == DATA_END {
                    if claimed == 4 && p + 13 <= self.len {
                        return Ok(Some(p));
                    }
                    continue;
                }
                if !(40..=MAX_RECORD_BYTES).contains(&claimed) || p + 9 + claimed > self.len {
                    continue;
                }
                let mut fixed = [0u8; 48];
                let k = (claimed as usize).min(48);
                self.read_at(&mut fixed[..k], p + 9)?;
                let consistent = u32_at(&fixed, 28).is_some_and(|c| {
                    c <= 16 && u64_at(&fixed, 32 + c as usize).is_some_and(|r| r + 40 + c as u64 == claimed)
                });
                if !consistent {
                    continue;
                }
                let mut body = vec![0u8; claimed as usize];
                self.read_at(&mut body, p + 9)?;
                let saved = std::mem::take(&mut self.records);
                let whole = self.open_chunk(&body).is_ok();
                self.records = saved;
                self.in_chunk = self.records.len();
                if whole {
                    return Ok(Some(p));
                }
            }
            base += n as u64;
        }
        Ok(None)
    }
}
