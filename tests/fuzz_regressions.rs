//! The fuzz targets' committed inputs (`fuzz/corpus/TARGET/` and the crashes found and fixed in
//! `fuzz/regressions/TARGET/`) through the same property harnesses as the libFuzzer targets, on stable: every
//! crash a campaign found stays fixed. `scripts/fuzz.sh SECONDS` runs the campaigns (nightly, cargo-fuzz).
#![cfg(feature = "mcap")]

mod fuzz_harness;

use fuzz_harness::*;

fn run(target: &str, harness: fn(&[u8])) {
    let inputs = committed_inputs(target);
    assert!(!inputs.is_empty(), "no committed inputs for {target}");
    for (path, bytes) in inputs {
        // A panic names the input it came from.
        let result = std::panic::catch_unwind(|| harness(&bytes));
        assert!(result.is_ok(), "{target}: {} fails", path.display());
    }
}

#[test]
fn replay_mcap_inputs() {
    run("replay_mcap", replay_mcap);
}

#[test]
fn decode_messages_inputs() {
    run("decode_messages", decode_messages);
}

#[test]
fn vio_dataset_inputs() {
    run("vio_dataset", vio_dataset);
}

#[test]
fn axyb_inputs_inputs() {
    run("axyb_inputs", axyb_inputs);
}

#[test]
fn attitude_calls_inputs_f64_and_f32() {
    run("attitude_calls", attitude_calls::<f64>);
    run("attitude_calls", attitude_calls::<f32>);
}

#[test]
fn msckf_calls_inputs() {
    run("msckf_calls", |d| {
        // The desktop-size estimator wants a large stack.
        let d = d.to_vec();
        std::thread::Builder::new().stack_size(64 << 20).spawn(move || msckf_calls(&d)).unwrap().join().unwrap();
    });
}

#[test]
fn motion_start_calls_inputs() {
    run("motion_start_calls", motion_start_calls);
}

#[test]
fn vision_frames_inputs() {
    run("vision_frames", vision_frames);
}

#[test]
fn image_log_inputs() {
    run("image_log", image_log);
}
