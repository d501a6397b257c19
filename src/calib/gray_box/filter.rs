//! The EKF of Algorithm 6.2 ((6.1)–(6.3)) over a prepared recording: its normalised innovations for one `θ`.

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector2, Vector3};

use super::{GrayBoxOptions, Theta};
use crate::calib::camera_imu::{target_poses, CamImuError, ImuNoise, PosedFrame, Recording};
use crate::lie::so3;

type M9 = SMatrix<f64, 9, 9>;
type V9 = SVector<f64, 9>;

/// The prepared problem: IMU arrays, the images inside the IMU span, the fixed inlier mask.
pub(super) struct Problem<'a> {
    pub(super) t_imu: Vec<f64>,
    pub(super) imu: &'a [crate::imu::ImuSample<f64>],
    pub(super) frames: Vec<PosedFrame>,
    pub(super) t_img: Vec<f64>,
    pub(super) inlier: Vec<Vec<bool>>,
    pub(super) r_meas: f64,
    pub(super) q_acc: f64,
    pub(super) q_gyr: f64,
    pub(super) noise: ImuNoise,
}

/// The parameters at `x` relative to the rotation base `r_bc0`.
struct Unpacked {
    r_cb: Matrix3<f64>,
    c_b: Vector3<f64>,
    bg: Vector3<f64>,
    ba: Vector3<f64>,
    g: Vector3<f64>,
    td: f64,
}

fn unpack(r_bc0: &UnitQuaternion<f64>, x: &Theta) -> Unpacked {
    let v = |k: usize| Vector3::new(x[k], x[k + 1], x[k + 2]);
    let r_bc = r_bc0 * so3::exp(&v(0));
    Unpacked {
        r_cb: r_bc.to_rotation_matrix().into_inner().transpose(),
        c_b: v(3),
        bg: v(6),
        ba: v(9),
        g: v(12),
        td: x[15],
    }
}

impl Problem<'_> {
    /// The IMU signals at `t` (s from the first sample), interpolated by the Catmull–Rom cubic through the four
    /// samples around it (linear next to the ends): linear interpolation biases the lever arm by a fraction of its
    /// σ at 100 Hz (0.8 mm in `tests/gray_box.rs`; the error falls with the square of the sample interval).
    fn imu_at(&self, t: f64, cursor: &mut usize) -> (Vector3<f64>, Vector3<f64>) {
        while *cursor + 2 < self.t_imu.len() && self.t_imu[*cursor + 1] <= t {
            *cursor += 1;
        }
        let i = *cursor;
        let (t0, t1) = (self.t_imu[i], self.t_imu[i + 1]);
        let u = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        let s = |k: usize| (self.imu[k].gyr_body_rps, self.imu[k].acc_body_mps2);
        if i == 0 || i + 2 >= self.imu.len() {
            let ((g0, a0), (g1, a1)) = (s(i), s(i + 1));
            return (g0 * (1.0 - u) + g1 * u, a0 * (1.0 - u) + a1 * u);
        }
        let (u2, u3) = (u * u, u * u * u);
        let w = [
            0.5 * (-u + 2.0 * u2 - u3),
            0.5 * (2.0 - 5.0 * u2 + 3.0 * u3),
            0.5 * (u + 4.0 * u2 - 3.0 * u3),
            0.5 * (-u2 + u3),
        ];
        let (mut g, mut a) = (Vector3::zeros(), Vector3::zeros());
        for (j, wj) in w.iter().enumerate() {
            let (gj, aj) = s(i + j - 1);
            g += gj * *wj;
            a += aj * *wj;
        }
        (g, a)
    }

    /// The body pose at image `k` from its target pose through the parameters.
    fn body_at(&self, k: usize, p: &Unpacked) -> (Matrix3<f64>, Vector3<f64>) {
        let target_from_cam = self.frames[k].cam_from_target.inverse();
        let r_eb = target_from_cam.rotation.to_rotation_matrix().into_inner() * p.r_cb;
        (r_eb, target_from_cam.translation.vector - r_eb * p.c_b)
    }

    /// Runs the EKF over images `0..end`; writes the normalised innovations of images `from..end` (inliers, in
    /// order) into `eps` (cleared first) and, when asked, each image's `(start, count)` in it. Returns false when
    /// the run left the IMU span or lost definiteness.
    pub(super) fn run(
        &self,
        r_bc0: &UnitQuaternion<f64>,
        x: &Theta,
        from: usize,
        end: usize,
        eps: &mut Vec<f64>,
        mut spans: Option<&mut Vec<(usize, usize)>>,
    ) -> Option<f64> {
        eps.clear();
        let mut log_s = 0.0;
        let p = unpack(r_bc0, x);
        let (mut r_eb, mut b) = self.body_at(0, &p);
        // The velocity at the first image from a parabola through the first three positions.
        let ((_, b1), (_, b2)) = (self.body_at(1, &p), self.body_at(2, &p));
        let (h1, h2) = (self.t_img[1] - self.t_img[0], self.t_img[2] - self.t_img[0]);
        let mut v = ((b1 - b) * (h2 / h1) - (b2 - b) * (h1 / h2)) / (h2 - h1);
        let mut cov = M9::zeros();
        for i in 0..3 {
            cov[(i, i)] = 1e-4;
            cov[(3 + i, 3 + i)] = 0.09;
            cov[(6 + i, 6 + i)] = 1f64.to_radians().powi(2);
        }
        let mut t = self.t_img[0] + p.td;
        if t < self.t_imu[0] {
            return None;
        }
        let mut cursor = 0;
        for k in 0..end {
            let tau = self.t_img[k] + p.td;
            if tau > *self.t_imu.last().unwrap_or(&0.0) {
                return None;
            }
            // Propagation (6.1)–(6.2) to tau over the IMU sample times in between.
            while t < tau {
                let next_sample = {
                    let mut c = cursor;
                    while c + 1 < self.t_imu.len() && self.t_imu[c] <= t {
                        c += 1;
                    }
                    self.t_imu[c]
                };
                let next = if next_sample > t { next_sample.min(tau) } else { tau };
                let h = next - t;
                // The mean in two half steps, each by the midpoint rule with the specific force rotated by the
                // orientation at its middle (on the tests' motion at 100 Hz this takes the lever arm's
                // discretisation bias from 0.42 mm in one step to 0.10 mm).
                let mut rf = Vector3::zeros();
                for half in 0..2 {
                    let hh = 0.5 * h;
                    let (w, a) = self.imu_at(t + hh * (half as f64 + 0.5), &mut cursor);
                    let (omega, f) = (w - p.bg, a - p.ba);
                    let r_mid = r_eb * so3::exp(&(omega * (0.5 * hh))).to_rotation_matrix().into_inner();
                    let rf_half = r_mid * f;
                    let acc = rf_half + p.g;
                    b += v * hh + acc * (0.5 * hh * hh);
                    v += acc * hh;
                    r_eb *= so3::exp(&(omega * hh)).to_rotation_matrix().into_inner();
                    rf += rf_half * 0.5;
                }
                // δp' = δp + h δv − ½h²[Rf]×δθ, δv' = δv − h[Rf]×δθ, δθ' = δθ.
                let mut fm = M9::identity();
                let hat = so3::hat(&rf);
                fm.fixed_view_mut::<3, 3>(0, 3).copy_from(&(Matrix3::identity() * h));
                fm.fixed_view_mut::<3, 3>(0, 6).copy_from(&(hat * (-0.5 * h * h)));
                fm.fixed_view_mut::<3, 3>(3, 6).copy_from(&(hat * -h));
                cov = fm * cov * fm.transpose();
                for i in 0..3 {
                    cov[(i, i)] += self.q_acc * h * h * h / 3.0;
                    cov[(i, 3 + i)] += self.q_acc * h * h / 2.0;
                    cov[(3 + i, i)] += self.q_acc * h * h / 2.0;
                    cov[(3 + i, 3 + i)] += self.q_acc * h;
                    cov[(6 + i, 6 + i)] += self.q_gyr * h;
                }
                t = next;
            }
            // The corners (6.3), one scalar at a time, linearised at the prior.
            let start = eps.len();
            let r_be = r_eb.transpose();
            let r_ce = p.r_cb * r_be;
            let mut dx = V9::zeros();
            for ((pe, y), &keep) in self.frames[k].points.iter().zip(&self.inlier[k]) {
                if !keep {
                    continue;
                }
                let d = pe - b;
                let pc = r_ce * d - p.r_cb * p.c_b;
                if pc.z < 1e-3 {
                    if k >= from {
                        eps.extend_from_slice(&[0.0, 0.0]);
                    }
                    continue;
                }
                let iz = 1.0 / pc.z;
                let pred = Vector2::new(pc.x * iz, pc.y * iz);
                let dpi = SMatrix::<f64, 2, 3>::new(iz, 0.0, -pc.x * iz * iz, 0.0, iz, -pc.y * iz * iz);
                let (h_pos, h_rot) = (dpi * (-r_ce), dpi * (r_ce * so3::hat(&d)));
                for row in 0..2 {
                    let mut hr = V9::zeros();
                    for c in 0..3 {
                        hr[c] = h_pos[(row, c)];
                        hr[6 + c] = h_rot[(row, c)];
                    }
                    let e = y[row] - pred[row] - hr.dot(&dx);
                    let ph = cov * hr;
                    let s = hr.dot(&ph) + self.r_meas;
                    if s.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                        return None;
                    }
                    if k >= from {
                        eps.push(e / s.sqrt());
                        log_s += s.ln();
                    }
                    let gain = ph / s;
                    dx += gain * e;
                    cov -= gain * ph.transpose();
                }
            }
            cov = (cov + cov.transpose()) * 0.5;
            b += Vector3::new(dx[0], dx[1], dx[2]);
            v += Vector3::new(dx[3], dx[4], dx[5]);
            r_eb = so3::exp(&Vector3::new(dx[6], dx[7], dx[8])).to_rotation_matrix().into_inner() * r_eb;
            if let Some(spans) = spans.as_deref_mut() {
                if k >= from {
                    spans.push((start, eps.len() - start));
                }
            }
        }
        (eps.iter().all(|e| e.is_finite()) && log_s.is_finite()).then_some(log_s)
    }

    /// Multiplies the IMU noise densities of the recording by `scale`.
    pub(super) fn set_noise_scale(&mut self, scale: f64) {
        self.q_acc = self.noise.accel_noise_density.powi(2) * scale * scale;
        self.q_gyr = self.noise.gyro_noise_density.powi(2) * scale * scale;
    }
}

pub(super) fn too_little(m: impl Into<String>) -> CamImuError {
    CamImuError::TooLittleData(m.into())
}

/// The problem of a recording: its posed images inside the IMU span (with a margin of `|t_d| + 50 ms`), all
/// corners inliers but `outliers` (`(image stamp, corner index)`).
pub(super) fn prepare<'a>(
    rec: &'a Recording,
    options: &GrayBoxOptions,
    time_offset_s: f64,
    outliers: &[(i64, usize)],
) -> Result<(Problem<'a>, f64), CamImuError> {
    let noise = options
        .imu_noise
        .or(rec.imu_noise)
        .ok_or_else(|| too_little("no IMU noise model: the folder has no imu.yaml (or use the closed forms alone)"))?;
    if rec.imu.len() < 2 {
        return Err(too_little("fewer than 2 IMU samples"));
    }
    let (posed, _) = target_poses(rec, &options.closed_form);
    let t0 = rec.imu[0].t_ns;
    let secs = |t_ns: i64| (t_ns - t0) as f64 * 1e-9;
    let t_imu: Vec<f64> = rec.imu.iter().map(|s| secs(s.t_ns)).collect();
    let margin = time_offset_s.abs() + 0.05;
    let last = t_imu[t_imu.len() - 1];
    let frames: Vec<PosedFrame> = posed
        .into_iter()
        .filter(|f| secs(f.t_ns) > margin && secs(f.t_ns) < last - margin && f.points.len() >= 4)
        .collect();
    if frames.len() < options.burn_in_images + 20 {
        return Err(too_little(format!("only {} images with a target pose inside the IMU span", frames.len())));
    }
    let t_img = frames.iter().map(|f| secs(f.t_ns)).collect();
    let inlier =
        frames.iter().map(|f| (0..f.points.len()).map(|j| !outliers.contains(&(f.t_ns, j))).collect()).collect();
    // Per axis, with the 6 degrees of freedom of each pose fit taken off.
    let dof: usize = frames.iter().map(|f| 2 * f.points.len() - 6).sum();
    let sigma_px = options.pixel_sigma_px.unwrap_or((frames.iter().map(|f| f.sq_px).sum::<f64>() / dof as f64).sqrt());
    if !(sigma_px.is_finite() && sigma_px > 0.0) {
        return Err(too_little(format!("the corner noise {sigma_px} px is not positive")));
    }
    let f = 0.5 * (rec.camera.fx + rec.camera.fy);
    let problem = Problem {
        t_imu,
        imu: &rec.imu,
        frames,
        t_img,
        inlier,
        r_meas: (sigma_px / f).powi(2),
        q_acc: noise.accel_noise_density.powi(2),
        q_gyr: noise.gyro_noise_density.powi(2),
        noise,
    };
    Ok((problem, sigma_px))
}
