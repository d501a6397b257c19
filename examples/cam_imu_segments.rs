//! Repeatability of the camera–IMU calibration (closed forms, then \[Hol08\] Algorithm 6.2) on a recording folder:
//! the recording cut into K equal parts in time, each calibrated alone, beside the whole; differences from
//! Kalibr's published EuRoC cam0 calibration (the `euroc-imu-april` README), which is the reference there.
//!
//! `cargo run --release --features std --example cam_imu_segments -- ../shared/data/euroc-imu-april 3`
use liefuse::calib::camera_imu::{calibrate, CamImuOptions, Recording};
use liefuse::calib::gray_box::{refine, CamImuParams, GrayBoxOptions};
fn main() {
    let dir = std::env::args().nth(1).unwrap();
    let parts: usize = std::env::args().nth(2).map_or(3, |p| p.parse().expect("K: a count"));
    let rec = Recording::read(std::path::Path::new(&dir)).expect("a recording folder");
    let (t0, t1) = (rec.imu[0].t_ns, rec.imu.last().unwrap().t_ns);
    let kal = liefuse::nalgebra::Vector3::new(-0.0216401454975, -0.064676986768, 0.00981073058949);
    let kq = liefuse::nalgebra::UnitQuaternion::from_quaternion(liefuse::nalgebra::Quaternion::new(
        0.7123015, -0.0077072, 0.0104993, 0.7017528,
    ));
    let report = |name: &str, r: &Recording| {
        let c = calibrate(r, &CamImuOptions::default()).expect("closed forms");
        let g = refine(r, &CamImuParams::from(&c), &GrayBoxOptions::default()).expect("gray box");
        let d = liefuse::lie::so3::log(&(kq.inverse() * g.params.imu_from_cam.rotation));
        println!(
            "{name}: lever arm − Kalibr's {:.2?} mm, σ {:.2?} mm; rotation − Kalibr's {:.3?}°, σ {:.3?}°; t_d {:.3} ms; IMU noise ×{}",
            ((g.params.imu_from_cam.translation.vector - kal) * 1e3).as_slice(),
            (g.lever_arm_std_m * 1e3).as_slice(),
            d.map(f64::to_degrees).as_slice(),
            g.rotation_std_rad.map(f64::to_degrees).as_slice(),
            g.params.time_offset_s * 1e3,
            g.imu_noise_scale
        );
    };
    report("whole", &rec);
    for k in 0..parts {
        let a = t0 + (t1 - t0) / parts as i64 * k as i64;
        let b = t0 + (t1 - t0) / parts as i64 * (k as i64 + 1);
        let mut r = rec.clone();
        r.imu.retain(|s| s.t_ns >= a && s.t_ns <= b);
        r.frames.retain(|f| f.t_ns >= a && f.t_ns <= b);
        report(&format!("part {} of {parts}", k + 1), &r);
    }
}
