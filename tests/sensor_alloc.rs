//! The per-sample paths allocate nothing: decoding frames (clean and faulty),
//! the ack scanner, and the mounting.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use rodshape::sensor::bota::{AckScanner, BotaDecoder, BotaFrame};
use rodshape::sensor::robotiq::{RobotiqDecoder, RobotiqFrame};
use rodshape::sensor::{FrameDecoder, Mounting, SensorWrench};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn decoding_and_mounting_allocate_nothing() {
    // Build every input first; only the decoding is counted.
    let mut bota_stream = Vec::new();
    let mut robotiq_stream = Vec::new();
    for i in 0..500u32 {
        let mut b = BotaFrame {
            timestamp_us: 1250 * i,
            force: [i as f32, 0.5, -0.5],
            ..BotaFrame::default()
        }
        .encode();
        let mut r = RobotiqFrame {
            counts: [i as i16, 2, 3, 4, 5, 6],
        }
        .encode();
        if i % 7 == 0 {
            b[(i as usize) % 37] ^= 0x10;
            r[(i as usize) % 16] ^= 0x10;
        }
        bota_stream.extend(b);
        robotiq_stream.extend(r);
        bota_stream.extend([0xAA, 0x00, 0xAA]);
    }
    let mounting = Mounting::from_toml_str(include_str!("../calib/example-calib.toml")).unwrap();
    let mut bota = BotaDecoder::with_sample_period_us(1250.0);
    let mut robotiq = RobotiqDecoder::new();
    let mut acks = AckScanner::new();
    let mut sum = 0.0;

    let before = ALLOCATIONS.load(Ordering::Relaxed);
    bota.push_slice(&bota_stream, |f| sum += mounting.apply(&f.wrench).force.x);
    robotiq.push_slice(&robotiq_stream, |f| sum += mounting.apply(&f.wrench).moment.y);
    for b in &bota_stream {
        if acks.push(*b).is_some() {
            sum += 1.0;
        }
    }
    sum += mounting.reading_for(&mounting.apply(&SensorWrench::ZERO)).force.z;
    let after = ALLOCATIONS.load(Ordering::Relaxed);

    assert_eq!(after - before, 0, "the per-sample paths allocated");
    assert!(sum.is_finite());
    assert!(bota.counters().frames > 400 && robotiq.counters().frames > 400);
}
