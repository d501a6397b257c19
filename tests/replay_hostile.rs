//! Hostile MCAP files (crafted from a valid log): the replay errs clearly or skips what it cannot use, never
//! panics or aborts, keeps the estimates before the damage, and bounds its memory whatever a length field claims.
//! With `LIEFUSE_HOSTILE_DIR` set, the crafted files are also written there (`scripts/hostile_memory.sh` measures
//! the peak memory of the command-line replay on each).
#![cfg(feature = "mcap")]

use std::collections::BTreeMap;
use std::fs;
use std::io::Cursor;
use std::path::PathBuf;

use liefuse::replay::messages::{self, Header, Imu, MagneticField, Quaternion, Time, Vector3};
use liefuse::replay::{replay_stream, ReplayError, ReplayOptions, Summary};

/// A valid log: 200 IMU and magnetometer messages at 100 Hz at rest, IMU on CDR, plus `extra` JSON messages of
/// the IMU schema on `/imu_json` after the 100th (never the IMU topic: the CDR channel comes first).
fn valid_log(compression: Option<mcap::Compression>, schema_bytes: usize, json_extra: &[Vec<u8>]) -> Vec<u8> {
    let options = mcap::WriteOptions::new().compression(compression).chunk_size(Some(4096));
    let mut w = options.create(Cursor::new(Vec::new())).unwrap();
    let schema_text = vec![b'#'; schema_bytes];
    let imu_schema = w.add_schema("sensor_msgs/msg/Imu", "ros2msg", &schema_text).unwrap();
    let mag_schema = w.add_schema("sensor_msgs/msg/MagneticField", "ros2msg", b"").unwrap();
    let json_schema = w.add_schema("sensor_msgs/msg/Imu", "jsonschema", b"{}").unwrap();
    let imu = w.add_channel(imu_schema, "/imu", "cdr", &BTreeMap::new()).unwrap();
    let mag = w.add_channel(mag_schema, "/mag", "cdr", &BTreeMap::new()).unwrap();
    let json = w.add_channel(json_schema, "/imu_json", "json", &BTreeMap::new()).unwrap();
    for k in 0..200u64 {
        let t = 1_000_000_000 + k * 10_000_000;
        let header = Header { stamp: Time::from_ns(t), frame_id: "imu".into() };
        let m = Imu {
            header: header.clone(),
            orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 },
            orientation_covariance: [0.0; 9],
            angular_velocity: Vector3 { x: 0.001, y: -0.002, z: 0.0005 },
            angular_velocity_covariance: [0.0; 9],
            linear_acceleration: Vector3 { x: 0.1, y: 0.05, z: 9.81 },
            linear_acceleration_covariance: [0.0; 9],
        };
        let f = MagneticField {
            header,
            magnetic_field: Vector3 { x: 0.0, y: 2e-5, z: -4e-5 },
            magnetic_field_covariance: [0.0; 9],
        };
        let h =
            |channel_id| mcap::records::MessageHeader { channel_id, sequence: k as u32, log_time: t, publish_time: t };
        w.write_to_known_channel(&h(imu), &messages::encode_cdr(&m).unwrap()).unwrap();
        w.write_to_known_channel(&h(mag), &messages::encode_cdr(&f).unwrap()).unwrap();
        if k == 100 {
            for data in json_extra {
                w.write_to_known_channel(&h(json), data).unwrap();
            }
        }
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

/// The top-level records of an MCAP file: (offset, opcode, length).
fn records(bytes: &[u8]) -> Vec<(usize, u8, u64)> {
    let mut out = Vec::new();
    let mut p = 8;
    while p + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[p + 1..p + 9].try_into().unwrap());
        out.push((p, bytes[p], len));
        match usize::try_from(len).ok().and_then(|l| (p + 9).checked_add(l)) {
            Some(next) if next <= bytes.len() => p = next,
            _ => break,
        }
    }
    out
}

const CHUNK: u8 = 0x06;
const MESSAGE: u8 = 0x05;

fn first(bytes: &[u8], op: u8) -> usize {
    records(bytes).iter().find(|r| r.1 == op).map(|r| r.0).expect("the record")
}

fn put_u64(bytes: &mut [u8], at: usize, v: u64) {
    bytes[at..at + 8].copy_from_slice(&v.to_le_bytes());
}

fn run(name: &str, bytes: &[u8], options: &ReplayOptions) -> Summary {
    if let Some(dir) = std::env::var_os("LIEFUSE_HOSTILE_DIR") {
        let dir = PathBuf::from(dir);
        fs::create_dir_all(&dir).unwrap();
        fs::write(dir.join(format!("{name}.mcap")), bytes).unwrap();
    }
    let (summary, _) = replay_stream(Cursor::new(bytes), Cursor::new(Vec::new()), options, |_| {}).unwrap();
    summary
}

fn mcap_error(s: &Summary) -> String {
    match &s.failure {
        Some(e @ ReplayError::Mcap { .. }) => e.to_string(),
        other => panic!("expected an MCAP reading error, got {other:?}"),
    }
}

#[test]
fn the_valid_log_replays_whole() {
    for compression in [None, Some(mcap::Compression::Zstd)] {
        let s = run("valid", &valid_log(compression, 0, &[]), &ReplayOptions::default());
        assert!(s.failure.is_none() && s.skipped.is_empty(), "{:?} {:?}", s.failure, s.skipped);
        assert_eq!((s.imu_messages, s.estimates_written, s.mag_used), (200, 200, 200));
    }
}

#[test]
fn a_chunk_that_claims_gigabytes_uncompressed_is_an_error() {
    let mut bytes = valid_log(Some(mcap::Compression::Zstd), 0, &[]);
    let chunk = first(&bytes, CHUNK);
    // Chunk body: message_start_time, message_end_time, uncompressed_size, ...
    put_u64(&mut bytes, chunk + 9 + 16, 8 << 30);
    let s = run("chunk_claims_8_gib", &bytes, &ReplayOptions::default());
    let e = mcap_error(&s);
    assert!(!e.is_empty());
    // The messages streamed out of the chunk before the damage showed are kept; nothing after it is read.
    assert!(s.estimates_written < 200, "{}", s.estimates_written);
}

#[test]
fn a_record_length_past_the_end_is_an_error_after_the_estimates_before_it() {
    let clean = valid_log(None, 0, &[]);
    let chunks: Vec<usize> = records(&clean).iter().filter(|r| r.1 == CHUNK).map(|r| r.0).collect();
    assert!(chunks.len() > 3, "{} chunks", chunks.len());
    for (name, len) in [("record_length_1e18", 1_000_000_000_000_000_000u64), ("record_length_past_end", 1 << 30)] {
        let mut bytes = clean.clone();
        put_u64(&mut bytes, chunks[2] + 1, len);
        let s = run(name, &bytes, &ReplayOptions::default());
        mcap_error(&s);
        assert!(s.estimates_written > 0 && s.estimates_written < 200, "{}", s.estimates_written);
    }
}

#[test]
fn a_message_length_inside_a_chunk_past_its_end_is_an_error() {
    let mut bytes = valid_log(None, 0, &[]);
    let chunk = first(&bytes, CHUNK);
    // The chunk's records start after the 8+8+8+4 fixed fields and the compression string (empty: 4 bytes), and
    // the u64 length of the records.
    let records_at = chunk + 9 + 28 + 4 + 8;
    let message = (records_at..bytes.len()).find(|&p| bytes[p] == MESSAGE).unwrap();
    put_u64(&mut bytes, message + 1, u64::MAX / 3);
    let s = run("message_length_1e18", &bytes, &ReplayOptions::default());
    mcap_error(&s);
}

#[test]
fn a_schema_of_megabytes_is_read_within_the_bound_and_refused_beyond_it() {
    let bytes = valid_log(None, 4 << 20, &[]);
    let s = run("schema_4_mib", &bytes, &ReplayOptions::default());
    assert!(s.failure.is_none(), "{:?}", s.failure);
    assert_eq!(s.estimates_written, 200);
    let small = ReplayOptions { max_record_bytes: 1 << 20, ..ReplayOptions::default() };
    let s = run("schema_4_mib_bound_1_mib", &bytes, &small);
    mcap_error(&s);
}

#[test]
fn undecodable_messages_are_skipped_and_counted() {
    // Deeply nested JSON on the IMU schema (serde_json stops at 128 levels), on its own channel: forced as the IMU
    // topic it is one undecodable message among valid ones.
    let nested = vec![b'['; 1_000_000];
    let mut overlong = messages::encode_cdr(&Imu {
        header: Header { stamp: Time::from_ns(2_000_000_000), frame_id: "x".into() },
        orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 },
        orientation_covariance: [0.0; 9],
        angular_velocity: Vector3::default(),
        angular_velocity_covariance: [0.0; 9],
        linear_acceleration: Vector3 { x: 0.0, y: 0.0, z: 9.81 },
        linear_acceleration_covariance: [0.0; 9],
    })
    .unwrap();
    let s = run(
        "nested_json",
        &valid_log(None, 0, std::slice::from_ref(&nested)),
        &ReplayOptions { imu_topic: Some("/imu_json".into()), ..ReplayOptions::default() },
    );
    assert!(s.failure.is_none(), "{:?}", s.failure);
    assert_eq!(s.skipped.get("undecodable IMU message"), Some(&1), "{:?}", s.skipped);
    assert!(s.skip_examples[0].to_string().contains("JSON"), "{}", s.skip_examples[0]);
    // A CDR frame_id that claims 4 GiB: refused before the decoder allocates it.
    overlong[12..16].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
    let e = messages::Encoding::Cdr.decode::<Imu>(&overlong).unwrap_err();
    assert!(e.contains("frame_id claims"), "{e}");
    let strict = ReplayOptions { imu_topic: Some("/imu_json".into()), strict: true, ..ReplayOptions::default() };
    let s = run("nested_json_strict", &valid_log(None, 0, &[nested]), &strict);
    assert!(matches!(s.failure, Some(ReplayError::Decode { .. })), "{:?}", s.failure);
}

#[test]
fn attachments_are_passed_over_even_when_malformed() {
    // A valid attachment (the writer's), and attachment records whose body is shorter than their own header (on
    // which the mcap crate's parser panics: found by the replay_mcap fuzz target), between the chunks.
    let clean = valid_log(None, 0, &[]);
    let estimates = |bytes: &[u8]| {
        let mut out = Vec::new();
        let (summary, _) = replay_stream(Cursor::new(bytes), Cursor::new(Vec::new()), &ReplayOptions::default(), |e| {
            out.push(format!("{e:?}"))
        })
        .unwrap();
        (summary.failure.map(|f| f.to_string()), summary.estimates_written, out)
    };
    let reference = estimates(&clean);
    assert_eq!(reference.1, 200);
    let options = mcap::WriteOptions::new().compression(None).chunk_size(Some(4096));
    let mut w = options.create(Cursor::new(Vec::new())).unwrap();
    let attachment = mcap::Attachment {
        log_time: 5,
        create_time: 6,
        name: "calibration.yaml".into(),
        media_type: "text/yaml".into(),
        data: std::borrow::Cow::Owned(vec![7u8; 10_000]),
    };
    w.attach(&attachment).unwrap();
    w.finish().unwrap();
    let with_attachment = w.into_inner().into_inner();
    let attachment_record = records(&with_attachment).into_iter().find(|r| r.1 == 0x09).expect("an attachment");
    let valid_record = &with_attachment[attachment_record.0..attachment_record.0 + 9 + attachment_record.2 as usize];
    let chunks: Vec<usize> = records(&clean).iter().filter(|r| r.1 == CHUNK).map(|r| r.0).collect();
    for (name, record) in [
        ("attachment_valid", valid_record.to_vec()),
        ("attachment_short_body", [&[0x09u8][..], &20u64.to_le_bytes(), &[0u8; 20]].concat()),
        ("attachment_empty_body", [&[0x09u8][..], &0u64.to_le_bytes()].concat()),
    ] {
        let mut bytes = clean[..chunks[1]].to_vec();
        bytes.extend_from_slice(&record);
        bytes.extend_from_slice(&clean[chunks[1]..]);
        run(name, &bytes, &ReplayOptions::default());
        assert_eq!(estimates(&bytes), reference, "{name}: the same estimates as without the attachment");
    }
}
