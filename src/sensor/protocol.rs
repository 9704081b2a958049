//! Which wire protocol a sensor speaks: one type for the serial reader, the ATI reader,
//! the scenes (`[sensor] protocol`) and the flags.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::{ati, bota, robotiq};

/// A sensor's wire protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Protocol {
    /// Bota Systems serial (SensONE, Rokubi): binary frames, ASCII configuration.
    Bota,
    /// Robotiq FT 300: Modbus RTU start, binary stream, 0xFF stop.
    Robotiq,
    /// ATI Net F/T or Axia: RDT records over UDP (not a serial protocol).
    Ati,
}

impl Protocol {
    /// Every protocol.
    pub const ALL: [Protocol; 3] = [Protocol::Bota, Protocol::Robotiq, Protocol::Ati];

    /// The protocol's name in files, flags and messages.
    pub const fn name(self) -> &'static str {
        match self {
            Protocol::Bota => "bota",
            Protocol::Robotiq => "robotiq",
            Protocol::Ati => "ati",
        }
    }

    /// True for the protocols spoken on a serial line (the [`super::SerialReader`]'s).
    pub const fn is_serial(self) -> bool {
        matches!(self, Protocol::Bota | Protocol::Robotiq)
    }

    /// The protocol's usual baud rate; `None` for ATI (Ethernet).
    pub const fn default_baud(self) -> Option<u32> {
        match self {
            Protocol::Bota => Some(bota::DEFAULT_BAUD),
            Protocol::Robotiq => Some(robotiq::BAUD),
            Protocol::Ati => None,
        }
    }

    /// The baud rates the protocol's sensors speak (none for ATI, on Ethernet).
    pub const fn baud_rates(self) -> &'static [u32] {
        match self {
            Protocol::Bota => &bota::BAUD_RATES,
            Protocol::Robotiq => &[robotiq::BAUD],
            Protocol::Ati => &[],
        }
    }

    /// Bytes of one data frame (an RDT record for ATI).
    pub const fn frame_len(self) -> usize {
        match self {
            Protocol::Bota => bota::FRAME_LEN,
            Protocol::Robotiq => robotiq::FRAME_LEN,
            Protocol::Ati => ati::RECORD_LEN,
        }
    }
}

impl fmt::Display for Protocol {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A protocol name that is not one of [`Protocol::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown protocol {given:?}: expected bota, robotiq or ati")]
pub struct UnknownProtocol {
    /// The name given.
    pub given: String,
}

impl FromStr for Protocol {
    type Err = UnknownProtocol;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Protocol::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| UnknownProtocol { given: s.to_owned() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_text_and_toml() {
        for p in Protocol::ALL {
            assert_eq!(p.name().parse::<Protocol>(), Ok(p));
            #[derive(Deserialize)]
            struct T {
                protocol: Protocol,
            }
            let t: T = toml::from_str(&format!("protocol = \"{p}\"")).unwrap();
            assert_eq!(t.protocol, p);
        }
        assert!(
            "modbus"
                .parse::<Protocol>()
                .unwrap_err()
                .to_string()
                .contains("bota, robotiq or ati")
        );
    }
}
