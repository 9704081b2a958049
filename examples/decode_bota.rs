//! A sensor codec on its own: the Bota binary frame of `docs/PROTOCOLS.md`'s test
//! vector, fed byte by byte (behind some line noise) into the sans-I/O decoder.
//!
//!     cargo run --example decode_bota

use rodshape::sensor::FrameDecoder;
use rodshape::sensor::bota::BotaDecoder;

/// Status 0, F = (1, -2, 3) N, M = (0.1, 0.2, 0.3) N·m, timestamp 123456 µs, 25 °C.
const FRAME: [u8; 37] = [
    0xaa, 0x00, 0x00, 0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0xc0, 0x00, 0x00, 0x40, 0x40, 0xcd, 0xcc, 0xcc, 0x3d,
    0xcd, 0xcc, 0x4c, 0x3e, 0x9a, 0x99, 0x99, 0x3e, 0x40, 0xe2, 0x01, 0x00, 0x00, 0x00, 0xc8, 0x41, 0xb0, 0x7f,
];

fn main() {
    let mut decoder = BotaDecoder::new();
    // Garbage first (an 0xAA inside it too): the decoder resynchronises on the CRC.
    let mut bytes = vec![0x13, 0xaa, 0x37, 0x00];
    bytes.extend_from_slice(&FRAME);
    let mut frames = Vec::new();
    decoder.push_slice(&bytes, |f| frames.push(f));

    for f in &frames {
        let [fx, fy, fz, mx, my, mz] = f.wrench.to_array();
        println!(
            "force ({fx:.3}, {fy:.3}, {fz:.3}) N, moment ({mx:.3}, {my:.3}, {mz:.3}) N·m, \
             sensor time {:?} µs, {:?} °C, status {:#06x}",
            f.sensor_time_us, f.temperature, f.status.0
        );
    }
    println!("{}", decoder.counters());
}
