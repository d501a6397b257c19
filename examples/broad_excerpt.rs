//! Runs the attitude filter on an excerpt of a real BROAD recording and prints its accuracy against the optical
//! reference with the BROAD metric (RMSE over the samples of the movement phases).
//!
//! ```text
//! cargo run --release --features std --example broad_excerpt [-- FILE.csv] [--no-mag] [--from S] [--to S]
//! ```
//!
//! `--from`/`--to` keep only the samples with `from ≤ t_s < to` (the firmware example embeds seconds 6–14 of the
//! bundled file, and CI compares its f32 result with this f64 one on the same samples).
//!
//! FILE.csv has the columns `t_s,gx,gy,gz,ax,ay,az,mx,my,mz,qw,qx,qy,qz,movement` (rad/s, m/s², µT, reference
//! quaternion body-to-ENU w first, movement flag); `#` lines are comments. `scripts/make_broad_excerpt.py` cuts
//! such a file from any BROAD trial. Reference samples with NaN (optical dropouts) are left out of the metric.

use std::error::Error;
use std::process::ExitCode;

use liefuse::attitude::metrics::{orientation_error, RmsAccumulator};
use liefuse::attitude::{AttitudeConfig, AttitudeFilter, VectorUse};
use liefuse::imu::{parse_seconds_as_ns, ImuSample};
use liefuse::nalgebra::{Quaternion, UnitQuaternion, Vector3};

const DEFAULT_FILE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/broad_06_fast_rotation_excerpt.csv");

fn run() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args().skip(1);
    let (mut use_mag, mut path, mut from_s, mut to_s) =
        (true, DEFAULT_FILE.to_owned(), f64::NEG_INFINITY, f64::INFINITY);
    while let Some(arg) = args.next() {
        let mut number = |name: &str| -> Result<f64, Box<dyn Error>> {
            let v = args.next().ok_or(format!("{name} needs a value"))?;
            v.parse().map_err(|e| format!("{name} {v}: {e}").into())
        };
        match arg.as_str() {
            "--no-mag" => use_mag = false,
            "--from" => from_s = number("--from")?,
            "--to" => to_s = number("--to")?,
            a if a.starts_with("--") => return Err(format!("unknown option {a}").into()),
            a => path = a.to_owned(),
        }
    }
    let mut reader = csv::ReaderBuilder::new().comment(Some(b'#')).from_path(&path)?;
    let expected = ["t_s", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz", "qw", "qx", "qy", "qz", "movement"];
    let header: Vec<String> = reader.headers()?.iter().map(str::to_owned).collect();
    if header != expected {
        return Err(format!("{path}: expected the header {}, found {}", expected.join(","), header.join(",")).into());
    }
    let mut filter = AttitudeFilter::<f64>::new(AttitudeConfig::default())?;
    let mut rms = RmsAccumulator::default();
    let (mut samples, mut updates, mut acc_rejected, mut mag_rejected) = (0usize, 0usize, 0usize, 0usize);
    let mut last_q = UnitQuaternion::identity();
    let started = std::time::Instant::now();
    for (line, record) in reader.records().enumerate() {
        let record = record?;
        let v: Vec<f64> =
            record.iter().map(str::parse).collect::<Result<_, _>>().map_err(|e| format!("row {}: {e}", line + 1))?;
        if v.len() != expected.len() {
            return Err(format!("row {}: {} columns, expected {}", line + 1, v.len(), expected.len()).into());
        }
        if v[0] < from_s || v[0] >= to_s {
            continue;
        }
        // The clock in integer nanoseconds, parsed from the decimal text exactly.
        let t_ns = parse_seconds_as_ns(&record[0]).ok_or(format!("row {}: bad time {}", line + 1, &record[0]))?;
        let sample = ImuSample {
            t_ns,
            gyr_body_rps: Vector3::new(v[1], v[2], v[3]),
            acc_body_mps2: Vector3::new(v[4], v[5], v[6]),
        };
        let mag_body = use_mag.then(|| Vector3::new(v[7], v[8], v[9]));
        let report = filter.step(&sample, mag_body.as_ref()).map_err(|e| format!("row {}: {e}", line + 1))?;
        samples += 1;
        let rejected = |u: VectorUse| !matches!(u, VectorUse::Used | VectorUse::Pending | VectorUse::Absent);
        updates += usize::from(report.acc == VectorUse::Used);
        acc_rejected += usize::from(rejected(report.acc));
        mag_rejected += usize::from(use_mag && rejected(report.mag));
        if let Some(q) = filter.world_from_body() {
            last_q = q;
        }
        let reference = Quaternion::new(v[10], v[11], v[12], v[13]);
        if v[14] == 1.0 && reference.coords.iter().all(|x| x.is_finite()) {
            rms.add(&orientation_error(&last_q, &UnitQuaternion::new_normalize(reference)));
        }
    }
    let elapsed = started.elapsed();
    let errors = rms.rms().ok_or("no sample of a movement phase with a valid reference")?;
    println!("{path}");
    println!(
        "{samples} samples ({} mode), {} in the metric; {updates} updates, accelerometer rejected {acc_rejected}×, \
         magnetometer {mag_rejected}×",
        if use_mag { "9D" } else { "6D" },
        rms.count()
    );
    println!(
        "RMSE total {:.2}°, heading {:.2}°, inclination {:.2}° (BROAD metric, movement phases)",
        errors.total_rad.to_degrees(),
        errors.heading_rad.to_degrees(),
        errors.inclination_rad.to_degrees()
    );
    let q = last_q.into_inner();
    println!("final world_from_body {} {} {} {}", q.w, q.i, q.j, q.k);
    println!("{:.3} µs per sample, reading the file included", elapsed.as_secs_f64() * 1e6 / samples as f64);
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
