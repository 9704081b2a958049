//! A recorded wrench stream as a sensor: the rows of a CSV file, `t` in s and the wrench
//! `fx,fy,fz,mx,my,mz` (N, N·m) in the sensor frame, mounted through the calibration like
//! any sensor's reading (`rodshape run --sensor csv:FILE[,realtime]`).
//!
//! The format, strictly:
//!
//! - An optional header, the first line that is neither blank nor a comment, when its
//!   first field is not a number: it names the columns, `t,fx,fy,fz,mx,my,mz` in any
//!   order (ASCII case ignored, a pair of double quotes around a name taken off), each
//!   exactly once; other columns are allowed and ignored (not read, but every row must
//!   still have as many fields as the header). Without a header, every row is exactly
//!   these seven columns in this order.
//! - Every other line is a row, one sample: fields separated by commas, each trimmed of
//!   spaces and tabs, each of the seven a finite number (Rust's `f64` syntax: `1`, `-2.5`,
//!   `3e-4`), `t` increasing strictly from row to row.
//! - Blank lines (only spaces and tabs) and comment lines (first non-blank character
//!   `#`) are not rows: they are passed over, and counted in the line numbers. CRLF line
//!   ends are accepted, and a UTF-8 byte-order mark before the first line.
//! - A line longer than [`MAX_LINE`] bytes, a row with the wrong number of fields, a field
//!   that is not a number or not finite, a `t` that repeats or goes back, or a read error
//!   is an error naming the file and the line ([`CsvError`]); nothing is skipped. After
//!   an error the reader delivers nothing more.
//!
//! The file is streamed: one line buffer of at most [`MAX_LINE`] bytes and a read buffer
//! of the same size, whatever the file's length or its lines' (a line without an end is
//! read only up to the bound). [`CsvReader::poll`] allocates nothing.
//!
//! The sample period ([`CsvReader::sample_period`]) is the median of the intervals
//! between the first [`PERIOD_ROWS`] rows, read when the file is opened (so an error among
//! them is found before the run starts); a file of a single row: 1 ms.
//!
//! Pacing: as fast as the caller polls (one row a poll, so each row's latency is its own
//! estimate's), or with `realtime` each row when its `t` comes, against the host's
//! monotonic clock from the first row's delivery: absolute deadlines, no drift; rows
//! already due are delivered together.

use std::fs::File;
use std::io::{BufRead, BufReader, ErrorKind, Read};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::mounting::Mounting;
use super::sample::{SensorStatus, SensorWrench, WrenchSample};

/// The longest line, bytes (its end excluded): a row of seven numbers takes about 200.
pub const MAX_LINE: usize = 64 * 1024;

/// How many rows, read at open, the sample period is the median interval of.
pub const PERIOD_ROWS: usize = 64;

/// The columns a file must have, in the order a file without a header gives them.
pub const COLUMNS: [&str; 7] = ["t", "fx", "fy", "fz", "mx", "my", "mz"];

/// The sample period of a file of a single row, s.
const SINGLE_ROW_PERIOD: f64 = 1e-3;

/// What a CSV sensor reads and how.
#[derive(Clone, Debug)]
pub struct CsvConfig {
    /// The file.
    pub path: PathBuf,
    /// Each row at its time (`t`) instead of as fast as polled.
    pub realtime: bool,
    /// The sensor's mounting under the base and its tare.
    pub mounting: Mounting,
}

impl CsvConfig {
    /// From `--sensor csv:`'s part after the colon, `FILE[,realtime]` (a file whose name
    /// ends in `,realtime` cannot be given; any other comma is the file name's).
    pub fn from_spec(rest: &str) -> Result<Self, CsvError> {
        let (path, realtime) = match rest.strip_suffix(",realtime") {
            Some(path) => (path, true),
            None => (rest, false),
        };
        if path.is_empty() {
            return Err(CsvError::Spec(rest.to_owned()));
        }
        Ok(Self {
            path: PathBuf::from(path),
            realtime,
            mounting: Mounting::default(),
        })
    }
}

/// What is wrong with a CSV sensor's file, or its spec.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CsvError {
    /// `--sensor csv:` without a file.
    #[error("csv:{0:?}: expected csv:FILE or csv:FILE,realtime")]
    Spec(String),
    /// The file cannot be opened.
    #[error("{path}: cannot open it: {message}")]
    Open {
        /// The file.
        path: String,
        /// The system's message.
        message: String,
    },
    /// Reading the file failed.
    #[error("{path}:{line}: cannot read it: {message}")]
    Read {
        /// The file.
        path: String,
        /// The line being read (from 1).
        line: u64,
        /// The system's message.
        message: String,
    },
    /// A line is not a row (or the header is not one).
    #[error("{path}:{line}: {what}")]
    Line {
        /// The file.
        path: String,
        /// The line (from 1).
        line: u64,
        /// What is wrong, and what to do about it.
        what: String,
    },
    /// The file has no row.
    #[error("{path}: no row of data (rows t,fx,fy,fz,mx,my,mz: t in s, N, N·m in the sensor frame)")]
    Empty {
        /// The file.
        path: String,
    },
}

impl CsvError {
    /// The line the error is on, if it is on one.
    pub fn line(&self) -> Option<u64> {
        match self {
            CsvError::Read { line, .. } | CsvError::Line { line, .. } => Some(*line),
            _ => None,
        }
    }
}

/// One row: its time (s) and its wrench (sensor frame).
#[derive(Clone, Copy, Debug)]
struct Row {
    t: f64,
    wrench: [f64; 6],
}

/// What reading one line found.
enum Line {
    /// A line is in the buffer (its end taken off).
    Some,
    /// The end of the file.
    End,
}

/// What the reader counted so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CsvCounters {
    /// Bytes read from the file.
    pub bytes: u64,
    /// Rows delivered.
    pub rows: u64,
    /// Lines read (rows, the header, blank and comment lines).
    pub lines: u64,
    /// The first and last delivered rows' `t`, s.
    pub first_t: Option<f64>,
    /// See `first_t`.
    pub last_t: Option<f64>,
}

/// Where the reader is.
#[derive(Clone, Debug, PartialEq)]
pub enum CsvState {
    /// Rows may follow.
    Reading,
    /// Every row was delivered.
    Ended,
    /// A bad line stopped the reader (the error's message).
    Failed(String),
}

/// A CSV file of wrench rows, read row by row on the caller's thread ([`CsvReader::poll`]).
pub struct CsvReader {
    name: String,
    input: BufReader<Box<dyn Read + Send>>,
    line: Vec<u8>,
    /// Lines read so far (the number of the one in `line`).
    line_no: u64,
    /// Per field of a row: which of [`COLUMNS`] it is, if any.
    slots: Vec<Option<u8>>,
    /// The header's columns that are not read, for `describe`.
    ignored: Vec<String>,
    header: bool,
    /// The rows read at open, delivered first.
    first: Vec<Row>,
    next_first: usize,
    /// A row read but not yet due (`realtime`).
    held: Option<Row>,
    last_t: Option<f64>,
    realtime: bool,
    /// The host time the first row was delivered at, and its `t` (`realtime`).
    start: Option<(Instant, f64)>,
    period: f64,
    mounting: Mounting,
    counters: CsvCounters,
    state: CsvState,
}

impl CsvReader {
    /// Opens the file and reads its header and first rows (for the sample period).
    pub fn open(config: CsvConfig) -> Result<Self, CsvError> {
        let name = config.path.display().to_string();
        let file = File::open(&config.path).map_err(|e| CsvError::Open {
            path: name.clone(),
            message: e.to_string(),
        })?;
        Self::from_reader(name, Box::new(file), config.realtime, config.mounting)
    }

    /// The same on any reader, named `name` in messages.
    pub fn from_reader(
        name: String,
        input: Box<dyn Read + Send>,
        realtime: bool,
        mounting: Mounting,
    ) -> Result<Self, CsvError> {
        let mut reader = Self {
            name,
            input: BufReader::with_capacity(MAX_LINE, input),
            line: Vec::with_capacity(MAX_LINE + 1),
            line_no: 0,
            slots: Vec::new(),
            ignored: Vec::new(),
            header: false,
            first: Vec::with_capacity(PERIOD_ROWS),
            next_first: 0,
            held: None,
            last_t: None,
            realtime,
            start: None,
            period: SINGLE_ROW_PERIOD,
            mounting,
            counters: CsvCounters::default(),
            state: CsvState::Reading,
        };
        reader.read_start()?;
        Ok(reader)
    }

    /// The header (if any) and the first rows; the period from them.
    fn read_start(&mut self) -> Result<(), CsvError> {
        // The first line that says something: a header or the first row.
        loop {
            if let Line::End = self.read_line()? {
                return Err(CsvError::Empty {
                    path: self.name.clone(),
                });
            }
            if self.line_no == 1 && self.line.starts_with("\u{feff}".as_bytes()) {
                self.line.drain(..3);
            }
            if !passed_over(&self.line) {
                break;
            }
        }
        let first_field = self.line.split(|&b| b == b',').next().unwrap_or_default();
        if number(first_field).is_some() {
            self.slots = (0..COLUMNS.len()).map(|i| Some(i as u8)).collect();
        } else {
            self.read_header()?;
            self.header = true;
        }
        let mut have_line = !self.header;
        while self.first.len() < PERIOD_ROWS {
            let row = if have_line {
                have_line = false;
                self.parse_row()?
            } else {
                match self.next_row()? {
                    Some(row) => row,
                    None => break,
                }
            };
            self.first.push(row);
        }
        if self.first.is_empty() {
            return Err(CsvError::Empty {
                path: self.name.clone(),
            });
        }
        let mut intervals: Vec<f64> = self.first.windows(2).map(|w| w[1].t - w[0].t).collect();
        intervals.sort_by(f64::total_cmp);
        if let Some(&median) = intervals.get(intervals.len() / 2) {
            self.period = median;
        }
        Ok(())
    }

    /// The header in `line`: which field is which column.
    fn read_header(&mut self) -> Result<(), CsvError> {
        let text =
            std::str::from_utf8(&self.line).map_err(|_| self.line_error("the header is not text (UTF-8)".into()))?;
        let mut slots = Vec::new();
        let mut seen = [false; COLUMNS.len()];
        let mut ignored = Vec::new();
        for field in text.split(',') {
            let name = field.trim_matches([' ', '\t']);
            let name = name.strip_prefix('"').and_then(|n| n.strip_suffix('"')).unwrap_or(name);
            match COLUMNS.iter().position(|c| c.eq_ignore_ascii_case(name)) {
                Some(i) if seen[i] => {
                    return Err(self.line_error(format!("the header names column {} twice", COLUMNS[i])));
                }
                Some(i) => {
                    seen[i] = true;
                    slots.push(Some(i as u8));
                }
                None => {
                    ignored.push(name.to_owned());
                    slots.push(None);
                }
            }
        }
        let missing: Vec<&str> = COLUMNS.iter().zip(seen).filter(|(_, s)| !s).map(|(c, _)| *c).collect();
        if !missing.is_empty() {
            return Err(self.line_error(format!(
                "the header {text:?} lacks the column{} {}: a header names the columns t,fx,fy,fz,mx,my,mz \
                 (t in s, forces in N, moments in N·m, sensor frame) in any order; without one, every row is \
                 these seven numbers in this order",
                if missing.len() > 1 { "s" } else { "" },
                missing.join(", ")
            )));
        }
        self.slots = slots;
        self.ignored = ignored;
        Ok(())
    }

    /// Reads the next line into `line` (its end, `\n` or `\r\n`, taken off), at most
    /// [`MAX_LINE`] bytes of it.
    fn read_line(&mut self) -> Result<Line, CsvError> {
        self.line.clear();
        let mut any = false;
        loop {
            let buf = match self.input.fill_buf() {
                Ok(buf) => buf,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => {
                    return Err(CsvError::Read {
                        path: self.name.clone(),
                        line: self.line_no + 1,
                        message: e.to_string(),
                    });
                }
            };
            if buf.is_empty() {
                if !any {
                    return Ok(Line::End);
                }
                break;
            }
            any = true;
            let (take, ended) = match buf.iter().position(|&b| b == b'\n') {
                Some(i) => (i, true),
                None => (buf.len(), false),
            };
            if self.line.len() + take > MAX_LINE {
                self.line_no += 1;
                self.counters.lines = self.line_no;
                return Err(self.line_error(format!(
                    "the line is longer than {MAX_LINE} bytes (a row is a few numbers): not a CSV file of wrenches?"
                )));
            }
            self.line.extend_from_slice(&buf[..take]);
            let used = take + usize::from(ended);
            self.input.consume(used);
            self.counters.bytes += used as u64;
            if ended {
                break;
            }
        }
        if self.line.last() == Some(&b'\r') {
            self.line.pop();
        }
        self.line_no += 1;
        self.counters.lines = self.line_no;
        Ok(Line::Some)
    }

    /// The next row of the file (blank and comment lines passed over), `None` at its end.
    fn next_row(&mut self) -> Result<Option<Row>, CsvError> {
        loop {
            if let Line::End = self.read_line()? {
                return Ok(None);
            }
            if !passed_over(&self.line) {
                return self.parse_row().map(Some);
            }
        }
    }

    /// The row in `line`, checked.
    fn parse_row(&mut self) -> Result<Row, CsvError> {
        let mut values = [0.0; COLUMNS.len()];
        let mut fields = 0;
        for field in self.line.split(|&b| b == b',') {
            let slot = self.slots.get(fields).copied().flatten();
            fields += 1;
            let Some(slot) = slot else { continue };
            let column = COLUMNS[slot as usize];
            match number(field) {
                Some(v) if v.is_finite() => values[slot as usize] = v,
                Some(v) => {
                    return Err(self.line_error(format!("column {column} is {v}: every value must be a finite number")));
                }
                None => {
                    let shown = String::from_utf8_lossy(field);
                    let shown: String = shown.trim().chars().take(40).collect();
                    return Err(self.line_error(format!("column {column} {shown:?} is not a number")));
                }
            }
        }
        if fields != self.slots.len() {
            return Err(self.line_error(format!(
                "{fields} field{}, expected {} ({})",
                if fields == 1 { "" } else { "s" },
                self.slots.len(),
                if self.header {
                    "as many as the header names"
                } else {
                    "t,fx,fy,fz,mx,my,mz"
                }
            )));
        }
        let t = values[0];
        if let Some(last) = self.last_t
            && t <= last
        {
            return Err(self.line_error(format!(
                "t = {t} s does not come after the previous row's {last} s: times must increase from row to row"
            )));
        }
        self.last_t = Some(t);
        let mut wrench = [0.0; 6];
        wrench.copy_from_slice(&values[1..]);
        Ok(Row { t, wrench })
    }

    fn line_error(&self, what: String) -> CsvError {
        CsvError::Line {
            path: self.name.clone(),
            line: self.line_no,
            what,
        }
    }

    /// The row after the last delivered, from those read at open, then the file.
    fn take_row(&mut self) -> Result<Option<Row>, CsvError> {
        if let Some(row) = self.held.take() {
            return Ok(Some(row));
        }
        if let Some(row) = self.first.get(self.next_first) {
            self.next_first += 1;
            return Ok(Some(*row));
        }
        self.next_row()
    }

    /// Appends the rows due to `out` (at most its spare capacity): as fast as polled one
    /// row, with `realtime` every row whose time has come, waiting at most `timeout` for
    /// the next. Returns how many; 0 once ended or failed ([`CsvReader::state`]), and the
    /// error the first time a line is bad. Allocates nothing (but the error).
    pub fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>) -> Result<usize, CsvError> {
        if self.state != CsvState::Reading {
            return Ok(0);
        }
        let before = out.len();
        let deadline = Instant::now() + timeout;
        while out.len() < out.capacity() {
            let row = match self.take_row() {
                Ok(Some(row)) => row,
                Ok(None) => {
                    self.state = CsvState::Ended;
                    break;
                }
                Err(e) => {
                    self.state = CsvState::Failed(e.to_string());
                    return Err(e);
                }
            };
            let now = Instant::now();
            // When the row is due: now, or (real time) the first row's delivery plus its
            // time since the first row's; `None` beyond the clock's range (never).
            let due = match self.start {
                Some((at, t0)) if self.realtime => Duration::try_from_secs_f64(row.t - t0)
                    .ok()
                    .and_then(|d| at.checked_add(d)),
                _ => Some(now),
            };
            if due.is_none_or(|due| due > now) {
                // Wait for it only when nothing was delivered yet, and not past the timeout.
                match due {
                    Some(due) if out.len() == before && due <= deadline => std::thread::sleep(due - now),
                    _ => {
                        if out.len() == before {
                            std::thread::sleep(deadline.saturating_duration_since(now));
                        }
                        self.held = Some(row);
                        break;
                    }
                }
            }
            let read_time = Instant::now();
            let due = due.unwrap_or(read_time);
            self.start.get_or_insert((read_time, row.t));
            out.push(WrenchSample {
                host_time: due.min(read_time),
                read_time,
                sensor_time_us: Some(sensor_time_us(row.t)),
                wrench: self.mounting.apply(&SensorWrench::from_array(row.wrench)),
                status: SensorStatus(0),
                sequence: self.counters.rows,
            });
            self.counters.rows += 1;
            self.counters.first_t.get_or_insert(row.t);
            self.counters.last_t = Some(row.t);
            if !self.realtime {
                break;
            }
        }
        Ok(out.len() - before)
    }

    /// Where the reader is: reading, ended, or failed.
    pub fn state(&self) -> &CsvState {
        &self.state
    }

    /// The counts so far.
    pub fn counters(&self) -> CsvCounters {
        self.counters
    }

    /// The sample period, s: the median interval of the first rows.
    pub fn sample_period(&self) -> f64 {
        self.period
    }

    /// The columns of the header that are not read (none without a header).
    pub fn ignored_columns(&self) -> &[String] {
        &self.ignored
    }

    /// True when the file has a header.
    pub fn has_header(&self) -> bool {
        self.header
    }

    /// A name for messages: the file, and whether it plays in real time.
    pub fn describe(&self) -> String {
        format!(
            "CSV file {}{}",
            self.name,
            if self.realtime {
                " (real time)"
            } else {
                " (as fast as estimated)"
            }
        )
    }
}

/// A row's time as a sensor's µs counter, wrapping at 2³² as a Bota sensor's does.
pub fn sensor_time_us(t: f64) -> u32 {
    ((t * 1e6).round() as i64).rem_euclid(1 << 32) as u32
}

/// A blank or comment line.
fn passed_over(line: &[u8]) -> bool {
    match line.iter().find(|&&b| b != b' ' && b != b'\t') {
        None => true,
        Some(&b) => b == b'#',
    }
}

/// A field as a number (trimmed of spaces and tabs), `None` when it is not one.
fn number(field: &[u8]) -> Option<f64> {
    let text = std::str::from_utf8(field).ok()?;
    text.trim_matches([' ', '\t']).parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reader(text: &str) -> Result<CsvReader, CsvError> {
        CsvReader::from_reader(
            "test.csv".into(),
            Box::new(std::io::Cursor::new(text.as_bytes().to_vec())),
            false,
            Mounting::default(),
        )
    }

    fn all(r: &mut CsvReader) -> Result<Vec<WrenchSample>, CsvError> {
        let mut out = Vec::with_capacity(8);
        let mut v = Vec::new();
        loop {
            out.clear();
            r.poll(Duration::ZERO, &mut out)?;
            if out.is_empty() {
                return Ok(v);
            }
            v.extend_from_slice(&out);
        }
    }

    #[test]
    fn a_header_in_any_order_and_extra_columns() {
        let mut r =
            reader("# a log\nFX, t ,fy,fz,note,mx,my,mz\r\n1,0.5,2,3,x,4,5,6\r\n\n2,0.75,0,0,y,0,0,0\n").unwrap();
        assert!(r.has_header());
        assert_eq!(r.ignored_columns(), ["note"]);
        assert_eq!(r.sample_period(), 0.25);
        let v = all(&mut r).unwrap();
        assert_eq!(v.len(), 2);
        assert_eq!(v[0].wrench.to_array(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(v[0].sensor_time_us, Some(500_000));
        assert_eq!((v[1].sequence, v[1].sensor_time_us), (1, Some(750_000)));
        assert_eq!(r.state(), &CsvState::Ended);
        assert_eq!(r.counters().lines, 5);
    }

    #[test]
    fn bad_lines_name_their_line() {
        let cases = [
            ("0,1,2,3,4,5,6\n1,1,2,3,4,5\n", 2, "6 fields, expected 7"),
            ("0,1,2,3,4,5,6\n\n1,1,2,x,4,5,6\n", 3, "column fz \"x\" is not a number"),
            ("0,1,2,3,4,5,6\n1,1,2,3,NaN,5,6\n", 2, "column mx is NaN"),
            ("0,1,2,3,4,5,6\n1,1,2,3,4,5,inf\n", 2, "column mz is inf"),
            ("0,1,2,3,4,5,6\n0,1,2,3,4,5,6\n", 2, "does not come after"),
            ("t,fx,fy,fz,mx,my\n", 1, "lacks the column mz"),
            ("t,fx,fy,fz,mx,my,mz,fx\n", 1, "names column fx twice"),
        ];
        for (text, line, says) in cases {
            let e = reader(text).err().unwrap_or_else(|| panic!("{text:?} accepted"));
            assert_eq!(e.line(), Some(line), "{text:?}: {e}");
            assert!(e.to_string().starts_with(&format!("test.csv:{line}: ")), "{e}");
            assert!(e.to_string().contains(says), "{text:?}: {e}");
        }
        assert!(matches!(reader("# nothing\n\n"), Err(CsvError::Empty { .. })));
        assert!(matches!(reader("t,fx,fy,fz,mx,my,mz\n"), Err(CsvError::Empty { .. })));
    }

    #[test]
    fn a_line_without_end_is_read_only_to_the_bound() {
        let mut text = String::from("0,0,0,0,0,0,0\n");
        text.push_str(&"1".repeat(MAX_LINE + 1));
        let e = reader(&text).err().unwrap();
        assert_eq!(e.line(), Some(2), "{e}");
        let mut ok = String::from("0,0,0,0,0,0,");
        ok.push_str(&"0".repeat(MAX_LINE - ok.len()));
        assert_eq!(all(&mut reader(&ok).unwrap()).unwrap().len(), 1);
    }

    #[test]
    fn a_bad_row_after_the_first_rows_fails_the_poll_that_reaches_it() {
        let mut text = String::new();
        for i in 0..100 {
            text.push_str(&format!("{},0,0,0,0,0,0\n", i as f64 * 1e-3));
        }
        text.push_str("1,0,0\n");
        let mut r = reader(&text).unwrap();
        assert!((r.sample_period() - 1e-3).abs() < 1e-12);
        let e = all(&mut r).err().unwrap();
        assert_eq!(e.line(), Some(101));
        assert_eq!(r.counters().rows, 100);
        assert!(matches!(r.state(), CsvState::Failed(m) if m.contains(":101: ")));
        let mut out = Vec::with_capacity(1);
        assert_eq!(r.poll(Duration::ZERO, &mut out).unwrap(), 0);
    }

    #[test]
    fn sensor_time_wraps_as_a_counter() {
        assert_eq!(sensor_time_us(1.5), 1_500_000);
        assert_eq!(sensor_time_us(4294.967296), 0);
        assert_eq!(sensor_time_us(-1e-6), u32::MAX);
    }

    #[test]
    fn spec() {
        let c = CsvConfig::from_spec("a,b.csv,realtime").unwrap();
        assert_eq!((c.path, c.realtime), (PathBuf::from("a,b.csv"), true));
        assert!(!CsvConfig::from_spec("log.csv").unwrap().realtime);
        assert!(CsvConfig::from_spec(",realtime").is_err());
    }
}
