//! Long-operation runs (issue 18), not quick tests: the attitude filter in f32 at 1 kHz for a simulated day, and
//! the MSCKF for a simulated hour in f32 and f64. Each writes a per-minute table (CSV) and a plot (PNG) into
//! `docs/` and prints the summary figures.
//!
//! ```text
//! cargo run --release --features mcap --example day_long -- attitude [HOURS]   (default 24)
//! cargo run --release --features mcap --example day_long -- msckf [MINUTES]    (default 60)
//! cargo run --release --features mcap --example day_long -- msckf-mc [RUNS] [MINUTES]   (default 8 runs of 60)
//! ```
//!
//! `msckf-mc` flies the same hour RUNS times in f64 with other noise seeds and prints the NEES averaged over the
//! runs at the end of every minute (per block, full 3×3 covariance blocks), beside the 95% band of such a mean:
//! one run's NEES is one draw, the Monte-Carlo mean is what tells consistency.
//!
//! Attitude: a smooth random motion (sums of sinusoids, 0.02–0.5 Hz, up to about 1 rad/s, with linear accelerations
//! up to about 1 m/s²), a gyro with white noise (0.005 °/s/√Hz), a bias that starts at 0.5 °/s and random-walks
//! (2·10⁻⁵ rad/s/√s), accelerometer and magnetometer noise; the filter runs the default configuration in f32 with the
//! magnetometer. Per minute: the worst quaternion-norm deviation of the published f32 estimate, the smallest
//! covariance eigenvalue, the bias error, heading and total orientation error.
//!
//! MSCKF: a closed Lissajous flight through a room of landmarks (the simulator of `liefuse sim-vio`), repeated for
//! the duration, EuRoC sensor noise; the desktop estimator (`Vio<f64, 12, 94, 512>`) and the same in f32. Per minute:
//! time per frame (median), position and orientation error, NEES, and the process's resident memory.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use liefuse::attitude::{AttitudeConfig, AttitudeFilter};
use liefuse::imu::ImuSample;
use liefuse::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map(String::as_str).unwrap_or("attitude");
    let amount: Option<f64> = args.get(2).and_then(|s| s.parse().ok());
    let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs");
    match mode {
        "attitude" => attitude::<f32>(amount.unwrap_or(24.0), &docs, "f32"),
        "attitude64" => attitude::<f64>(amount.unwrap_or(24.0), &docs, "f64"),
        "msckf" => msckf(amount.unwrap_or(60.0), &docs),
        "msckf-mc" => msckf_monte_carlo(
            amount.map_or(8, |r| r as u64),
            args.get(3).and_then(|s| s.parse().ok()).unwrap_or(60.0),
            &docs,
        ),
        _ => eprintln!("usage: day_long attitude [HOURS] | msckf [MINUTES] | msckf-mc [RUNS] [MINUTES]"),
    }
}

/// The resident memory of this process, MB (Linux `/proc/self/statm`).
fn rss_mb() -> f64 {
    let text = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    let pages: f64 = text.split_whitespace().nth(1).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    pages * 4096.0 / 1e6
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let mut n = || -> f64 { StandardNormal.sample(rng) };
    Vector3::new(n(), n(), n())
}

/// A smooth motion: body rate and world acceleration as sums of sinusoids.
struct Motion {
    /// (amplitude rad/s, angular frequency rad/s, phase) per axis and term.
    rate: Vec<[(f64, f64, f64); 3]>,
    accel: Vec<[(f64, f64, f64); 3]>,
}

impl Motion {
    fn new(rng: &mut ChaCha8Rng) -> Self {
        let mut term = |amp: f64| -> [(f64, f64, f64); 3] {
            let mut one = || {
                let u: f64 = rand::RngExt::random_range(rng, 0.0..1.0);
                let f_hz = 0.02 + 0.48 * u;
                let p: f64 = rand::RngExt::random_range(rng, 0.0..std::f64::consts::TAU);
                (amp, std::f64::consts::TAU * f_hz, p)
            };
            [one(), one(), one()]
        };
        Self { rate: (0..4).map(|_| term(0.25)).collect(), accel: (0..3).map(|_| term(0.3)).collect() }
    }

    fn eval(terms: &[[(f64, f64, f64); 3]], t: f64) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        for term in terms {
            for (i, (a, w, p)) in term.iter().enumerate() {
                v[i] += a * (w * t + p).sin();
            }
        }
        v
    }
}

/// Heading error (rotation about the world vertical) of `est` against `truth`, rad.
fn heading_error(est: &UnitQuaternion<f64>, truth: &UnitQuaternion<f64>) -> f64 {
    let e = est * truth.inverse();
    2.0 * (e.k / e.w).atan().abs()
}

struct MinuteRow {
    t_h: f64,
    columns: Vec<f64>,
}

fn attitude<T>(hours: f64, docs: &Path, name: &str)
where
    T: liefuse::Real + Into<f64>,
{
    let rate_hz = 1000.0;
    let dt = 1.0 / rate_hz;
    let steps = (hours * 3600.0 * rate_hz) as u64;
    let mut rng = ChaCha8Rng::seed_from_u64(20_261_215);
    let motion = Motion::new(&mut rng);
    let gyro_white = (0.005f64).to_radians() / dt.sqrt(); // per-sample σ of 0.005 °/s/√Hz
    let bias_walk = 2e-5 * dt.sqrt();
    let (acc_noise, mag_noise) = (0.02, 0.3);
    let g = Vector3::new(0.0, 0.0, 9.81);
    let mag_world = Vector3::new(0.0, 20.0, -40.0);
    let mut bias = Vector3::new(0.5f64, -0.3, 0.2).map(f64::to_radians);
    let mut truth = UnitQuaternion::<f64>::identity();
    let mut filter = AttitudeFilter::<T>::new(AttitudeConfig::default()).expect("default configuration");
    let mut rows: Vec<MinuteRow> = Vec::new();
    let (mut worst_norm, mut min_eig, mut worst_norm_all, mut min_eig_all) =
        (0.0f64, f64::INFINITY, 0.0f64, f64::INFINITY);
    let (mut sum_heading_sq, mut n_heading, mut worst_heading_after_1h) = (0.0, 0u64, 0.0f64);
    let (mut minute_total, mut minute_heading, mut minute_sq, mut minute_n) = (0.0f64, 0.0f64, 0.0f64, 0u32);
    let mut errors = 0u64;
    let mut uses: std::collections::BTreeMap<String, u64> = std::collections::BTreeMap::new();
    let (mut resets, mut clipped, mut stuck) = (0u64, 0u64, 0u64);
    let started = Instant::now();
    let samples_per_minute = (60.0 * rate_hz) as u64;
    for k in 0..steps {
        let t = k as f64 * dt;
        let w = Motion::eval(&motion.rate, t);
        truth *= UnitQuaternion::from_scaled_axis(w * dt);
        if k % 1024 == 0 {
            truth = UnitQuaternion::new_normalize(truth.into_inner());
        }
        bias += normal3(&mut rng) * bias_walk;
        let a_world = Motion::eval(&motion.accel, t);
        let gyr = w + bias + normal3(&mut rng) * gyro_white;
        let acc = truth.inverse() * (g + a_world) + normal3(&mut rng) * acc_noise;
        let mag = truth.inverse() * mag_world + normal3(&mut rng) * mag_noise;
        let sample =
            ImuSample { t_ns: (k as i64) * 1_000_000, gyr_body_rps: gyr.cast::<T>(), acc_body_mps2: acc.cast::<T>() };
        match filter.step(&sample, Some(&mag.cast::<T>())) {
            Err(_) => errors += 1,
            Ok(r) => {
                resets += u64::from(r.reset);
                clipped += u64::from(r.gyro_clipped_axes != 0);
                stuck += u64::from(r.gyro_stuck);
                if r.acc != liefuse::attitude::VectorUse::Pending {
                    *uses.entry(format!("acc {:?} / mag {:?}", r.acc, r.mag)).or_default() += 1;
                }
            }
        }
        if k % 50 == 0 {
            if let Some(s) = filter.state() {
                let q = s.current_world_from_body();
                let qc = q.quaternion().coords.map(Into::<f64>::into);
                worst_norm = worst_norm.max((qc.norm() - 1.0).abs());
                let est = UnitQuaternion::new_normalize(liefuse::nalgebra::Quaternion::from(qc));
                let total = est.angle_to(&truth);
                let heading = heading_error(&est, &truth);
                minute_total = minute_total.max(total);
                minute_heading = minute_heading.max(heading);
                minute_sq += heading * heading;
                minute_n += 1;
                if t > 600.0 {
                    sum_heading_sq += heading * heading;
                    n_heading += 1;
                }
                if t > 3600.0 {
                    worst_heading_after_1h = worst_heading_after_1h.max(heading);
                }
            }
        }
        if (k + 1) % samples_per_minute == 0 {
            let s = filter.state().expect("initialised");
            let p = s.covariance.map(Into::<f64>::into);
            let eig = p.symmetric_eigen().eigenvalues.min();
            min_eig = min_eig.min(eig);
            let bias_error = (s.gyro_bias_rps.map(Into::<f64>::into) - bias).norm();
            rows.push(MinuteRow {
                t_h: (k + 1) as f64 * dt / 3600.0,
                columns: vec![
                    worst_norm,
                    eig,
                    bias_error.to_degrees(),
                    minute_heading.to_degrees(),
                    minute_total.to_degrees(),
                    (minute_sq / f64::from(minute_n.max(1))).sqrt().to_degrees(),
                ],
            });
            worst_norm_all = worst_norm_all.max(worst_norm);
            min_eig_all = min_eig_all.min(min_eig);
            worst_norm = 0.0;
            min_eig = f64::INFINITY;
            minute_total = 0.0;
            minute_heading = 0.0;
            minute_sq = 0.0;
            minute_n = 0;
        }
    }
    let elapsed = started.elapsed().as_secs_f64();
    let last = rows.last().expect("at least a minute");
    let header = "t_h,worst_quaternion_norm_deviation,min_covariance_eigenvalue,bias_error_dps,worst_heading_error_deg,worst_total_error_deg,rms_heading_error_deg";
    write_table(&docs.join(format!("day_long_attitude_{name}.csv")), header, &rows);
    let mut summary = String::new();
    let rms_heading = (sum_heading_sq / n_heading.max(1) as f64).sqrt().to_degrees();
    writeln!(summary, "attitude filter, {name}, default configuration, 1 kHz, {hours} h simulated ({steps} steps)")
        .ok();
    writeln!(
        summary,
        "  wall time {elapsed:.1} s ({:.0} ns per step incl. simulation), {errors} refused steps",
        elapsed / steps as f64 * 1e9
    )
    .ok();
    writeln!(
        summary,
        "  resets {resets}, samples with a clipped axis {clipped}, stuck gyro {stuck}; updates: {uses:?}"
    )
    .ok();
    writeln!(
        summary,
        "  quaternion-norm deviation: final minute {:.2e}, worst {:.2e}",
        last.columns[0], worst_norm_all
    )
    .ok();
    writeln!(
        summary,
        "  smallest covariance eigenvalue: final {:.3e}, over the run {:.3e} (positive: SPD throughout)",
        last.columns[1], min_eig_all
    )
    .ok();
    writeln!(summary, "  bias error: final {:.4} deg/s", last.columns[2]).ok();
    writeln!(summary, "  heading error: RMS after 10 min {rms_heading:.3} deg, worst after 1 h {:.3} deg, final minute worst {:.3} deg", worst_heading_after_1h.to_degrees(), last.columns[3]).ok();
    print!("{summary}");
    std::fs::write(docs.join(format!("day_long_attitude_{name}.txt")), &summary).ok();
    plot(
        &docs.join(format!("day_long_attitude_{name}.png")),
        &format!("attitude filter, {name} at 1 kHz, one simulated day"),
        &rows,
        &[
            (0, "quaternion-norm deviation (per minute, worst)", true),
            (1, "smallest covariance eigenvalue", true),
            (2, "gyro-bias error (°/s)", false),
            (5, "heading error (°, RMS per minute)", false),
            (4, "orientation error (°, worst per minute)", false),
        ],
    );
}

fn write_table(path: &Path, header: &str, rows: &[MinuteRow]) {
    let mut text = String::from(header);
    text.push('\n');
    for r in rows {
        let cols: Vec<String> = r.columns.iter().map(|v| format!("{v:.6e}")).collect();
        writeln!(text, "{:.5},{}", r.t_h, cols.join(",")).ok();
    }
    std::fs::write(path, text).expect("docs/ is writable");
}

/// Panels of the per-minute table over time (log scale where asked).
fn plot(path: &Path, title: &str, rows: &[MinuteRow], panels: &[(usize, &str, bool)]) {
    register_font("sans-serif", FontStyle::Normal, include_bytes!("../assets/fonts/DejaVuSans.ttf")).ok();
    let root = BitMapBackend::new(path, (1200, 300 * panels.len() as u32)).into_drawing_area();
    root.fill(&WHITE).ok();
    let root = root.titled(title, ("sans-serif", 22)).unwrap_or(root);
    let areas = root.split_evenly((panels.len(), 1));
    let t1 = rows.last().map_or(1.0, |r| r.t_h);
    for (area, &(col, name, log)) in areas.iter().zip(panels) {
        let values: Vec<(f64, f64)> = rows.iter().map(|r| (r.t_h, r.columns[col])).collect();
        let (lo, hi) =
            values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, v)| (lo.min(v), hi.max(v)));
        let mut chart = ChartBuilder::on(area);
        chart.margin(10).x_label_area_size(30).y_label_area_size(80).caption(name, ("sans-serif", 16));
        if log {
            let (lo, hi) = (lo.max(1e-12) / 2.0, hi.max(lo.max(1e-12) * 10.0) * 2.0);
            if let Ok(mut c) = chart.build_cartesian_2d(0.0..t1, (lo..hi).log_scale()) {
                c.configure_mesh().x_desc("simulated time (h)").draw().ok();
                c.draw_series(LineSeries::new(values.iter().map(|&(t, v)| (t, v.max(lo))), &BLUE)).ok();
            }
        } else {
            let pad = 0.05 * (hi - lo).max(1e-9);
            if let Ok(mut c) = chart.build_cartesian_2d(0.0..t1, (lo - pad).min(0.0)..hi + pad) {
                c.configure_mesh().x_desc("simulated time (h)").draw().ok();
                c.draw_series(LineSeries::new(values.iter().copied(), &BLUE)).ok();
            }
        }
    }
    root.present().ok();
}

/// A closed flight of `minutes` through a room: a Lissajous loop (period 40 s) with the camera looking ahead.
fn flight(minutes: f64) -> Vec<liefuse::vio::spline::TimedPose> {
    let n = (minutes * 60.0 * 100.0) as usize;
    (0..=n)
        .map(|k| {
            let t = k as f64 * 0.01;
            let w = std::f64::consts::TAU / 40.0;
            let p = Vector3::new(2.5 * (w * t).sin(), 1.8 * (2.0 * w * t).sin(), 1.2 + 0.4 * (3.0 * w * t).sin());
            let v = Vector3::new(2.5 * w * (w * t).cos(), 3.6 * w * (2.0 * w * t).cos(), 1.2 * w * (3.0 * w * t).cos());
            let yaw = v.y.atan2(v.x);
            let roll = 0.15 * (0.7 * t).sin();
            let q = UnitQuaternion::from_euler_angles(roll, 0.1 * (0.5 * t).cos(), yaw);
            liefuse::vio::spline::TimedPose { t_s: t, world_from_body: Isometry3::from_parts(Translation3::from(p), q) }
        })
        .collect()
}

fn msckf(minutes: f64, docs: &Path) {
    use liefuse::vio::run::{groundtruth_at, run, Precision, RunOptions};
    use liefuse::vio::sim::{simulate, SimConfig};
    let started = Instant::now();
    let rss_start = rss_mb();
    let sim = simulate(&flight(minutes), &SimConfig::default(), 18).expect("a valid flight");
    let rss_sim = rss_mb();
    eprintln!(
        "simulated {minutes} min in {:.1} s, {} frames",
        started.elapsed().as_secs_f64(),
        sim.dataset.frames.len()
    );
    let gt = sim.dataset.groundtruth.as_ref().expect("ground truth");
    let mut summary = String::new();
    for (precision, name) in [(Precision::F64, "f64"), (Precision::F32, "f32")] {
        // `DAY_LONG_OPTIONS` may hold other settings as JSON (the fields of `RunOptions`), for experiments.
        let base: RunOptions = std::env::var("DAY_LONG_OPTIONS")
            .ok()
            .map(|j| serde_json::from_str(&j).expect("RunOptions as JSON"))
            .unwrap_or_default();
        let options = RunOptions { precision, ..base };
        let t = Instant::now();
        let result = run(&sim.dataset, &options).expect("the run completes");
        let wall = t.elapsed().as_secs_f64();
        let rss_end = rss_mb();
        // Per minute: the median frame time, the errors at the minute's last frame, the mean pose NEES (from the
        // reported standard deviations: the diagonal blocks).
        let mut rows: Vec<MinuteRow> = Vec::new();
        let t0 = result.estimates[0].state.t_ns;
        let mut bucket: (Vec<f64>, f64, f64, f64, usize) = (Vec::new(), 0.0, 0.0, 0.0, 0);
        let mut non_finite = 0usize;
        let mut split = ([0.0f64; 6], 0usize);
        for (k, (e, ms)) in result.estimates.iter().zip(&result.update_ms).enumerate() {
            let s = &e.state;
            if !s.world_from_body.translation.vector.iter().chain(e.position_std_m.iter()).all(|v| v.is_finite()) {
                non_finite += 1;
                continue;
            }
            let truth = groundtruth_at(gt, s.t_ns).expect("truth at every estimate");
            let dp = truth.world_from_body.translation.vector - s.world_from_body.translation.vector;
            let dr = (truth.world_from_body.rotation * s.world_from_body.rotation.inverse()).scaled_axis();
            let nees = (0..3)
                .map(|i| (dp[i] / e.position_std_m[i]).powi(2) + (dr[i] / e.orientation_std_rad[i]).powi(2))
                .sum::<f64>();
            // Per axis (world x, y, z), position then orientation: where an over-confidence lives.
            for i in 0..3 {
                split.0[i] += (dp[i] / e.position_std_m[i]).powi(2);
                split.0[3 + i] += (dr[i] / e.orientation_std_rad[i]).powi(2);
            }
            split.1 += 1;
            bucket.0.push(*ms);
            bucket.1 = dp.norm();
            bucket.2 = dr.norm().to_degrees();
            bucket.3 += nees;
            bucket.4 += 1;
            let minute = ((s.t_ns - t0) as f64 * 1e-9 / 60.0) as usize;
            let last_of_minute = result
                .estimates
                .get(k + 1)
                .is_none_or(|n| ((n.state.t_ns - t0) as f64 * 1e-9 / 60.0) as usize != minute);
            if last_of_minute && minute % 10 == 9 && std::env::var_os("DAY_LONG_TRACE").is_some() {
                let n = split.1 as f64;
                eprintln!(
                    "{name} minutes {}-{minute}: NEES per axis, position x y z {:.2} {:.2} {:.2}, orientation x y z {:.2} {:.2} {:.2}",
                    minute - 9,
                    split.0[0] / n, split.0[1] / n, split.0[2] / n, split.0[3] / n, split.0[4] / n, split.0[5] / n
                );
                split = ([0.0; 6], 0);
            }
            if last_of_minute {
                bucket.0.sort_by(f64::total_cmp);
                let median = bucket.0[bucket.0.len() / 2];
                rows.push(MinuteRow {
                    t_h: (minute + 1) as f64 / 60.0,
                    columns: vec![median, bucket.1, bucket.2, bucket.3 / bucket.4 as f64],
                });
                bucket = (Vec::new(), 0.0, 0.0, 0.0, 0);
            }
        }
        if std::env::var_os("DAY_LONG_TRACE").is_some() {
            // Per minute: updates discarded, tracks used and rejected, frames without an update.
            let mut m = (0usize, 0usize, 0usize, 0usize, 0usize);
            for (k, (e, r)) in result.estimates.iter().zip(&result.reports).enumerate() {
                m.0 += usize::from(r.update_discarded);
                m.1 += r.stats.used;
                m.2 += r.stats.rejected;
                m.3 += usize::from(r.passes == 0);
                m.4 += 1;
                let minute = ((e.state.t_ns - t0) as f64 * 1e-9 / 60.0) as usize;
                let last = result
                    .estimates
                    .get(k + 1)
                    .is_none_or(|n| ((n.state.t_ns - t0) as f64 * 1e-9 / 60.0) as usize != minute);
                if last {
                    eprintln!(
                        "{name} minute {minute}: discarded {}, tracks used {:.1} rejected {:.1} per frame, no update {}",
                        m.0, m.1 as f64 / m.4 as f64, m.2 as f64 / m.4 as f64, m.3
                    );
                    m = (0, 0, 0, 0, 0);
                }
            }
        }
        if let Some(k) = result.estimates.iter().position(|e| {
            !e.state.world_from_body.translation.vector.iter().chain(e.position_std_m.iter()).all(|v| v.is_finite())
        }) {
            let e = &result.estimates[k];
            eprintln!(
                "{name}: first non-finite estimate at frame {k} ({:.1} min): std {:?}, position {:?}",
                (e.state.t_ns - t0) as f64 * 1e-9 / 60.0,
                e.position_std_m,
                e.state.world_from_body.translation.vector
            );
            for j in k.saturating_sub(3)..(k + 2).min(result.reports.len()) {
                eprintln!("  frame {j}: {:?} std {:?}", result.reports[j], result.estimates[j].position_std_m);
            }
        }
        let (first, last) = (&rows[0].columns, &rows[rows.len() - 1].columns);
        let worst_nees = rows.iter().map(|r| r.columns[3]).fold(0.0, f64::max);
        writeln!(
            summary,
            "MSCKF {name}, {minutes} min simulated, {} frames, wall {wall:.1} s: frame time median {:.3} ms (first minute {:.3}, last {:.3}), \
             p99 {:.3} ms; position RMSE {:.3} m, orientation RMSE {:.3} deg, final position error {:.3} m; pose NEES (6 dof, diagonal \
             blocks) first minute {:.2}, last {:.2}, worst minute {:.2}; non-finite estimates {non_finite}; RSS start {rss_start:.0} MB, \
             after the simulation {rss_sim:.0} MB, after the run {rss_end:.0} MB",
            result.estimates.len(),
            result.update_ms_median,
            first[0],
            last[0],
            result.update_ms_p99,
            result.position_rmse_m,
            result.orientation_rmse_deg,
            last[1],
            first[3],
            last[3],
            worst_nees,
        )
        .ok();
        write_table(
            &docs.join(format!("hour_msckf_{name}.csv")),
            "t_h,update_ms_median,position_error_m,orientation_error_deg,nees_pose",
            &rows,
        );
        plot(
            &docs.join(format!("hour_msckf_{name}.png")),
            &format!("MSCKF ({name}), a simulated flight of {minutes} min"),
            &rows,
            &[
                (0, "time per frame, median per minute (ms)", false),
                (1, "position error at the end of each minute (m)", false),
                (2, "orientation error (°)", false),
                (3, "pose NEES (6 dof), mean per minute", true),
            ],
        );
    }
    print!("{summary}");
    std::fs::write(docs.join("hour_msckf.txt"), &summary).ok();
}

/// The `q` quantile of χ²(k) by the Wilson–Hilferty approximation (accurate to a few 10⁻³ relative for k ≥ 10).
fn chi2_quantile(k: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

/// The hour of `msckf` flown `runs` times in f64 with other noise seeds: per minute, the position and orientation
/// NEES (3 dof each, from the 3×3 blocks) at the minute's last frame averaged over the runs.
fn msckf_monte_carlo(runs: u64, minutes: f64, docs: &Path) {
    use liefuse::vio::run::{run, RunOptions};
    use liefuse::vio::sim::{simulate, SimConfig};
    let trajectory = flight(minutes);
    let n_min = minutes as usize;
    // Per minute: sums over runs of the position and orientation NEES at the minute's last frame.
    let mut sums = vec![(0.0f64, 0.0f64); n_min];
    let mut finals = Vec::new();
    for r in 0..runs {
        let started = Instant::now();
        let sim = simulate(&trajectory, &SimConfig::default(), 1000 + r).expect("a valid flight");
        let result = run(&sim.dataset, &RunOptions::default()).expect("the run completes");
        let t0 = result.estimates[0].state.t_ns;
        for (k, (e, &(nees_p, nees_r))) in result.estimates.iter().zip(&result.nees_per_frame).enumerate() {
            let minute = ((e.state.t_ns - t0) as f64 * 1e-9 / 60.0) as usize;
            let last = result
                .estimates
                .get(k + 1)
                .is_none_or(|n| ((n.state.t_ns - t0) as f64 * 1e-9 / 60.0) as usize != minute);
            if !last || minute >= n_min {
                continue;
            }
            sums[minute].0 += nees_p;
            sums[minute].1 += nees_r;
        }
        finals.push((result.position_rmse_m, result.orientation_rmse_deg));
        eprintln!(
            "run {r}: position RMSE {:.3} m, orientation RMSE {:.3} deg, {:.1} s",
            result.position_rmse_m,
            result.orientation_rmse_deg,
            started.elapsed().as_secs_f64()
        );
    }
    let k = 3.0 * runs as f64;
    let (lo, hi) = (chi2_quantile(k, -1.959_964) / runs as f64, chi2_quantile(k, 1.959_964) / runs as f64);
    let mut text = format!(
        "MSCKF f64, {runs} runs of {minutes} min (noise seeds 1000..{}), NEES at each minute's end averaged over the runs; \
         95% band of such a mean for 3 dof: {lo:.2}..{hi:.2}\nminute,position_nees_3dof,orientation_nees_3dof\n",
        1000 + runs - 1
    );
    let mut outside = (0usize, 0usize);
    for (m, (p, o)) in sums.iter().enumerate() {
        let (p, o) = (p / runs as f64, o / runs as f64);
        outside.0 += usize::from(!(lo..=hi).contains(&p));
        outside.1 += usize::from(!(lo..=hi).contains(&o));
        writeln!(text, "{},{p:.3},{o:.3}", m + 1).ok();
    }
    let mean = |f: fn(&(f64, f64)) -> f64| sums.iter().map(f).sum::<f64>() / (sums.len() as f64 * runs as f64);
    writeln!(
        text,
        "minutes outside the band: position {} of {n_min}, orientation {} of {n_min}; mean over all minutes: position {:.2}, \
         orientation {:.2}; per-run RMSE (m, deg): {:?}",
        outside.0,
        outside.1,
        mean(|s| s.0),
        mean(|s| s.1),
        finals.iter().map(|(p, o)| (format!("{p:.3}"), format!("{o:.3}"))).collect::<Vec<_>>()
    )
    .ok();
    print!("{text}");
    std::fs::write(docs.join("hour_msckf_monte_carlo.txt"), &text).ok();
}
