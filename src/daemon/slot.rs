//! A sequence lock over `N` atomic words: one writer thread publishes a value, one reader
//! (the estimating thread) takes the newest per sample without waiting and without
//! allocating. The writer makes the sequence odd, writes, makes it even; the reader takes
//! the words when the sequence is even and unchanged across its read. A reader that meets
//! a write in progress does not wait: it keeps what it read last (one update older, the
//! newer one is read at the next sample). Safe Rust only: every word is an atomic.
//!
//! The live base pose ([`super::base_pose`]) and the live actuation
//! ([`super::actuation`]) each hold their newest reading in one.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering, fence};
use std::time::{Duration, Instant};

/// The shared words and their sequence.
struct Words<const N: usize> {
    sequence: AtomicU64,
    words: [AtomicU64; N],
    /// What times of arrival are written from (as ns, a word).
    epoch: Instant,
}

/// Makes a slot: its writing end (for one thread) and its reading end.
pub(crate) fn slot<const N: usize>() -> (SlotWriter<N>, SlotReader<N>) {
    let words = Arc::new(Words {
        sequence: AtomicU64::new(0),
        words: std::array::from_fn(|_| AtomicU64::new(0)),
        epoch: Instant::now(),
    });
    (
        SlotWriter {
            words: Arc::clone(&words),
        },
        SlotReader { words, sequence: 0 },
    )
}

/// The writing end (one thread: not `Clone`).
pub(crate) struct SlotWriter<const N: usize> {
    words: Arc<Words<N>>,
}

impl<const N: usize> SlotWriter<N> {
    /// Publishes `values`.
    pub(crate) fn write(&mut self, values: &[u64; N]) {
        let s = self.words.sequence.load(Ordering::Relaxed);
        self.words.sequence.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (w, v) in self.words.words.iter().zip(values) {
            w.store(*v, Ordering::Relaxed);
        }
        self.words.sequence.store(s.wrapping_add(2), Ordering::Release);
    }

    /// `at` as a word: ns since the slot's epoch (read back by [`SlotReader::instant`]).
    pub(crate) fn instant_word(&self, at: Instant) -> u64 {
        at.saturating_duration_since(self.words.epoch).as_nanos() as u64
    }
}

/// The reading end.
pub(crate) struct SlotReader<const N: usize> {
    words: Arc<Words<N>>,
    sequence: u64,
}

impl<const N: usize> SlotReader<N> {
    /// The words of a write completed since the last one taken, or `None` (none since,
    /// or one in progress: the caller keeps what it took before). Never waits, never
    /// allocates.
    pub(crate) fn take(&mut self) -> Option<[u64; N]> {
        let s1 = self.words.sequence.load(Ordering::Acquire);
        if s1 == self.sequence || s1 & 1 == 1 {
            return None;
        }
        let mut v = [0u64; N];
        for (o, w) in v.iter_mut().zip(&self.words.words) {
            *o = w.load(Ordering::Relaxed);
        }
        fence(Ordering::Acquire);
        if self.words.sequence.load(Ordering::Relaxed) != s1 {
            return None;
        }
        self.sequence = s1;
        Some(v)
    }

    /// The instant a word of [`SlotWriter::instant_word`] stands for.
    pub(crate) fn instant(&self, word: u64) -> Instant {
        self.words.epoch + Duration::from_nanos(word)
    }
}
