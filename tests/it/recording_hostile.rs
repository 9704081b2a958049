//! Damaged and hostile MCAP recordings, built for real from a recording of the real daemon
//! and read by the real `rodshape replay`: a record claiming 1e12 or 1e9 bytes, a chunk
//! claiming to inflate (or inflating) to 256 MiB, one flipped bit in a chunk, in a chunk's
//! length, outside the chunks. Each is refused with a message, or salvaged and said, with
//! the replay's peak memory (the kernel's `ru_maxrss` of that child) bounded.

use crate::common::{ScratchDir, output_and_peak_rss, rodshape};

use std::io::Write;
use std::path::Path;

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const CHUNK: u8 = 0x06;
const DATA_END: u8 = 0x0F;

/// Far under the 983 MB and 515 MB the hostile files took before, far over what a replay
/// of these short recordings needs (about 10 MB).
const MEMORY: u64 = 120 << 20;

/// A recording of the daemon on its embedded simulated sensor, `seconds` long.
fn recording(dir: &Path, seconds: &str) -> Vec<u8> {
    let path = dir.join("run.mcap");
    let out = rodshape()
        .args([
            "run",
            "--output",
            "none",
            "--stats-every",
            "0",
            "--duration",
            seconds,
            "--record",
        ])
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::read(&path).unwrap()
}

/// The top-level records of an MCAP file up to its data end: (offset, opcode, body length).
fn records(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
    assert_eq!(&bytes[..8], MAGIC);
    let mut out = Vec::new();
    let mut at = 8;
    loop {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        out.push((at, op, len));
        if op == DATA_END {
            return out;
        }
        at += 9 + len;
    }
}

fn record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut r = vec![op];
    r.extend_from_slice(&(body.len() as u64).to_le_bytes());
    r.extend_from_slice(body);
    r
}

/// A zstd chunk record of `inflated` bytes (zeros: a valid chunk's records are never
/// reached) that claims `claimed` bytes, its CRC that of the zeros.
fn zero_chunk(inflated: usize, claimed: u64) -> Vec<u8> {
    let mut enc = zstd::stream::Encoder::new(Vec::new(), 19).unwrap();
    let zeros = vec![0u8; 1 << 20];
    let crc32 = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
    let mut crc = crc32.digest();
    for _ in 0..inflated >> 20 {
        enc.write_all(&zeros).unwrap();
        crc.update(&zeros);
    }
    let compressed = enc.finish().unwrap();
    let mut body = Vec::new();
    body.extend_from_slice(&0u64.to_le_bytes());
    body.extend_from_slice(&0u64.to_le_bytes());
    body.extend_from_slice(&claimed.to_le_bytes());
    body.extend_from_slice(&crc.finalize().to_le_bytes());
    body.extend_from_slice(&4u32.to_le_bytes());
    body.extend_from_slice(b"zstd");
    body.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
    body.extend_from_slice(&compressed);
    record(CHUNK, &body)
}

/// `rodshape replay --quiet` of `bytes` written to `dir/name`: (exit code, stderr, peak RSS).
fn replay(dir: &Path, name: &str, bytes: &[u8]) -> (Option<i32>, String, u64) {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    let (out, rss) = output_and_peak_rss(rodshape().args(["replay", "--quiet"]).arg(&path));
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        rss,
    )
}

#[test]
fn a_record_claiming_1e12_or_1e9_bytes_is_refused_with_a_message_in_bounded_memory() {
    let dir = ScratchDir::new("hostile-claims");
    let bytes = recording(&dir, "1");
    let recs = records(&bytes);
    let first_chunk = recs.iter().find(|r| r.1 == CHUNK).unwrap();
    for claim in [1_000_000_000_000u64, 1_000_000_000] {
        // The file up to its first chunk, then a chunk header claiming `claim` bytes and a
        // few kilobytes of what a chunk holds.
        let mut hostile = bytes[..first_chunk.0 + 1].to_vec();
        hostile.extend_from_slice(&claim.to_le_bytes());
        hostile.extend_from_slice(&bytes[first_chunk.0 + 9..first_chunk.0 + 9 + 4096]);
        let (code, stderr, rss) = replay(&dir, "claim.mcap", &hostile);
        assert_eq!(code, Some(1), "claim {claim}: not a clean refusal: {stderr}");
        assert!(
            stderr.contains(&format!("claims {claim} bytes, more than the limit of 67108864")),
            "claim {claim}: {stderr}"
        );
        assert!(rss < MEMORY, "claim {claim}: the replay took {} MB", rss >> 20);
    }
}

#[test]
fn a_chunk_inflating_to_256_mib_is_refused_and_the_rest_is_used() {
    let dir = ScratchDir::new("hostile-inflate");
    let bytes = recording(&dir, "1");
    let whole = rodshape::recording::mcap::read_recording(&bytes, "run.mcap").unwrap();
    let data_end = records(&bytes).last().unwrap().0;
    // A 256 MiB chunk that says so, and one that claims 1 MiB: each about 10 KB on disk,
    // put before the data end of a whole recording.
    for (claimed, why) in [
        (
            256u64 << 20,
            "claims to inflate to 268435456 bytes, more than the limit of 67108864",
        ),
        (1 << 20, "does not inflate to the 1048576 bytes it claims"),
    ] {
        let bomb = zero_chunk(256 << 20, claimed);
        assert!(bomb.len() < 64 << 10, "{} bytes", bomb.len());
        let mut hostile = bytes[..data_end].to_vec();
        hostile.extend_from_slice(&bomb);
        hostile.extend_from_slice(&bytes[data_end..]);
        let (code, stderr, rss) = replay(&dir, "bomb.mcap", &hostile);
        assert_eq!(code, Some(0), "claimed {claimed}: {stderr}");
        assert!(stderr.contains(why), "claimed {claimed}: {stderr}");
        assert!(stderr.contains("1 of "), "claimed {claimed}: {stderr}");
        let n = whole.wrenches.len();
        assert!(
            stderr.contains(&format!("{n} wrench samples")),
            "claimed {claimed}: {stderr}"
        );
        assert!(rss < MEMORY, "claimed {claimed}: the replay took {} MB", rss >> 20);
    }
}

#[test]
fn one_flipped_bit_in_a_chunk_loses_that_chunk_only_and_the_replay_says_so() {
    let dir = ScratchDir::new("flipped-bit");
    let bytes = recording(&dir, "3");
    let whole = rodshape::recording::mcap::read_recording(&bytes, "run.mcap").unwrap();
    assert!(whole.damage.is_none() && whole.truncated.is_none());
    let chunks: Vec<_> = records(&bytes).into_iter().filter(|r| r.1 == CHUNK).collect();
    assert!(chunks.len() >= 3, "{} chunks", chunks.len());
    let (at, _, len) = chunks[chunks.len() / 2];

    // A bit in the middle of the chunk's compressed records.
    let mut flipped = bytes.clone();
    flipped[at + 9 + len / 2] ^= 0x10;
    let back = rodshape::recording::mcap::read_recording(&flipped, "flipped.mcap").unwrap();
    let d = back.damage.as_ref().expect("the damage is reported");
    assert_eq!((d.bad_chunks, d.good_chunks), (1, chunks.len() as u64 - 1), "{d}");
    assert!(d.places[0].contains(&format!("the chunk at byte {at}")), "{d}");
    // Every raw sample of the other chunks, in order: the file's minus one run of them.
    let lost = whole.wrenches.len() - back.wrenches.len();
    assert!(lost > 0);
    let cut = back
        .wrenches
        .iter()
        .zip(&whole.wrenches)
        .take_while(|(a, b)| a == b)
        .count();
    assert_eq!(back.wrenches[cut..], whole.wrenches[cut + lost..]);
    let (code, stderr, _) = replay(&dir, "flipped.mcap", &flipped);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "1 of {} chunks skipped ({} bytes); the {} whole chunks are used",
            chunks.len(),
            9 + len,
            chunks.len() - 1
        )),
        "{stderr}"
    );
    assert!(
        stderr.contains(&format!("{} wrench samples", back.wrenches.len())),
        "{stderr}"
    );

    // A bit in the chunk's length: its framing is lost, the next whole chunk is found.
    let mut framing = bytes.clone();
    framing[at + 3] ^= 0x01;
    let back = rodshape::recording::mcap::read_recording(&framing, "framing.mcap").unwrap();
    let d = back.damage.as_ref().expect("the damage is reported");
    assert!(d.places[0].contains(&format!("the record at byte {at}")), "{d}");
    assert_eq!(d.good_chunks, chunks.len() as u64 - 1, "{d}");
    assert_eq!(back.wrenches.len(), whole.wrenches.len() - lost, "{d}");

    // A bit outside the chunks (the data end's CRC): said, and nothing lost.
    let data_end = records(&bytes).last().unwrap().0;
    let mut outside = bytes.clone();
    outside[data_end + 9] ^= 0x01;
    let back = rodshape::recording::mcap::read_recording(&outside, "outside.mcap").unwrap();
    let d = back.damage.as_ref().expect("the damage is reported");
    assert!(d.bad_chunks == 0 && d.outside_chunks.is_some(), "{d}");
    assert_eq!(back.wrenches, whole.wrenches);
    assert_eq!(back.shapes, whole.shapes);
}
