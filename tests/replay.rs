//! MCAP replay (feature `mcap`) on logs written by an independent writer (the Python `mcap` and
//! `mcap-ros2-support` packages, `scripts/make_sample_mcap.py`): equality with the library API, and the behaviour on
//! truncated, corrupt, wrong-schema, out-of-order and non-finite input.
#![cfg(feature = "mcap")]

use std::collections::BTreeMap;
use std::fs;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::process::Command;

use liefuse::attitude::{AttitudeConfig, AttitudeFilter};
use liefuse::imu::ImuSample;
use liefuse::nalgebra::Vector3;
use liefuse::replay::messages::{self, Encoding, Header, Imu, PoseStamped, Quaternion, Time, Vector3 as RosVector3};
use liefuse::replay::{replay, ReplayError, ReplayOptions, POSE_TOPIC};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("liefuse-replay-{}", std::process::id()));
    fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The orientations (w, x, y, z) of an output file's pose channel, read with the mcap crate alone.
fn poses(path: &Path) -> Vec<[f64; 4]> {
    let file = BufReader::new(fs::File::open(path).unwrap());
    let mut out = Vec::new();
    for message in mcap::io::MessageReader::new(file) {
        let message = message.expect("the output must stay a valid MCAP file");
        if message.channel.topic == POSE_TOPIC {
            let p: PoseStamped = Encoding::Cdr.decode(&message.data).unwrap();
            let q = p.pose.orientation;
            out.push([q.w, q.x, q.y, q.z]);
        }
    }
    out
}

/// The library API on the samples the generator wrote: stamps rounded to ns as it did, the magnetometer in tesla.
/// The generator writes each magnetometer message after the IMU message of the same stamp: the replay's reorder
/// window pairs them (`lag` 0); in strict mode, in file order, each IMU message takes the field before it (`lag` 1).
fn library_orientations(seconds: f64, lag: usize) -> Vec<[f64; 4]> {
    let text = fs::read_to_string(data("broad_06_fast_rotation_excerpt.csv")).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .filter(|v: &Vec<f64>| v[0] < seconds)
        .collect();
    let t0: u64 = 1_700_000_000_000_000_000;
    let mut filter = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
    let mut out = Vec::new();
    for (k, v) in rows.iter().enumerate() {
        let t_ns = (t0 + (v[0] * 1e9).round() as u64) as i64;
        let mag = (k >= lag).then(|| {
            let m = &rows[k - lag];
            Vector3::new(m[7] * 1e-6, m[8] * 1e-6, m[9] * 1e-6)
        });
        let s = ImuSample {
            t_ns,
            gyr_body_rps: Vector3::new(v[1], v[2], v[3]),
            acc_body_mps2: Vector3::new(v[4], v[5], v[6]),
        };
        filter.step(&s, mag.as_ref()).unwrap();
        out.push(filter.state().unwrap().world_from_body_wxyz());
    }
    out
}

#[test]
fn replayed_orientations_equal_the_library_api_for_cdr_and_json() {
    for (input, name, strict) in [
        ("broad_06_excerpt_ros2.mcap", "cdr.mcap", false),
        ("broad_06_excerpt_json.mcap", "json.mcap", false),
        ("broad_06_excerpt_ros2.mcap", "cdr_strict.mcap", true),
    ] {
        let expected = library_orientations(20.0, usize::from(strict));
        let out = temp(name);
        let summary = replay(&data(input), &out, &ReplayOptions { strict, ..Default::default() }, |_| {}).unwrap();
        assert!(summary.failure.is_none(), "{input}: {:?}", summary.failure);
        assert!(summary.skipped.is_empty(), "{:?}", summary.skipped);
        assert_eq!(summary.mag_used, summary.imu_messages - u64::from(strict), "every field paired");
        assert_eq!(summary.imu_messages as usize, expected.len());
        assert_eq!(summary.header_stamps, summary.imu_messages, "stamps come from the headers");
        let got = poses(&out);
        assert_eq!(got.len(), expected.len(), "{input}: one pose per IMU sample");
        for (k, (a, b)) in got.iter().zip(&expected).enumerate() {
            let diff = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
            assert!(diff < 1e-12, "{input} sample {k}: {a:?} vs {b:?}");
        }
    }
}

#[test]
fn a_truncated_file_keeps_every_estimate_before_the_damage() {
    let full = temp("full.mcap");
    replay(&data("broad_06_excerpt_ros2.mcap"), &full, &ReplayOptions::default(), |_| {}).unwrap();
    let complete = poses(&full);
    let bytes = fs::read(data("broad_06_excerpt_ros2.mcap")).unwrap();
    let truncated = temp("truncated_in.mcap");
    fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let out = temp("truncated_out.mcap");
    let summary = replay(&truncated, &out, &ReplayOptions::default(), |_| {}).unwrap();
    assert!(matches!(summary.failure, Some(ReplayError::Mcap { .. })), "{:?}", summary.failure);
    let got = poses(&out);
    assert!(!got.is_empty() && got.len() < complete.len(), "{} of {}", got.len(), complete.len());
    assert_eq!(got[..], complete[..got.len()], "the estimates before the damage are those of the full replay");
}

#[test]
fn a_corrupt_file_is_an_error_and_the_output_stays_valid() {
    let mut bytes = fs::read(data("broad_06_excerpt_ros2.mcap")).unwrap();
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 64] {
        *b ^= 0x5a;
    }
    let input = temp("corrupt_in.mcap");
    fs::write(&input, &bytes).unwrap();
    let out = temp("corrupt_out.mcap");
    let summary = replay(&input, &out, &ReplayOptions::default(), |_| {}).unwrap();
    assert!(summary.failure.is_some(), "corruption must be reported");
    poses(&out);
    // Garbage that is no MCAP at all.
    let garbage = temp("garbage.mcap");
    fs::write(&garbage, b"not an mcap file at all").unwrap();
    let summary = replay(&garbage, &temp("garbage_out.mcap"), &ReplayOptions::default(), |_| {}).unwrap();
    assert!(matches!(summary.failure, Some(ReplayError::Mcap { .. })));
}

#[test]
fn wrong_schemas_and_missing_topics_are_clear_errors() {
    let out = temp("schema_out.mcap");
    let s = replay(&data("imu_other_schema.mcap"), &out, &ReplayOptions::default(), |_| {}).unwrap();
    match &s.failure {
        Some(e @ ReplayError::NoImuTopic(topics)) => {
            assert_eq!(topics, &["/chatter".to_owned()]);
            assert!(e.to_string().contains("--imu-topic"));
        }
        other => panic!("{other:?}"),
    }
    assert!(poses(&out).is_empty());
    let forced = ReplayOptions { imu_topic: Some("/chatter".into()), ..ReplayOptions::default() };
    let s = replay(&data("imu_other_schema.mcap"), &out, &forced, |_| {}).unwrap();
    assert!(matches!(s.failure, Some(ReplayError::UnsupportedSchema { .. })), "{:?}", s.failure);
    let missing = ReplayOptions { imu_topic: Some("/nope".into()), ..ReplayOptions::default() };
    let s = replay(&data("broad_06_excerpt_ros2.mcap"), &out, &missing, |_| {}).unwrap();
    assert!(matches!(s.failure, Some(ReplayError::TopicNotFound(ref t)) if t == "/nope"), "{:?}", s.failure);
}

#[test]
fn time_going_backwards_is_reordered_or_in_strict_mode_stops_the_replay_with_the_estimates_before_it() {
    // Two IMU stamps exchanged (3.5 ms apart): the reorder window puts them back in order.
    let out = temp("order_out.mcap");
    let s = replay(&data("imu_out_of_order.mcap"), &out, &ReplayOptions::default(), |_| {}).unwrap();
    assert!(s.failure.is_none() && s.skipped.is_empty(), "{:?} {:?}", s.failure, s.skipped);
    assert_eq!(poses(&out).len(), 600);
    let strict = ReplayOptions { strict: true, ..Default::default() };
    let s = replay(&data("imu_out_of_order.mcap"), &out, &strict, |_| {}).unwrap();
    match s.failure {
        Some(ReplayError::TimeNotIncreasing { index, previous_ns, stamp_ns }) => {
            assert_eq!(index, 401);
            assert!(stamp_ns < previous_ns);
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(poses(&out).len(), 401);
}

/// A ROS 2 IMU log written with the mcap crate (not by liefuse's writer): 100 messages at 200 Hz at rest, with
/// `tamper(k, &mut stamp_ns, &mut acc_z)` applied to each.
fn write_log(path: &Path, tamper: impl Fn(u64, &mut u64, &mut f64)) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(fs::File::create(path).unwrap())).unwrap();
    let schema = w.add_schema("sensor_msgs/msg/Imu", "ros2msg", b"").unwrap();
    let channel = w.add_channel(schema, "/imu", "cdr", &BTreeMap::new()).unwrap();
    for k in 0..100u64 {
        let (mut t, mut z) = (1_000_000_000 + k * 5_000_000, 9.81);
        tamper(k, &mut t, &mut z);
        let imu = Imu {
            header: Header { stamp: Time::from_ns(t), frame_id: String::new() },
            orientation: Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 },
            orientation_covariance: [0.0; 9],
            angular_velocity: RosVector3::default(),
            angular_velocity_covariance: [0.0; 9],
            linear_acceleration: RosVector3 { x: 0.0, y: 0.0, z },
            linear_acceleration_covariance: [0.0; 9],
        };
        let header =
            mcap::records::MessageHeader { channel_id: channel, sequence: k as u32, log_time: t, publish_time: t };
        w.write_to_known_channel(&header, &messages::encode_cdr(&imu).unwrap()).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn non_finite_values_are_skipped_or_in_strict_mode_stop_the_replay_with_the_estimates_before_it() {
    let input = temp("nan_in.mcap");
    write_log(&input, |k, _, z| {
        if k == 50 {
            *z = f64::NAN;
        }
    });
    let out = temp("nan_out.mcap");
    let s = replay(&input, &out, &ReplayOptions::default(), |_| {}).unwrap();
    assert!(s.failure.is_none(), "{:?}", s.failure);
    assert_eq!(s.skipped.get("accelerometer reading not finite"), Some(&1), "{:?}", s.skipped);
    assert!(matches!(s.skip_examples[..], [ReplayError::Filter { index: 50, .. }]), "{:?}", s.skip_examples);
    assert_eq!(poses(&out).len(), 99);
    let strict = ReplayOptions { strict: true, ..Default::default() };
    let s = replay(&input, &out, &strict, |_| {}).unwrap();
    assert!(matches!(s.failure, Some(ReplayError::Filter { index: 50, .. })), "{:?}", s.failure);
    assert_eq!(poses(&out).len(), 50);
}

#[test]
fn a_duplicate_stamp_is_skipped_or_in_strict_mode_stops_the_replay_with_the_estimates_before_it() {
    let input = temp("dup_in.mcap");
    write_log(&input, |k, t, _| {
        if k == 30 {
            *t -= 5_000_000;
        }
    });
    let out = temp("dup_out.mcap");
    let s = replay(&input, &out, &ReplayOptions::default(), |_| {}).unwrap();
    assert!(s.failure.is_none(), "{:?}", s.failure);
    assert_eq!(s.skipped.get("duplicate IMU stamp"), Some(&1), "{:?}", s.skipped);
    assert_eq!(poses(&out).len(), 99);
    let strict = ReplayOptions { strict: true, ..Default::default() };
    let s = replay(&input, &out, &strict, |_| {}).unwrap();
    match s.failure {
        Some(ReplayError::TimeNotIncreasing { index: 30, previous_ns, stamp_ns }) => assert_eq!(previous_ns, stamp_ns),
        other => panic!("{other:?}"),
    }
    assert_eq!(poses(&out).len(), 30);
}

#[test]
fn the_command_line_tool_reports_and_exits_with_the_right_codes() {
    let exe = env!("CARGO_BIN_EXE_liefuse");
    let out = temp("cli_out.mcap");
    let ok = Command::new(exe)
        .args(["replay", data("broad_06_excerpt_ros2.mcap").to_str().unwrap(), "-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(ok.status.success(), "{stdout}{}", String::from_utf8_lossy(&ok.stderr));
    assert!(stdout.contains("5715 IMU on /imu") && stdout.contains("wrote 5715 estimates"), "{stdout}");
    let reordered = Command::new(exe)
        .args(["replay", data("imu_out_of_order.mcap").to_str().unwrap(), "-o", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(reordered.status.code(), Some(0), "{}", String::from_utf8_lossy(&reordered.stderr));
    let damaged = Command::new(exe)
        .args(["replay", data("imu_out_of_order.mcap").to_str().unwrap(), "-o", out.to_str().unwrap(), "--strict"])
        .output()
        .unwrap();
    assert_eq!(damaged.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&damaged.stderr).contains("out of order or duplicate"));
    let missing =
        Command::new(exe).args(["replay", "/no/such/file.mcap", "-o", out.to_str().unwrap()]).output().unwrap();
    assert_eq!(missing.status.code(), Some(2));
    let info = Command::new(exe).args(["info", data("broad_06_excerpt_json.mcap").to_str().unwrap()]).output().unwrap();
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(info.status.success() && text.contains("replay uses as IMU") && text.contains("json"), "{text}");
}

#[test]
fn the_plot_is_a_png_and_its_series_stays_bounded() {
    let out = temp("plot_out.mcap");
    let png = temp("plot.png");
    let options = ReplayOptions { plot: Some(png.clone()), ..ReplayOptions::default() };
    let s = replay(&data("broad_06_excerpt_ros2.mcap"), &out, &options, |_| {}).unwrap();
    assert!(s.failure.is_none() && s.plot_error.is_none(), "{:?} {:?}", s.failure, s.plot_error);
    let bytes = fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert!(bytes.len() > 10_000, "a real picture, {} bytes", bytes.len());
    let mut series = liefuse::replay::plot::Series::new(100);
    for k in 0..100_000 {
        series.push([k as f64, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    }
    let points = series.points();
    assert!(points.len() <= 100 && points.len() >= 50, "{}", points.len());
    assert!(points.windows(2).all(|w| w[1][0] > w[0][0]), "in time order");
    assert!(points[points.len() - 1][0] > 60_000.0, "spans the whole replay");
}

#[test]
fn errors_keep_their_cause() {
    use std::error::Error;
    let missing = temp("no_such_input.mcap");
    let _ = fs::remove_file(&missing);
    let e = replay(&missing, &temp("unused_out.mcap"), &ReplayOptions::default(), |_| {}).unwrap_err();
    match &e {
        ReplayError::Open { path, source } => {
            assert_eq!(path, &missing);
            assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
        }
        other => panic!("expected Open, got {other:?}"),
    }
    let source = e.source().expect("the io::Error is the source");
    assert!(source.downcast_ref::<std::io::Error>().is_some());
    // A damaged file: the reader's error is the source, not a string.
    let bytes = fs::read(data("broad_06_excerpt_ros2.mcap")).unwrap();
    let truncated = temp("truncated_source_in.mcap");
    fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let summary = replay(&truncated, &temp("truncated_source_out.mcap"), &ReplayOptions::default(), |_| {}).unwrap();
    let failure = summary.failure.expect("a truncated file fails");
    assert!(failure.source().and_then(|s| s.downcast_ref::<mcap::McapError>()).is_some(), "{failure:?}");
    // An invalid configuration is the configuration error, not an I/O one.
    let options =
        ReplayOptions { config: AttitudeConfig { max_dt_s: -1.0, ..AttitudeConfig::default() }, ..Default::default() };
    let e = replay(&data("broad_06_excerpt_ros2.mcap"), &temp("config_out.mcap"), &options, |_| {}).unwrap_err();
    assert!(matches!(e, ReplayError::Config(liefuse::ConfigError { field: "max_dt_s", .. })), "{e:?}");
}

#[test]
fn configuration_files_in_yaml_and_json() {
    use liefuse::attitude::{MagUpdate, RestDetection};
    use liefuse::replay::{load_config, ConfigFileError};
    let expected = AttitudeConfig {
        mag_update: MagUpdate::Wahba,
        update_rate_hz: None,
        rest_detection: Some(RestDetection { min_duration_s: 3.0, ..RestDetection::default() }),
        gyro_noise_density: 1e-3,
        ..AttitudeConfig::default()
    };
    let yaml = temp("config.yaml");
    fs::write(
        &yaml,
        "# every field left out keeps its default\nmag_update: wahba\nupdate_rate_hz: null\n\
         rest_detection:\n  min_duration_s: 3.0\ngyro_noise_density: 1.0e-3\n",
    )
    .unwrap();
    assert_eq!(load_config(&yaml).unwrap(), expected);
    let json = temp("config.json");
    fs::write(
        &json,
        r#"{"mag_update": "wahba", "update_rate_hz": null, "rest_detection": {"min_duration_s": 3.0},
            "gyro_noise_density": 0.001}"#,
    )
    .unwrap();
    assert_eq!(load_config(&json).unwrap(), expected);
    // The serde form written out reads back to the same configuration.
    let round = temp("round.json");
    fs::write(&round, serde_json::to_string(&AttitudeConfig::<f64>::thesis()).unwrap()).unwrap();
    assert_eq!(load_config(&round).unwrap(), AttitudeConfig::thesis());

    let unknown = temp("unknown.yaml");
    fs::write(&unknown, "gyro_noise_densty: 1.0e-3\n").unwrap();
    assert!(matches!(load_config(&unknown), Err(ReplayError::ConfigFile { error: ConfigFileError::Yaml(_), .. })));
    let invalid = temp("invalid.json");
    fs::write(&invalid, r#"{"max_dt_s": -1.0}"#).unwrap();
    assert!(matches!(load_config(&invalid), Err(ReplayError::Config(liefuse::ConfigError { field: "max_dt_s", .. }))));
    let toml = temp("config.toml");
    fs::write(&toml, "").unwrap();
    assert!(matches!(load_config(&toml), Err(ReplayError::ConfigFile { error: ConfigFileError::Extension, .. })));
    let missing = temp("missing_config.yaml");
    let _ = fs::remove_file(&missing);
    match load_config(&missing) {
        Err(ReplayError::ConfigFile { path, error: ConfigFileError::Read(e) }) => {
            assert_eq!(path, missing);
            assert_eq!(e.kind(), std::io::ErrorKind::NotFound);
        }
        other => panic!("expected a read error, got {other:?}"),
    }
}

#[test]
fn clock_jumps_start_a_new_epoch_and_a_single_wild_stamp_is_skipped() {
    let out = temp("jump_out.mcap");
    let cases: [(&str, i64, bool, u64, u64); 4] = [
        // (name, shift at message 50, only that message, reinitialised, skipped)
        ("forward 10 s", 10_000_000_000, false, 1, u64::from(liefuse::replay::JUMP_CONFIRM) - 1),
        ("backward 10 s", -10_000_000_000, false, 1, u64::from(liefuse::replay::JUMP_CONFIRM) - 1),
        ("one stamp 1000 s ahead", 1_000_000_000_000, true, 0, 1),
        ("one stamp 0.9 s back", -900_000_000, true, 0, 1),
    ];
    for (name, shift, single, reinitialised, skipped) in cases {
        let input = temp("jump_in.mcap");
        write_log(&input, |k, t, _| {
            if k == 50 || (!single && k > 50) {
                *t = t.wrapping_add_signed(shift);
            }
        });
        let s = replay(&input, &out, &ReplayOptions::default(), |_| {}).unwrap();
        assert!(s.failure.is_none(), "{name}: {:?}", s.failure);
        assert_eq!(s.reinitialised, reinitialised, "{name}");
        assert_eq!(s.skipped_total(), skipped, "{name}: {:?}", s.skipped);
        assert_eq!(poses(&out).len() as u64, 100 - skipped, "{name}");
        let strict = replay(&input, &out, &ReplayOptions { strict: true, ..Default::default() }, |_| {}).unwrap();
        assert!(strict.failure.is_some(), "{name}: strict mode stops");
    }
}
