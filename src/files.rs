//! Reading and writing the files rodshape is given, one way everywhere:
//!
//! - [`read_bounded`] / [`read_to_string_bounded`]: a file read reads at most its limit
//!   plus one byte, so `/dev/zero`, a FIFO or a file growing while it is read is refused
//!   with the limit named instead of filling the memory.
//! - [`write_atomic`]: a file written is complete or not there: a temporary file in the
//!   same folder, written and synced, renamed over the target, the folder synced (a kill
//!   or a power cut leaves the old file or the new one, never an empty one).
//! - [`create_backup`]: a copy `FILE.bak`, or `FILE.bak.1`, `FILE.bak.2`, ... when that
//!   exists: a backup is never written over, and a name that exists (a symbolic link
//!   included) is never followed.
//! - [`FileId`]: a file by device and inode, to tell an output from every input whatever
//!   the path (hard links, symbolic links, `..`).

use std::ffi::OsString;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Largest rod file read, bytes: a rod with a station every 10 µm of a 10 m rod fits in it.
pub const MAX_ROD_FILE: u64 = 16 << 20;

/// Largest calibration, tare, scene or configuration file read, bytes (each is a few
/// tables of numbers).
pub const MAX_SMALL_FILE: u64 = 1 << 20;

/// Largest recording read whole (`replay`, MCAP), bytes.
pub const MAX_RECORDING: u64 = 1 << 30;

/// Largest sample recording `calibrate` reads (JSON lines, calib/IDENTIFICATION.md),
/// bytes: about 1.7 million raw samples, minutes at 7 kHz; a tare or an identification
/// needs seconds of them.
pub const MAX_SAMPLES_FILE: u64 = 256 << 20;

/// Backups tried (`FILE.bak`, `FILE.bak.1`, ... `FILE.bak.999`) before giving up.
pub const MAX_BACKUPS: u32 = 1000;

/// `limit` bytes for a message: `16 MiB`, `1 GiB`, else bytes.
pub fn show_bytes(limit: u64) -> String {
    match limit {
        n if n >= 1 << 30 && n % (1 << 30) == 0 => format!("{} GiB", n >> 30),
        n if n >= 1 << 20 && n % (1 << 20) == 0 => format!("{} MiB", n >> 20),
        n if n >= 1 << 10 && n % (1 << 10) == 0 => format!("{} KiB", n >> 10),
        n => format!("{n} bytes"),
    }
}

/// Reads the file at `path`, at most `limit` bytes: a longer one (or one that never
/// ends, `/dev/zero`) is an error of kind `InvalidData` saying the limit, read no
/// further than one byte past it.
pub fn read_bounded(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    let mut file = std::fs::File::open(path)?;
    // The size is a hint (0 for a device or a FIFO); the read stops past the limit anyway,
    // and the buffer never grows beyond the limit plus one byte.
    let most = usize::try_from(limit.saturating_add(1)).unwrap_or(usize::MAX);
    let hint = file.metadata().map_or(0, |m| m.len());
    let mut cap = usize::try_from(hint.saturating_add(1))
        .unwrap_or(most)
        .clamp(8192.min(most), most);
    let mut bytes = Vec::new();
    loop {
        bytes.reserve_exact(cap - bytes.len());
        // Fills the buffer to `cap` at most (no growth of its own: `take` ends there).
        (&mut file).take((cap - bytes.len()) as u64).read_to_end(&mut bytes)?;
        if bytes.len() < cap {
            return Ok(bytes);
        }
        if cap == most {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!(
                    "more than the limit of {} for this file (read no further)",
                    show_bytes(limit)
                ),
            ));
        }
        cap = cap.saturating_mul(2).min(most);
    }
}

/// [`read_bounded`], as UTF-8 text (not UTF-8: an error of kind `InvalidData`).
pub fn read_to_string_bounded(path: &Path, limit: u64) -> std::io::Result<String> {
    String::from_utf8(read_bounded(path, limit)?).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// Longest TOML error message given as the parser renders it (with the line it quotes);
/// past it, the line and column and the message only: a file of one 10 MB line must not
/// be echoed back.
pub const MAX_TOML_ERROR: usize = 2000;

/// A TOML parse error of `text` for a message, bounded: as the parser renders it, or
/// (past [`MAX_TOML_ERROR`] characters) `line L, column C: MESSAGE` without the quoted input.
pub fn toml_error(text: &str, e: &toml::de::Error) -> String {
    let shown = e.to_string();
    if shown.len() <= MAX_TOML_ERROR {
        return shown;
    }
    let message: String = e.message().chars().take(MAX_TOML_ERROR).collect();
    match e.span() {
        Some(span) => {
            let before = &text.as_bytes()[..span.start.min(text.len())];
            let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
            let column = 1 + before.iter().rev().take_while(|&&b| b != b'\n').count();
            format!("TOML parse error at line {line}, column {column}: {message}")
        }
        None => format!("TOML parse error: {message}"),
    }
}

/// A file's identity: its device and inode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FileId {
    dev: u64,
    ino: u64,
}

impl FileId {
    /// The identity of the file `path` names (a symbolic link followed); `None` when there
    /// is none (the file does not exist yet).
    pub fn of(path: &Path) -> Option<Self> {
        use std::os::unix::fs::MetadataExt;
        std::fs::metadata(path).ok().map(|m| Self {
            dev: m.dev(),
            ino: m.ino(),
        })
    }
}

/// The first of `inputs` (`(flag, path)`) that is the same file as `output` (by device and
/// inode: a hard link, a symbolic link or another spelling of its path), if any.
pub fn same_as_input<'a>(output: &Path, inputs: &[(&'a str, &'a Path)]) -> Option<(&'a str, &'a Path)> {
    let out = FileId::of(output)?;
    inputs.iter().copied().find(|(_, p)| FileId::of(p) == Some(out))
}

/// The file a path writes to: the target of a symbolic link (each link followed), so a
/// rename replaces the file, not the link.
fn resolve(path: &Path) -> PathBuf {
    let mut p = path.to_path_buf();
    for _ in 0..40 {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => match std::fs::read_link(&p) {
                Ok(target) => {
                    p = match p.parent() {
                        Some(dir) if target.is_relative() => dir.join(target),
                        _ => target,
                    }
                }
                Err(_) => return p,
            },
            _ => return p,
        }
    }
    p
}

/// The folder holding `path` (`.` for a bare name).
fn folder(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Syncs a folder, so a rename or a new name in it is on disk.
fn sync_folder(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

/// Creates a new file `path` (`O_EXCL`: never an existing name, never through a symbolic
/// link), writes `bytes`, syncs it.
fn write_new(path: &Path, bytes: &[u8]) -> std::io::Result<std::fs::File> {
    let mut f = std::fs::OpenOptions::new().write(true).create_new(true).open(path)?;
    f.write_all(bytes)?;
    f.sync_all()?;
    Ok(f)
}

/// Writes `bytes` to `path` atomically: into a new temporary file beside it
/// (`.NAME.tmp-PID-N`), synced, given the old file's permissions when there was one,
/// renamed over `path` (a symbolic link's target, not the link), and the folder synced.
/// On an error the temporary file is removed and `path` is as it was.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let target = resolve(path);
    let dir = folder(&target);
    let name = target
        .file_name()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"))?;
    let mut n = 0u32;
    let (temp, file) = loop {
        let mut temp_name = OsString::from(".");
        temp_name.push(name);
        temp_name.push(format!(".tmp-{}-{n}", std::process::id()));
        let temp = dir.join(temp_name);
        match std::fs::OpenOptions::new().write(true).create_new(true).open(&temp) {
            Ok(f) => break (temp, f),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && n < 100 => n += 1,
            Err(e) => return Err(e),
        }
    };
    let written = (|| {
        let mut file = file;
        file.write_all(bytes)?;
        if let Ok(m) = std::fs::metadata(&target) {
            file.set_permissions(m.permissions())?;
        }
        file.sync_all()?;
        drop(file);
        std::fs::rename(&temp, &target)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&temp);
        return Err(e);
    }
    sync_folder(dir)
}

/// Keeps `bytes` (the old content of `path`) as a new backup beside it: `path.bak`, or the
/// first of `path.bak.1`, `path.bak.2`, ... that does not exist. An existing name, a
/// symbolic link included, is never written through. Returns the backup's path.
pub fn create_backup(path: &Path, bytes: &[u8]) -> std::io::Result<PathBuf> {
    let mut base = path.as_os_str().to_owned();
    base.push(".bak");
    for k in 0..MAX_BACKUPS {
        let mut name = base.clone();
        if k > 0 {
            name.push(format!(".{k}"));
        }
        let backup = PathBuf::from(name);
        match write_new(&backup, bytes) {
            Ok(_) => {
                sync_folder(folder(&backup))?;
                return Ok(backup);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::new(
        std::io::ErrorKind::AlreadyExists,
        format!(
            "{}.bak to {}.bak.{}: all {MAX_BACKUPS} backup names are taken; remove old backups",
            path.display(),
            path.display(),
            MAX_BACKUPS - 1
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rodshape-files-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_read_stops_one_byte_past_the_limit() {
        let e = read_bounded(Path::new("/dev/zero"), 1 << 20).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert!(e.to_string().contains("1 MiB"), "{e}");
        let d = dir("read");
        let f = d.join("f");
        std::fs::write(&f, b"12345").unwrap();
        assert_eq!(read_bounded(&f, 5).unwrap(), b"12345");
        assert!(read_bounded(&f, 4).is_err());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn backups_are_numbered_and_links_not_followed() {
        let d = dir("backup");
        let f = d.join("c.toml");
        std::fs::write(&f, b"new").unwrap();
        let victim = d.join("victim");
        std::fs::write(&victim, b"keep").unwrap();
        std::os::unix::fs::symlink(&victim, d.join("c.toml.bak")).unwrap();
        let b1 = create_backup(&f, b"one").unwrap();
        let b2 = create_backup(&f, b"two").unwrap();
        assert_eq!(b1, d.join("c.toml.bak.1"));
        assert_eq!(b2, d.join("c.toml.bak.2"));
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep");
        assert_eq!(std::fs::read(&b1).unwrap(), b"one");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_atomic_write_replaces_the_link_target_and_leaves_no_temporary() {
        let d = dir("atomic");
        let real = d.join("real");
        std::fs::write(&real, b"old").unwrap();
        let link = d.join("link");
        std::os::unix::fs::symlink("real", &link).unwrap();
        write_atomic(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read(&real).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 2);
        assert_eq!(FileId::of(&link), FileId::of(&real));
        std::fs::hard_link(&real, d.join("hard")).unwrap();
        assert_eq!(
            same_as_input(&d.join("hard"), &[("--a", &link)]).map(|(f, _)| f),
            Some("--a")
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
