//! Where the library's messages go: the library logs through the `log` facade, and the
//! command line prints them on stderr, one line each, as `rodshape: MESSAGE`. Only the
//! crate's own messages (target `rodshape...`): a dependency's (RustDDS logs its discovery)
//! stay quiet.

/// The command line's logger.
struct Stderr;

impl log::Log for Stderr {
    fn enabled(&self, metadata: &log::Metadata<'_>) -> bool {
        metadata.level() <= log::Level::Info && metadata.target().starts_with("rodshape")
    }

    fn log(&self, record: &log::Record<'_>) {
        if self.enabled(record.metadata()) {
            eprintln!("rodshape: {}", record.args());
        }
    }

    fn flush(&self) {}
}

/// Sends the library's messages to stderr (once, at start).
pub fn init() {
    static LOGGER: Stderr = Stderr;
    // Only fails when a logger is already set, and then that one is kept.
    if log::set_logger(&LOGGER).is_ok() {
        log::set_max_level(log::LevelFilter::Info);
    }
}
