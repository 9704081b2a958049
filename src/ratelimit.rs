//! Messages that input can repeat once per sample, said without flooding the log: the
//! first, then at most one every [`EVERY`] with the count of those held back
//! ([`RateLimited`]), and whatever of the input they quote cut to [`MAX_ECHO`]
//! characters ([`echo`]). Nothing here grows with the input.

use std::time::{Duration, Instant};

/// How often a repeated message is said at most, after its first time.
pub const EVERY: Duration = Duration::from_secs(5);

/// Most characters of an input quoted in a message.
pub const MAX_ECHO: usize = 80;

/// One kind of message, said the first time and then at most once every `every`.
#[derive(Clone, Debug)]
pub struct RateLimited {
    every: Duration,
    last: Option<Instant>,
    held: u64,
}

impl RateLimited {
    /// Says at most once every `every` (after the first).
    pub const fn new(every: Duration) -> Self {
        Self {
            every,
            last: None,
            held: 0,
        }
    }

    /// One occurrence: `Some(held)` to say it now (`held` like ones were held back since
    /// the last one said), `None` to hold it back (counted).
    pub fn admit(&mut self) -> Option<u64> {
        let now = Instant::now();
        if self.last.is_some_and(|t| now.duration_since(t) < self.every) {
            self.held += 1;
            return None;
        }
        self.last = Some(now);
        Some(std::mem::take(&mut self.held))
    }

    /// `" (N like it held back)"` for a message admitted with `held` (empty for 0).
    pub fn held_note(held: u64) -> String {
        if held == 0 {
            String::new()
        } else {
            format!(" ({held} like it held back since the last said)")
        }
    }
}

impl Default for RateLimited {
    fn default() -> Self {
        Self::new(EVERY)
    }
}

/// `text` quoted (`{:?}`) for a message: at most [`MAX_ECHO`] characters of it, a longer
/// one cut and its length said.
pub fn echo(text: &str) -> String {
    match text.char_indices().nth(MAX_ECHO) {
        None => format!("{text:?}"),
        Some((at, _)) => format!("{:?}... ({} bytes in all)", &text[..at], text.len()),
    }
}

/// `text` for a message, at most `max` characters: a longer one cut and its length said.
pub fn cut(text: String, max: usize) -> String {
    match text.char_indices().nth(max) {
        None => text,
        Some((at, _)) => format!("{}... ({} bytes in all)", &text[..at], text.len()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_is_said_then_held_back_and_counted() {
        let mut r = RateLimited::new(Duration::from_secs(3600));
        assert_eq!(r.admit(), Some(0));
        for _ in 0..10 {
            assert_eq!(r.admit(), None);
        }
        let mut r = RateLimited::new(Duration::ZERO);
        assert_eq!(r.admit(), Some(0));
        assert_eq!(r.admit(), Some(0));
    }

    #[test]
    fn a_long_input_is_cut() {
        assert_eq!(echo("tool0"), "\"tool0\"");
        let long = "x".repeat(1 << 20);
        let e = echo(&long);
        assert!(e.len() < 200 && e.contains("1048576 bytes"), "{e}");
    }
}
