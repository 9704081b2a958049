//! The handshakes on an open port: configuring and starting a Bota, starting and stopping a Robotiq, reading acknowledgements between frames.

#[allow(unused_imports)]
use super::*;

/// The synchronous part: commands, acknowledgements and stops, before the
/// thread starts and after it ended.
pub(super) struct Session<'a> {
    pub(super) config: &'a ReaderConfig,
    pub(super) conn: &'a mut Connection,
    pub(super) state: &'a mut State,
}

/// A failed read or write, with the port, the baud rate and the last bytes received.
pub(super) fn io_error(config: &ReaderConfig, state: &State, e: &std::io::Error) -> ReaderError {
    ReaderError::Io {
        port: config.port.clone(),
        baud: config.baud,
        message: e.to_string(),
        last_received: state.last.describe(),
    }
}

impl Session<'_> {
    pub(super) fn io_error(&self, e: &std::io::Error) -> ReaderError {
        io_error(self.config, self.state, e)
    }

    pub(super) fn io<T>(
        &mut self,
        f: impl FnOnce(&mut dyn SerialPort) -> std::io::Result<T>,
    ) -> Result<T, ReaderError> {
        f(self.conn.port.as_mut()).map_err(|e| self.io_error(&e))
    }

    /// Decodes bytes into the pending queue (frames that arrive while commanding).
    pub(super) fn feed(&mut self, bytes: &[u8], read_time: Instant) -> usize {
        let mut batch = Vec::with_capacity(bytes.len() / robotiq::FRAME_LEN.min(bota::FRAME_LEN) + 1);
        let n = decode(self.config, self.conn, self.state, bytes, read_time, &mut batch);
        self.state.timing.map_batch(&mut batch);
        for s in batch {
            if self.state.pending.len() == PENDING_CAP {
                self.state.pending.pop_front();
                self.state.counters.skipped += 1;
            }
            self.state.pending.push_back(s);
        }
        n
    }

    /// Reads once; `Ok(0)` on a timeout.
    pub(super) fn read(&mut self, buf: &mut [u8]) -> Result<usize, ReaderError> {
        match self.conn.port.read(buf) {
            Ok(n) => {
                self.state.last.push(&buf[..n]);
                Ok(n)
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut || e.kind() == std::io::ErrorKind::WouldBlock => Ok(0),
            Err(e) => Err(self.io_error(&e)),
        }
    }

    pub(super) fn write_slow(&mut self, bytes: &[u8]) -> Result<(), ReaderError> {
        let gap = self.config.char_gap;
        for b in bytes {
            self.io(|p| {
                p.write_all(std::slice::from_ref(b))?;
                p.flush()
            })?;
            std::thread::sleep(gap);
        }
        Ok(())
    }

    /// Sends a Bota command and waits for its acknowledgement; returns the bytes
    /// received after the acknowledgement (the start of the stream after `R`).
    /// While streaming, frames before the acknowledgement are decoded as usual.
    pub(super) fn command(&mut self, cmd: &BotaCommand) -> Result<Vec<u8>, ReaderError> {
        let text = cmd.to_ascii();
        self.write_slow(text.as_bytes())?;
        if !cmd.is_acknowledged() {
            return Ok(Vec::new());
        }
        let start = Instant::now();
        let mut scanner = AckScanner::new();
        // Bytes that may be the start of an acknowledgement are held back from
        // the frame decoder: an ack must not count as skipped bytes or a sync loss.
        let mut held = [0u8; bota::MAX_ACK_LEN + 1];
        let mut held_len = 0;
        let mut buf = [0u8; 4096];
        loop {
            let n = self.read(&mut buf)?;
            let now = Instant::now();
            for i in 0..n {
                let b = buf[i];
                let ack = scanner.push(b);
                held[held_len] = b;
                held_len += 1;
                if let Some(ack) = ack {
                    held_len = 0;
                    if ack.letter != cmd.letter() {
                        continue;
                    }
                    if !ack.is_ok() {
                        return Err(ReaderError::Rejected {
                            port: self.config.port.clone(),
                            command: text,
                            code: ack.code,
                        });
                    }
                    self.conn.skip_line_end = true;
                    return Ok(buf[i + 1..n].to_vec());
                }
                let keep = scanner.pending_len().min(held_len);
                if keep < held_len {
                    let done = held_len - keep;
                    let chunk = held;
                    self.feed(&chunk[..done], now);
                    held.copy_within(done..held_len, 0);
                    held_len = keep;
                }
            }
            if start.elapsed() > self.config.ack_timeout {
                return Err(ReaderError::NoAck {
                    port: self.config.port.clone(),
                    baud: self.config.baud,
                    command: text,
                    waited_ms: start.elapsed().as_millis() as u64,
                    last_received: self.state.last.describe(),
                });
            }
        }
    }

    pub(super) fn start_bota(&mut self) -> Result<Vec<u8>, ReaderError> {
        // The first `C` may land while the device is booting or streaming: try it a few times.
        let mut tries = 0;
        loop {
            match self.command(&BotaCommand::ConfigMode) {
                Ok(_) => break,
                Err(ReaderError::NoAck { .. }) if tries < 2 => tries += 1,
                Err(e) => return Err(e),
            }
        }
        self.command(&BotaCommand::binary_at(self.config.baud)?)?;
        self.command(&BotaCommand::filter(self.config.sinc)?)?;
        // Frames decoded while in config mode are from an earlier stream: not this one.
        self.reset_stream();
        self.command(&BotaCommand::RunMode)
    }

    pub(super) fn reset_stream(&mut self) {
        self.conn.decoder.reset(self.config.sample_period_us());
        self.conn.sequence = 0;
        self.state.pending.clear();
        self.state.counters = ReaderCounters::default();
    }

    /// Sends the 0xFF stop and waits for the line to fall silent.
    pub(super) fn stop_robotiq(&mut self) -> Result<(), ReaderError> {
        self.io(|p| {
            p.write_all(&robotiq::STOP)?;
            p.flush()
        })?;
        let silence = Duration::from_millis(robotiq::STOP_SILENCE_MS);
        let start = Instant::now();
        let mut last_byte = Instant::now();
        let mut buf = [0u8; 4096];
        loop {
            let n = self.read(&mut buf)?;
            let now = Instant::now();
            if n > 0 {
                self.feed(&buf[..n], now);
                last_byte = now;
            } else if now - last_byte >= silence {
                return Ok(());
            }
            if now - start > self.config.ack_timeout + silence {
                return Err(ReaderError::NoStop {
                    port: self.config.port.clone(),
                    baud: self.config.baud,
                    waited_ms: (now - start).as_millis() as u64,
                    last_received: self.state.last.describe(),
                });
            }
        }
    }

    pub(super) fn start_robotiq(&mut self) -> Result<Vec<u8>, ReaderError> {
        self.stop_robotiq()?;
        self.reset_stream();
        let request = robotiq::start_stream_request();
        let reply = robotiq::start_stream_reply();
        self.io(|p| {
            p.write_all(&request)?;
            p.flush()
        })?;
        let start = Instant::now();
        let mut matched = 0;
        let mut buf = [0u8; 4096];
        loop {
            let n = self.read(&mut buf)?;
            for (i, b) in buf[..n].iter().enumerate() {
                // The reply has no repeated prefix, so a mismatch restarts at this byte.
                matched = if *b == reply[matched] {
                    matched + 1
                } else {
                    usize::from(*b == reply[0])
                };
                if matched == reply.len() {
                    return Ok(buf[i + 1..n].to_vec());
                }
            }
            if start.elapsed() > self.config.ack_timeout {
                return Err(ReaderError::NoAck {
                    port: self.config.port.clone(),
                    baud: self.config.baud,
                    command: describe_bytes(&request),
                    waited_ms: start.elapsed().as_millis() as u64,
                    last_received: self.state.last.describe(),
                });
            }
        }
    }
}
