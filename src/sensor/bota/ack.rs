//! The acknowledgements a sensor answers with, and the scanner that finds them between frames.

#[allow(unused_imports)]
use super::*;

/// An acknowledgement `r,<d>,<letter>,<rc>`; `rc` 0 means success.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BotaAck {
    /// The `<d>` field (seen as 0; its meaning is unconfirmed).
    pub device: u32,
    /// The letter of the command acknowledged.
    pub letter: char,
    /// Return code, 0 = ok.
    pub code: i32,
}

impl BotaAck {
    /// A success acknowledgement for a command letter.
    pub const fn ok(letter: char) -> Self {
        Self {
            device: 0,
            letter,
            code: 0,
        }
    }

    /// True when the return code is 0.
    pub const fn is_ok(&self) -> bool {
        self.code == 0
    }

    /// The acknowledgement as the device sends it (followed here by CR LF).
    pub fn to_ascii(&self) -> String {
        format!("r,{},{},{}\r\n", self.device, self.letter, self.code)
    }
}

/// Finds acknowledgements in a byte stream that may also hold boot text and binary
/// frames. Allocation-free; push bytes, get an ack when one completes.
///
/// The return code is taken as one digit, optionally signed (the drivers only
/// show single-digit codes; longer ones are unconfirmed).
#[derive(Clone, Debug, Default)]
pub struct AckScanner {
    state: u8,
    device: u32,
    letter: char,
    negative: bool,
    len: usize,
}

/// Longest acknowledgement the scanner follows, bytes (`r,` + up to 6 digits + `,L,-9`).
pub const MAX_ACK_LEN: usize = 14;

impl AckScanner {
    /// A scanner at the start of a stream.
    pub const fn new() -> Self {
        Self {
            state: 0,
            device: 0,
            letter: '\0',
            negative: false,
            len: 0,
        }
    }

    /// How many of the bytes pushed last are a partly matched acknowledgement
    /// (0 when none): a caller that also decodes frames holds these back.
    pub fn pending_len(&self) -> usize {
        self.len
    }

    /// Pushes one byte; returns the acknowledgement it completed, if any.
    pub fn push(&mut self, byte: u8) -> Option<BotaAck> {
        let ack = self.step(byte);
        self.len = match self.state {
            0 => 0,
            1 => 1,
            _ => self.len + 1,
        };
        if self.len > MAX_ACK_LEN {
            self.state = 0;
            self.len = 0;
        }
        ack
    }

    fn step(&mut self, byte: u8) -> Option<BotaAck> {
        let c = byte as char;
        let next = match (self.state, c) {
            (0, 'r') => 1,
            (1, ',') => {
                self.device = 0;
                2
            }
            (2 | 3, '0'..='9') => {
                self.device = self.device.saturating_mul(10).saturating_add(u32::from(byte - b'0'));
                3
            }
            (3, ',') => 4,
            (4, c) if c.is_ascii_graphic() && c != ',' => {
                self.letter = c;
                5
            }
            (5, ',') => {
                self.negative = false;
                6
            }
            (6, '-') => {
                self.negative = true;
                7
            }
            (6 | 7, '0'..='9') => {
                let code = i32::from(byte - b'0');
                self.state = 0;
                return Some(BotaAck {
                    device: self.device,
                    letter: self.letter,
                    code: if self.negative { -code } else { code },
                });
            }
            (_, 'r') => 1,
            _ => 0,
        };
        self.state = next;
        None
    }
}
