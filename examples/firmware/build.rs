//! Puts `memory.x` on the linker path and embeds a window of the BROAD excerpt as little-endian records: the time
//! `t_ns` (i64, 8 bytes), then as f32 `gyr[3] (rad/s), acc[3] (m/s²), mag[3] (µT), reference quaternion
//! [w, x, y, z]` (13 × 4 bytes); and the simulated VIO excerpt `tests/data/vio_v1_01_excerpt` (feature `msckf`;
//! formats in [`vio_excerpt`]).

use std::env;
use std::fs;
use std::io::Write;
use std::path::PathBuf;

/// The window of the excerpt that is embedded, seconds from its start: rest, then the first motion.
const WINDOW_S: (f64, f64) = (6.0, 14.0);

fn main() {
    let out = PathBuf::from(env::var("OUT_DIR").unwrap());
    fs::copy("memory.x", out.join("memory.x")).unwrap();
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");

    let csv = "../../tests/data/broad_06_fast_rotation_excerpt.csv";
    println!("cargo:rerun-if-changed={csv}");
    let text = fs::read_to_string(csv).expect("the BROAD excerpt in tests/data");
    let mut bytes = Vec::new();
    for line in text.lines().filter(|l| !l.starts_with('#')).skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let t = v[0];
        if t < WINDOW_S.0 || t >= WINDOW_S.1 {
            continue;
        }
        bytes.write_all(&parse_ns(line.split(',').next().unwrap()).to_le_bytes()).unwrap();
        for x in &v[1..14] {
            bytes.write_all(&(*x as f32).to_le_bytes()).unwrap();
        }
    }
    fs::write(out.join("excerpt.bin"), bytes).unwrap();
    vio_excerpt(&out);
}

/// Seconds as written in the dataset files (`12.345678901`) to whole nanoseconds, exactly.
fn parse_ns(text: &str) -> i64 {
    let (neg, t) = match text.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, text),
    };
    let (int, frac) = t.split_once('.').unwrap_or((t, ""));
    assert!(frac.len() <= 9, "more than nine decimals in {text}");
    let ns = int.parse::<i64>().unwrap() * 1_000_000_000 + format!("{frac:0<9}").parse::<i64>().unwrap();
    if neg {
        -ns
    } else {
        ns
    }
}

fn csv_rows(path: &str) -> Vec<Vec<String>> {
    println!("cargo:rerun-if-changed={path}");
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    text.lines().skip(1).filter(|l| !l.trim().is_empty()).map(|l| l.split(',').map(str::to_string).collect()).collect()
}

/// The VIO excerpt as little-endian records:
/// - `vio_imu.bin`: `t_ns i64, gyr[3] f32 (rad/s), acc[3] f32 (m/s²)` per sample (32 bytes);
/// - `vio_frames.bin`: per image `t_cam_ns i64, n u32`, then `n` × `feature_id u32, u f32, v f32`;
/// - `vio_setup.bin`: `t0_ns i64`, then f32: the start state `p[3] q[w, x, y, z] v[3] b_g[3] b_a[3]`, the camera
///   `fx fy cx cy k1 k2 p1 p2`, `T_imu_cam` (16, row-major), `time_offset_s`, `pixel_noise_px`, the IMU densities
///   `gyro_noise_density accel_noise_density gyro_random_walk accel_random_walk`, `gravity_mps2`.
fn vio_excerpt(out: &std::path::Path) {
    let dir = "../../tests/data/vio_v1_01_excerpt";
    let imu = csv_rows(&format!("{dir}/imu.csv"));
    let mut bytes = Vec::new();
    for r in &imu {
        bytes.extend_from_slice(&parse_ns(&r[0]).to_le_bytes());
        for x in &r[1..7] {
            bytes.extend_from_slice(&x.parse::<f32>().unwrap().to_le_bytes());
        }
    }
    fs::write(out.join("vio_imu.bin"), bytes).unwrap();
    let features = csv_rows(&format!("{dir}/features.csv"));
    // (time, [(feature id, u, v)]) per image.
    type Image = (i64, Vec<(u32, f32, f32)>);
    let mut frames: Vec<Image> = Vec::new();
    for r in &features {
        let t = parse_ns(&r[0]);
        let obs = (r[1].parse::<u32>().unwrap(), r[2].parse::<f32>().unwrap(), r[3].parse::<f32>().unwrap());
        match frames.last_mut() {
            Some((last, list)) if *last == t => list.push(obs),
            _ => frames.push((t, vec![obs])),
        }
    }
    let mut bytes = Vec::new();
    for (t, list) in &frames {
        bytes.extend_from_slice(&t.to_le_bytes());
        bytes.extend_from_slice(&(list.len() as u32).to_le_bytes());
        for (id, u, v) in list {
            bytes.extend_from_slice(&id.to_le_bytes());
            bytes.extend_from_slice(&u.to_le_bytes());
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    fs::write(out.join("vio_frames.bin"), bytes).unwrap();
    // The start: the ground truth at the first IMU sample (the simulator writes both at the same times).
    let gt = csv_rows(&format!("{dir}/groundtruth.csv"));
    let t0 = parse_ns(&imu[0][0]);
    let row = gt.iter().find(|r| parse_ns(&r[0]) == t0).expect("a ground-truth row at the first IMU sample");
    let mut setup: Vec<f32> = row[1..17].iter().map(|x| x.parse().unwrap()).collect();
    let yaml_path = format!("{dir}/camera.yaml");
    println!("cargo:rerun-if-changed={yaml_path}");
    let yaml = fs::read_to_string(&yaml_path).unwrap();
    let value = |key: &str| -> Vec<f32> {
        let line = yaml
            .lines()
            .map(|l| l.split('#').next().unwrap_or("").trim())
            .find(|l| l.starts_with(&format!("{key}:")))
            .unwrap_or_else(|| panic!("camera.yaml has no {key}"));
        let v = line[key.len() + 1..].trim().trim_start_matches('[').trim_end_matches(']');
        v.split(',').map(|x| x.trim().parse().unwrap()).collect()
    };
    for key in ["intrinsics", "distortion", "T_imu_cam", "time_offset_s", "pixel_noise_px"] {
        setup.extend(value(key));
    }
    for key in ["gyro_noise_density", "accel_noise_density", "gyro_random_walk", "accel_random_walk", "gravity_mps2"] {
        setup.extend(value(key));
    }
    assert_eq!(setup.len(), 16 + 8 + 16 + 2 + 5);
    let mut bytes = t0.to_le_bytes().to_vec();
    for x in setup {
        bytes.extend_from_slice(&x.to_le_bytes());
    }
    fs::write(out.join("vio_setup.bin"), bytes).unwrap();
}
