//! The device side: collecting the commands a host sends (the firmware simulator reads with it).

#[allow(unused_imports)]
use super::*;

/// Device side: collects received characters into commands (the simulator's input).
///
/// A command ends when its last field is complete: at once for single-letter
/// commands and for `c`/`f` (whose last field is one digit); for `b` and `m`,
/// whose last value has no terminator, when the caller sees the line idle and
/// calls [`CommandCollector::flush`]. Holds at most 64 bytes, like the device.
#[derive(Clone, Debug, Default)]
pub struct CommandCollector {
    buf: Vec<u8>,
}

/// The device's input buffer size, bytes.
pub const INPUT_BUFFER: usize = 64;

impl CommandCollector {
    /// An empty collector.
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(INPUT_BUFFER),
        }
    }

    /// Pushes one received byte; returns a command (or the error for a bad one) when it completed one.
    pub fn push(&mut self, byte: u8) -> Option<Result<BotaCommand, BotaError>> {
        if byte.is_ascii_whitespace() || byte == 0 {
            return None;
        }
        if self.buf.is_empty() {
            return match byte {
                b'C' | b'R' | b'I' | b'#' | b's' | b'l' | b'w' => {
                    Some(BotaCommand::parse(std::str::from_utf8(&[byte]).unwrap_or("?")))
                }
                b'c' | b'f' | b'b' | b'm' => {
                    self.buf.push(byte);
                    None
                }
                _ => Some(Err(BotaError::UnknownCommand {
                    text: (byte as char).escape_default().to_string(),
                })),
            };
        }
        if self.buf.len() >= INPUT_BUFFER {
            return self.flush();
        }
        self.buf.push(byte);
        let commas = self.buf.iter().filter(|b| **b == b',').count();
        let last_field_started = self.buf.last().is_some_and(|b| *b != b',');
        if matches!(self.buf[0], b'c' | b'f') && commas == 4 && last_field_started {
            return self.flush();
        }
        None
    }

    /// Ends the command being collected (the line went idle); `None` when empty.
    pub fn flush(&mut self) -> Option<Result<BotaCommand, BotaError>> {
        if self.buf.is_empty() {
            return None;
        }
        let result = match std::str::from_utf8(&self.buf) {
            Ok(text) => BotaCommand::parse(text),
            Err(_) => Err(BotaError::UnknownCommand {
                text: String::from_utf8_lossy(&self.buf).into_owned(),
            }),
        };
        self.buf.clear();
        Some(result)
    }

    /// True while a command is partly received.
    pub fn is_pending(&self) -> bool {
        !self.buf.is_empty()
    }

    /// True while a command is partly received that only an idle line can end
    /// (`b`, `m`); `c` and `f` end by their field count, however slowly they come.
    pub fn awaits_idle(&self) -> bool {
        matches!(self.buf.first(), Some(b'b' | b'm'))
    }
}
