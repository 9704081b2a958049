//! The ASCII commands a host sends (configuration, streaming, data format) and their errors.

#[allow(unused_imports)]
use super::*;

/// A Bota command or acknowledgement that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum BotaError {
    /// A command text the device does not know.
    #[error("unknown command {text:?}: expected one of C R I # c f b m s l w")]
    UnknownCommand {
        /// The text received.
        text: String,
    },
    /// A command with the wrong number of fields or a field that is not a number.
    #[error("command {text:?}: {reason}")]
    BadCommand {
        /// The text received.
        text: String,
        /// What was wrong.
        reason: String,
    },
    /// A value cannot be sent: a baud rate without a code, a sinc length out of range.
    #[error("{what} = {value}: {expected}")]
    BadValue {
        /// Which setting.
        what: &'static str,
        /// The value given.
        value: String,
        /// What it must be.
        expected: String,
    },
}

/// Output format of the stream (`c,...,<format>,...`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DataFormat {
    /// The 37-byte binary frame (code 0).
    Binary,
    /// Comma-separated text (code 1); not decoded here.
    Csv,
}

/// The commands of the device's ASCII protocol. Sent without terminator; all but
/// [`BotaCommand::HardReset`] are acknowledged `r,<d>,<letter>,<rc>`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BotaCommand {
    /// `C`: configuration mode (stops streaming).
    ConfigMode,
    /// `R`: run mode (starts streaming).
    RunMode,
    /// `I`: soft reset.
    SoftReset,
    /// `#`: hard reset, not acknowledged (the device reboots and prints its boot text).
    HardReset,
    /// `c,<tempcomp>,<calib>,<format>,<baud code>`: communication setup.
    CommSetup {
        /// Temperature compensation on.
        temperature_compensation: bool,
        /// Apply the calibration matrix (forces, not gauge values).
        calibration: bool,
        /// Stream format.
        format: DataFormat,
        /// Baud code, index into [`BAUD_RATES`].
        baud_code: u8,
    },
    /// `f,<sinc>,<chop>,<fast>,<fir_disable>`: filter setup; the sinc length sets the rate.
    FilterSetup {
        /// Sinc filter length (64: 800 Hz, 256: 200 Hz, 512: 100 Hz).
        sinc: u16,
        /// Chopping on.
        chop: bool,
        /// Fast mode on.
        fast: bool,
        /// FIR filter disabled.
        fir_disable: bool,
    },
    /// `b,fx,fy,fz,mx,my,mz`: offsets, N and N·m.
    Offsets([f64; 6]),
    /// `m<row>,<6 values>`: one row of the calibration matrix.
    CalibrationRow {
        /// Row 0..=5.
        row: u8,
        /// The row.
        values: [f64; 6],
    },
    /// `s`: save the configuration.
    Save,
    /// `l`: load the saved configuration.
    Load,
    /// `w`: print the configuration.
    PrintConfig,
}

/// Smallest and largest sinc lengths accepted (the documented ones are 64, 256, 512).
pub const SINC_RANGE: (u16, u16) = (8, 4096);

impl BotaCommand {
    /// The command's letter; also the letter of its acknowledgement.
    pub const fn letter(&self) -> char {
        match self {
            BotaCommand::ConfigMode => 'C',
            BotaCommand::RunMode => 'R',
            BotaCommand::SoftReset => 'I',
            BotaCommand::HardReset => '#',
            BotaCommand::CommSetup { .. } => 'c',
            BotaCommand::FilterSetup { .. } => 'f',
            BotaCommand::Offsets(_) => 'b',
            BotaCommand::CalibrationRow { .. } => 'm',
            BotaCommand::Save => 's',
            BotaCommand::Load => 'l',
            BotaCommand::PrintConfig => 'w',
        }
    }

    /// False for the hard reset, which the device does not acknowledge.
    pub const fn is_acknowledged(&self) -> bool {
        !matches!(self, BotaCommand::HardReset)
    }

    /// The communication setup for binary frames at `baud` (calibrated, no temperature compensation).
    pub fn binary_at(baud: u32) -> Result<Self, BotaError> {
        let code = baud_code(baud).ok_or_else(|| BotaError::BadValue {
            what: "baud",
            value: baud.to_string(),
            expected: format!("one of {BAUD_RATES:?}"),
        })?;
        Ok(BotaCommand::CommSetup {
            temperature_compensation: false,
            calibration: true,
            format: DataFormat::Binary,
            baud_code: code,
        })
    }

    /// The filter setup for a sinc length (chop off, fast on, FIR on).
    pub fn filter(sinc: u16) -> Result<Self, BotaError> {
        if !(SINC_RANGE.0..=SINC_RANGE.1).contains(&sinc) {
            return Err(BotaError::BadValue {
                what: "sinc",
                value: sinc.to_string(),
                expected: format!("a filter length in {}..={} (64: 800 Hz)", SINC_RANGE.0, SINC_RANGE.1),
            });
        }
        Ok(BotaCommand::FilterSetup {
            sinc,
            chop: false,
            fast: true,
            fir_disable: false,
        })
    }

    /// The command as sent on the wire (ASCII, no terminator).
    pub fn to_ascii(&self) -> String {
        let b = |x: bool| u8::from(x);
        let six = |v: &[f64; 6]| v.iter().map(|x| format!("{x:.6}")).collect::<Vec<_>>().join(",");
        match self {
            BotaCommand::CommSetup {
                temperature_compensation,
                calibration,
                format,
                baud_code,
            } => format!(
                "c,{},{},{},{}",
                b(*temperature_compensation),
                b(*calibration),
                u8::from(*format == DataFormat::Csv),
                baud_code
            ),
            BotaCommand::FilterSetup {
                sinc,
                chop,
                fast,
                fir_disable,
            } => format!("f,{sinc},{},{},{}", b(*chop), b(*fast), b(*fir_disable)),
            BotaCommand::Offsets(v) => format!("b,{}", six(v)),
            BotaCommand::CalibrationRow { row, values } => format!("m{row},{}", six(values)),
            other => other.letter().to_string(),
        }
    }

    /// Parses a complete command text (device side: what the simulator receives).
    pub fn parse(text: &str) -> Result<Self, BotaError> {
        let mut chars = text.chars();
        let Some(letter) = chars.next() else {
            return Err(BotaError::UnknownCommand { text: String::new() });
        };
        let rest = chars.as_str();
        if let Some(cmd) = Self::without_fields(letter) {
            return if rest.is_empty() {
                Ok(cmd)
            } else {
                Err(bad_command(text, "this command takes no fields"))
            };
        }
        match letter {
            'c' | 'f' | 'b' => Self::parse_setup(text, letter, rest),
            'm' => Self::parse_calibration_row(text, rest),
            _ => Err(BotaError::UnknownCommand { text: text.to_owned() }),
        }
    }

    /// The command of a letter that takes no fields.
    fn without_fields(letter: char) -> Option<Self> {
        match letter {
            'C' => Some(BotaCommand::ConfigMode),
            'R' => Some(BotaCommand::RunMode),
            'I' => Some(BotaCommand::SoftReset),
            '#' => Some(BotaCommand::HardReset),
            's' => Some(BotaCommand::Save),
            'l' => Some(BotaCommand::Load),
            'w' => Some(BotaCommand::PrintConfig),
            _ => None,
        }
    }

    /// `c,...` (communication), `f,...` (filter) or `b,...` (offsets): `rest` is what
    /// follows the letter.
    fn parse_setup(text: &str, letter: char, rest: &str) -> Result<Self, BotaError> {
        let bad = |reason: &str| bad_command(text, reason);
        let flag = |s: &str| parse_flag(text, s);
        let fields: Vec<&str> = rest
            .strip_prefix(',')
            .ok_or_else(|| bad("expected ','"))?
            .split(',')
            .collect();
        let want = if letter == 'b' { 6 } else { 4 };
        if fields.len() != want {
            return Err(bad(&format!("expected {want} fields, found {}", fields.len())));
        }
        match letter {
            'c' => Ok(BotaCommand::CommSetup {
                temperature_compensation: flag(fields[0])?,
                calibration: flag(fields[1])?,
                format: if flag(fields[2])? {
                    DataFormat::Csv
                } else {
                    DataFormat::Binary
                },
                baud_code: fields[3]
                    .parse()
                    .ok()
                    .filter(|c: &u8| usize::from(*c) < BAUD_RATES.len())
                    .ok_or_else(|| bad("baud code must be 0..=4"))?,
            }),
            'f' => {
                let sinc: u16 = fields[0]
                    .parse()
                    .map_err(|_| bad("sinc length must be a whole number"))?;
                Ok(BotaCommand::FilterSetup {
                    sinc,
                    chop: flag(fields[1])?,
                    fast: flag(fields[2])?,
                    fir_disable: flag(fields[3])?,
                })
            }
            _ => Ok(BotaCommand::Offsets(parse_six(text, &fields)?)),
        }
    }

    /// `m<row>,<6 values>`: one row of the calibration matrix; `rest` follows the `m`.
    fn parse_calibration_row(text: &str, rest: &str) -> Result<Self, BotaError> {
        let bad = |reason: &str| bad_command(text, reason);
        let (row, fields) = rest.split_once(',').ok_or_else(|| bad("expected m<row>,<6 values>"))?;
        let row: u8 = row
            .parse()
            .ok()
            .filter(|r| *r < 6)
            .ok_or_else(|| bad("row must be 0..=5"))?;
        let fields: Vec<&str> = fields.split(',').collect();
        if fields.len() != 6 {
            return Err(bad(&format!("expected 6 values, found {}", fields.len())));
        }
        Ok(BotaCommand::CalibrationRow {
            row,
            values: parse_six(text, &fields)?,
        })
    }
}

/// The error of a command `text` that is not what its letter says, and why.
fn bad_command(text: &str, reason: &str) -> BotaError {
    BotaError::BadCommand {
        text: text.to_owned(),
        reason: reason.to_owned(),
    }
}

/// A flag field of the command `text`: 0 or 1.
fn parse_flag(text: &str, s: &str) -> Result<bool, BotaError> {
    match s {
        "0" => Ok(false),
        "1" => Ok(true),
        _ => Err(bad_command(text, "a flag must be 0 or 1")),
    }
}

/// Six finite numbers, the fields of the command `text`.
fn parse_six(text: &str, fields: &[&str]) -> Result<[f64; 6], BotaError> {
    let mut v = [0.0; 6];
    for (x, s) in v.iter_mut().zip(fields) {
        *x = s
            .parse()
            .ok()
            .filter(|x: &f64| x.is_finite())
            .ok_or_else(|| bad_command(text, "not a finite number"))?;
    }
    Ok(v)
}
