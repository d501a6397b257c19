//! Many logs at once: the estimates handed to the caller (the Python binding's arrays) are the output file's, and
//! `liefuse replay A B … -o DIR --jobs 2` writes for each log exactly what replaying it alone writes, with one
//! summary table.
#![cfg(feature = "mcap")]

mod common;

use std::fs;
use std::io::{BufReader, Cursor};
use std::path::{Path, PathBuf};
use std::process::Command;

use liefuse::attitude::VectorUse;
use liefuse::replay::messages::{Encoding, PoseStamped, Vector3Stamped};
use liefuse::replay::{replay_stream, replay_stream_with, Discard, ReplayOptions, BIAS_TOPIC, POSE_TOPIC};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

fn temp_dir(name: &str) -> common::TempDir {
    common::TempDir::new(&format!("replay-many-{name}"))
}

/// (stamp, w x y z, bias) of every estimate in an output file, read with the mcap crate alone.
fn estimates_in(bytes: &[u8]) -> Vec<(u64, [f64; 4], [f64; 3])> {
    let mut poses = Vec::new();
    let mut biases = Vec::new();
    for message in mcap::io::MessageReader::new(BufReader::new(bytes)) {
        let message = message.expect("a valid MCAP file");
        if message.channel.topic == POSE_TOPIC {
            let p: PoseStamped = Encoding::Cdr.decode(&message.data).unwrap();
            let q = p.pose.orientation;
            poses.push((p.header.stamp.to_ns().unwrap(), [q.w, q.x, q.y, q.z]));
        } else if message.channel.topic == BIAS_TOPIC {
            let b: Vector3Stamped = Encoding::Cdr.decode(&message.data).unwrap();
            biases.push([b.vector.x, b.vector.y, b.vector.z]);
        }
    }
    assert_eq!(poses.len(), biases.len());
    poses.into_iter().zip(biases).map(|((t, q), b)| (t, q, b)).collect()
}

#[test]
fn the_estimates_handed_to_the_caller_are_the_output_files() {
    let bytes = fs::read(data("broad_06_excerpt_ros2.mcap")).unwrap();
    let options = ReplayOptions::default();
    let mut seen = Vec::new();
    let (summary, sink) =
        replay_stream_with(Cursor::new(&bytes), Cursor::new(Vec::new()), &options, |_| {}, |e| seen.push(*e)).unwrap();
    let written = estimates_in(sink.get_ref());
    assert_eq!(seen.len(), written.len());
    assert_eq!(seen.len() as u64, summary.estimates_written);
    for (e, (t, q, b)) in seen.iter().zip(&written) {
        assert_eq!((e.stamp_ns, e.world_from_body_wxyz, e.gyro_bias_rps), (*t, *q, *b));
    }
    assert_eq!(summary.last_estimate, seen.last().copied());
    // The default updates at 50 Hz on this 286 Hz log: one sample in five is used, the others gathered for it.
    let used = seen.iter().filter(|e| e.mag == VectorUse::Used).count();
    let pending = seen.iter().filter(|e| e.mag == VectorUse::Pending).count();
    assert_eq!(
        (used as u64, pending as u64),
        (summary.mag_use["used"], summary.mag_use["gathered for the next update"])
    );
    // Into the discarding sink: the same estimates, and the length the file would have had.
    let mut again = Vec::new();
    let (_, discard) =
        replay_stream_with(Cursor::new(&bytes), Discard::default(), &options, |_| {}, |e| again.push(*e)).unwrap();
    assert_eq!(again, seen);
    assert_eq!(discard.len(), sink.get_ref().len() as u64);
}

#[test]
fn several_logs_on_two_jobs_equal_each_log_replayed_alone() {
    let exe = env!("CARGO_BIN_EXE_liefuse");
    let dir = temp_dir("jobs");
    let sample = fs::read(data("broad_06_excerpt_ros2.mcap")).unwrap();
    // Eight logs: the sample, its JSON twin, cuts of it (damaged: estimates up to the cut), and a log without IMU.
    let mut logs = vec![("a_sample.mcap", sample.clone())];
    logs.push(("b_json.mcap", fs::read(data("broad_06_excerpt_json.mcap")).unwrap()));
    for (k, fraction) in [0.2, 0.4, 0.6, 0.8].iter().enumerate() {
        let name = ["c_cut20.mcap", "d_cut40.mcap", "e_cut60.mcap", "f_cut80.mcap"][k];
        logs.push((name, sample[..(sample.len() as f64 * fraction) as usize].to_vec()));
    }
    logs.push(("g_out_of_order.mcap", fs::read(data("imu_out_of_order.mcap")).unwrap()));
    logs.push(("h_other_schema.mcap", fs::read(data("imu_other_schema.mcap")).unwrap()));
    let inputs: Vec<PathBuf> = logs
        .iter()
        .map(|(name, bytes)| {
            let path = dir.join(name);
            fs::write(&path, bytes).unwrap();
            path
        })
        .collect();
    let out_dir = dir.join("out");
    let table = dir.join("table.csv");
    let run = Command::new(exe)
        .arg("replay")
        .args(&inputs)
        .args(["-o", out_dir.to_str().unwrap(), "--jobs", "2", "--table", table.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    // Damaged logs make the exit code 1 (not 2: every log could start).
    assert_eq!(run.status.code(), Some(1), "{stdout}{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("of 8 logs replayed whole"), "{stdout}");
    let csv = fs::read_to_string(&table).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 8, "{csv}");
    for (k, (input, (_, bytes))) in inputs.iter().zip(&logs).enumerate() {
        let alone = replay_stream(Cursor::new(bytes), Cursor::new(Vec::new()), &ReplayOptions::default(), |_| {})
            .unwrap()
            .1
            .into_inner();
        let parallel = fs::read(out_dir.join(liefuse::replay::output_name(input))).unwrap();
        assert_eq!(parallel, alone, "{}: the parallel output differs from the log replayed alone", input.display());
        assert!(rows[k].starts_with(&input.display().to_string()), "row {k}: {}", rows[k]);
    }
    let status = |k: usize| rows[k].split(',').nth(2).unwrap().to_owned();
    assert_eq!((status(0), status(1), status(6)), ("ok".into(), "ok".into(), "ok".into()));
    for (k, row) in rows.iter().enumerate().take(6).skip(2) {
        assert_eq!(status(k), "damaged", "{row}");
    }
    assert_eq!(status(7), "damaged", "a log without an IMU channel: {}", rows[7]);
    assert!(rows[7].contains("no channel with a sensor_msgs/msg/Imu schema"), "{}", rows[7]);
}

#[test]
fn two_logs_that_would_share_an_output_name_are_refused_before_any_work() {
    let exe = env!("CARGO_BIN_EXE_liefuse");
    let dir = temp_dir("clash");
    for sub in ["x", "y"] {
        fs::create_dir_all(dir.join(sub)).unwrap();
        fs::copy(data("broad_06_excerpt_ros2.mcap"), dir.join(sub).join("run.mcap")).unwrap();
    }
    let out_dir = dir.join("out");
    let run =
        Command::new(exe).args(["replay", "x/run.mcap", "y/run.mcap", "-o", "out"]).current_dir(&dir).output().unwrap();
    assert_eq!(run.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&run.stderr).contains("would both be written to"));
    assert!(!out_dir.join("run.liefuse.mcap").exists());
    let plot = Command::new(exe)
        .args(["replay", "x/run.mcap", "y/run.mcap", "-o", "out2", "--plot", "p.png"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(plot.status.code(), Some(2));
}
