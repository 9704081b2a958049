//! No datagram makes the ATI codec panic, hand on a non-finite wrench or lose count
//! of a byte or a record; clean streams with gaps come out exactly, the gaps counted.
//! The request parser and the XML parser take any input. `RODSHAPE_FUZZ_CASES` sets
//! the cases per target (default 256), as for tests/it/fuzz_long.rs.

use proptest::prelude::*;
use proptest::test_runner::Config;
use rodshape::sensor::ati::{AtiDecoder, AtiStatus, CountsPerUnit, DeviceConfig, MAX_COUNTED_GAP, RdtRecord, Request};

fn config() -> Config {
    Config {
        cases: std::env::var("RODSHAPE_FUZZ_CASES")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(256),
        max_global_rejects: u32::MAX,
        ..Config::default()
    }
}

fn decoder() -> AtiDecoder {
    AtiDecoder::new(CountsPerUnit::new(1e6, 1e6).unwrap())
}

/// Decodes every datagram and checks the accounting invariants.
fn run(datagrams: &[Vec<u8>]) -> (AtiDecoder, Vec<RdtRecord>) {
    let mut d = decoder();
    let mut got = Vec::new();
    for g in datagrams {
        d.push_datagram(g, |f| {
            assert!(f.frame.wrench.is_finite(), "{f:?}");
            assert_eq!(f.frame.status.is_ok(), f.record.status.is_ok());
            got.push(f.record);
        });
    }
    let c = d.counters();
    let bytes: usize = datagrams.iter().map(Vec::len).sum();
    assert_eq!(c.faults.bytes_received as usize, bytes);
    assert_eq!(c.records_decoded * 36 + c.faults.bytes_skipped, bytes as u64, "{c}");
    assert_eq!(c.records_decoded, c.faults.frames + c.out_of_sequence, "{c}");
    assert_eq!(c.datagrams as usize, datagrams.len());
    assert_eq!(c.faults.frames as usize, got.len());
    (d, got)
}

fn any_record() -> impl Strategy<Value = RdtRecord> {
    (
        any::<u32>(),
        any::<u32>(),
        any::<u32>(),
        prop::array::uniform6(any::<i32>()),
    )
        .prop_map(|(r, f, s, c)| RdtRecord {
            rdt_sequence: r,
            ft_sequence: f,
            status: AtiStatus(s),
            counts: c,
        })
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn arbitrary_datagrams_never_panic_and_keep_count(
        datagrams in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..400), 0..60),
    ) {
        run(&datagrams);
    }

    #[test]
    fn arbitrary_records_keep_count(records in prop::collection::vec(any_record(), 0..200), sizes in prop::collection::vec(1usize..12, 1..200)) {
        let mut datagrams = Vec::new();
        let mut rest = records.as_slice();
        for n in sizes.iter().cycle().take(records.len()) {
            if rest.is_empty() {
                break;
            }
            let (head, tail) = rest.split_at((*n).min(rest.len()));
            datagrams.push(head.iter().flat_map(RdtRecord::encode).collect());
            rest = tail;
        }
        run(&datagrams);
    }

    /// A stream with forward gaps (wrapping), packed several records a datagram:
    /// every record comes out unchanged and the gaps are the lost count.
    #[test]
    fn clean_streams_with_gaps_decode_exactly(
        start in any::<u32>(),
        steps in prop::collection::vec(prop_oneof![8 => Just(1u32), 2 => 2u32..50, 1 => 50u32..MAX_COUNTED_GAP], 1..200),
        per_datagram in 1usize..20,
        counts in prop::array::uniform6(any::<i32>()),
    ) {
        let mut seq = start;
        let mut records = Vec::new();
        let mut lost = 0u64;
        for (i, s) in steps.iter().enumerate() {
            if i > 0 {
                seq = seq.wrapping_add(*s);
                lost += u64::from(s - 1);
            }
            records.push(RdtRecord { rdt_sequence: seq, ft_sequence: seq, status: AtiStatus(0), counts });
        }
        let datagrams: Vec<Vec<u8>> = records.chunks(per_datagram).map(|c| c.iter().flat_map(RdtRecord::encode).collect()).collect();
        let (d, got) = run(&datagrams);
        prop_assert_eq!(&got, &records);
        let c = d.counters();
        prop_assert_eq!(c.faults.lost_samples, lost);
        prop_assert_eq!((c.out_of_sequence, c.bad_length, c.device_skipped, c.faults.timestamp_irregular), (0, 0, 0, 0));
    }

    #[test]
    fn requests_and_xml_take_any_input(bytes in prop::collection::vec(any::<u8>(), 0..16), text in "\\PC{0,300}", field in "[a-z]{0,8}", value in "\\PC{0,12}") {
        if let Some(r) = Request::decode(&bytes) {
            prop_assert_eq!(r.encode().to_vec(), bytes);
        }
        let _ = DeviceConfig::from_xml(&text);
        let xml = format!("<netft><cfgcpf>1</cfgcpf><cfgcpt>1</cfgcpt><scfgfu>N</scfgfu><scfgtu>Nm</scfgtu><comrdtrate>1</comrdtrate><{field}>{value}</{field}></netft>");
        if let Ok(c) = DeviceConfig::from_xml(&xml) {
            prop_assert!(c.counts_per_unit().is_ok());
        }
    }
}
