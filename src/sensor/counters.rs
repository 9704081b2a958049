//! Fault counters kept by the codecs: what went wrong on the wire, and how often.

use std::fmt;

/// Counts of everything a decoder saw, good and bad. All counts only grow.
///
/// Invariant kept by every decoder (checked by the property tests):
/// `bytes_received = frame_bytes + bytes_skipped + bytes still buffered`, where
/// `frame_bytes` is the length of every CRC-valid frame (handed on or rejected).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultCounters {
    /// Bytes pushed into the decoder.
    pub bytes_received: u64,
    /// Frames with a valid CRC and finite values, handed on.
    pub frames: u64,
    /// Candidate frames (header found, full length) whose CRC did not match.
    /// One corrupted frame can count more than once: after a bad CRC the
    /// decoder slides one byte and may try header bytes inside the payload.
    pub crc_errors: u64,
    /// Bytes discarded while searching for a frame (garbage, corrupted or truncated frames).
    pub bytes_skipped: u64,
    /// Times the decoder was in sync (last boundary confirmed by a CRC) and then had to discard a byte.
    pub sync_losses: u64,
    /// Samples missing by the sensor's own timestamps (gaps of whole sample periods);
    /// 0 for protocols without timestamps (Robotiq) or when no sample period is set.
    pub lost_samples: u64,
    /// Timestamp steps that are neither one period nor a whole number of periods
    /// (a clock jump, a reset, a wrong configured period).
    pub timestamp_irregular: u64,
    /// Frames with a valid CRC whose wrench had a NaN or infinite value: rejected, not handed on.
    pub non_finite: u64,
    /// Frames handed on whose status was not zero (the wrench is not to be trusted).
    pub status_flagged: u64,
    /// Every status bit seen in any frame, OR-ed together.
    pub status_bits_seen: u16,
}

impl FaultCounters {
    /// True when nothing went wrong: no skipped byte, bad CRC, lost or rejected sample, or status flag.
    pub fn is_clean(&self) -> bool {
        self.crc_errors == 0
            && self.bytes_skipped == 0
            && self.sync_losses == 0
            && self.lost_samples == 0
            && self.timestamp_irregular == 0
            && self.non_finite == 0
            && self.status_flagged == 0
    }
}

impl fmt::Display for FaultCounters {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} bytes, {} frames, {} CRC errors, {} bytes skipped, {} sync losses, {} lost samples, \
             {} irregular timestamps, {} non-finite rejected, {} flagged (status bits {:#06x})",
            self.bytes_received,
            self.frames,
            self.crc_errors,
            self.bytes_skipped,
            self.sync_losses,
            self.lost_samples,
            self.timestamp_irregular,
            self.non_finite,
            self.status_flagged,
            self.status_bits_seen
        )
    }
}
