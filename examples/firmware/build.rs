//! Puts `memory.x` on the linker path and embeds a window of the BROAD excerpt as little-endian f32 records:
//! `dt_s, gyr[3] (rad/s), acc[3] (m/s²), mag[3] (µT), reference quaternion [w, x, y, z]` (14 × 4 bytes).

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
    let mut last_t: Option<f64> = None;
    for line in text.lines().filter(|l| !l.starts_with('#')).skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let t = v[0];
        let dt = last_t.map_or(0.0035, |p| t - p);
        last_t = Some(t);
        if t < WINDOW_S.0 || t >= WINDOW_S.1 {
            continue;
        }
        let record = [dt, v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9], v[10], v[11], v[12], v[13]];
        for x in record {
            bytes.write_all(&(x as f32).to_le_bytes()).unwrap();
        }
    }
    fs::write(out.join("excerpt.bin"), bytes).unwrap();
}
