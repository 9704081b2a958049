//! The byte-by-byte resynchronising frame buffer shared by the binary codecs.

use super::counters::FaultCounters;

/// A window of up to `N` bytes that always starts with (a prefix of) the header.
///
/// Bytes are pushed one at a time. A byte that breaks the header, or a full
/// window whose check fails, makes the window slide by exactly one byte and
/// re-scan what it holds, so a real frame that starts inside a bad candidate is
/// never skipped. Sync is declared only when a full window passes the check.
#[derive(Clone, Debug)]
pub(crate) struct Framer<const N: usize> {
    buf: [u8; N],
    len: usize,
    synced: bool,
}

impl<const N: usize> Default for Framer<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Framer<N> {
    pub(crate) const fn new() -> Self {
        Self {
            buf: [0; N],
            len: 0,
            synced: false,
        }
    }

    pub(crate) fn is_synced(&self) -> bool {
        self.synced
    }

    /// Bytes held, not yet a frame nor skipped.
    pub(crate) fn buffered(&self) -> usize {
        self.len
    }

    /// Pushes one byte. Returns the full window when it starts with `header`
    /// and `check` accepts it (a CRC match); counts CRC errors and skipped bytes.
    pub(crate) fn push(
        &mut self,
        byte: u8,
        header: &[u8],
        check: impl Fn(&[u8; N]) -> bool,
        counters: &mut FaultCounters,
    ) -> Option<[u8; N]> {
        counters.bytes_received += 1;
        self.buf[self.len] = byte;
        self.len += 1;
        while self.len > 0 {
            let h = header.len().min(self.len);
            if self.buf[..h] != header[..h] {
                self.slide(counters);
                continue;
            }
            if self.len < N {
                return None;
            }
            if check(&self.buf) {
                self.len = 0;
                self.synced = true;
                return Some(self.buf);
            }
            counters.crc_errors += 1;
            self.slide(counters);
        }
        None
    }

    /// Discards the first byte held.
    fn slide(&mut self, counters: &mut FaultCounters) {
        if self.synced {
            counters.sync_losses += 1;
            self.synced = false;
        }
        counters.bytes_skipped += 1;
        self.buf.copy_within(1..self.len, 0);
        self.len -= 1;
    }
}
