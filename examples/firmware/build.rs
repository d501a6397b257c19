//! Puts `memory.x` on the linker path and embeds a window of the BROAD excerpt as little-endian records: the time
//! `t_ns` (i64, 8 bytes), then as f32 `gyr[3] (rad/s), acc[3] (m/s²), mag[3] (µT), reference quaternion
//! [w, x, y, z]` (13 × 4 bytes).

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
        bytes.write_all(&ns_from_decimal(line.split(',').next().unwrap()).to_le_bytes()).unwrap();
        for x in &v[1..14] {
            bytes.write_all(&(*x as f32).to_le_bytes()).unwrap();
        }
    }
    fs::write(out.join("excerpt.bin"), bytes).unwrap();
}

/// A non-negative decimal time in seconds with up to nine fractional digits (`6.003500`) as whole nanoseconds,
/// exactly (the digits, not a binary float).
fn ns_from_decimal(text: &str) -> i64 {
    let (int, frac) = text.split_once('.').unwrap_or((text, ""));
    assert!(frac.len() <= 9, "time {text} has more than nine fractional digits");
    let frac_ns: i64 = format!("{frac:0<9}").parse().unwrap();
    int.parse::<i64>().unwrap() * 1_000_000_000 + frac_ns
}
