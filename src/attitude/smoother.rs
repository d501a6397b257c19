//! The offline smoother (std, beyond the thesis): a forward pass of [`AttitudeFilter`] that keeps, per unscented
//! update, the prior, the posterior and the time update's cross-covariance, then a backward Rauch–Tung–Striebel
//! pass on SO(3)×R³ (H. E. Rauch, F. Tung, C. T. Striebel, *Maximum likelihood estimates of linear dynamic
//! systems*, AIAA J. 3(8), 1965; in its unscented form, S. Särkkä, *Unscented Rauch–Tung–Striebel smoother*, IEEE
//! TAC 53(3), 2008), with the errors in the filter's own parameterisation (`R = Exp(δθ)·R̂`, `b = b̂ + δb`):
//!
//! `G_k = C_{k+1}·(P⁻_{k+1})⁻¹`, `δ = [Log(R^s_{k+1}·(R⁻_{k+1})ᵀ), b^s_{k+1} − b⁻_{k+1}]`,
//! `R^s_k = Exp((G_k·δ)_θ)·R⁺_k`, `b^s_k = b⁺_k + (G_k·δ)_b`, `P^s_k = P⁺_k + G_k·(P^s_{k+1} − P⁻_{k+1})·G_kᵀ`,
//!
//! where `C_{k+1} = cov(x⁺_k, x⁻_{k+1})` comes from the sigma points of the time update. Between updates (the
//! filter gathers samples at [`AttitudeConfig::update_rate_hz`](super::AttitudeConfig::update_rate_hz)) each
//! sample's forward estimate is corrected by the smoothed corrections at the two updates around it, interpolated
//! in the tangent space by time. A reset or an initialisation breaks the chain: the smoother does not carry
//! information across it. Uses future samples: for post-processing, as VQF's offline mode.
//!
//! **The accelerometer, offline.** The causal filter measures gravity through a low-pass of the accelerometer in a
//! strapdown frame ([`AttitudeConfig::acc_lowpass_time_s`](super::AttitudeConfig::acc_lowpass_time_s)), a lagged
//! and strongly correlated measurement; smoothing it in both directions gains little (on BROAD, 6D inclination
//! 0.78° → 0.72°). With future samples at hand, the smoother instead (1) runs the causal filter, (2) rotates the
//! accelerometer into the world frame of that estimate, filters it there forwards and backwards with the same
//! Butterworth low-pass (zero phase: no lag), rotates it back, and (3) runs the filter again on these readings, with
//! its own low-pass off (the measurement refers to its own time, `H = [E 0]`), and the backward pass on that second
//! run. The forward-backward filter has the square of the low-pass's magnitude response; its time constant is the
//! configured one times `(√2 − 1)^{1/4} ≈ 0.80`, which puts its −3 dB point where the causal filter has it (derived,
//! not fitted). The same idea as the zero-phase inertial-frame low-pass of VQF's offline mode (D. Laidig, T. Seel,
//! *VQF*, Information Fusion 91, 2023).

use std::vec::Vec;

use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};

use super::filter::{AttitudeError, AttitudeFilter, Prior};
use super::preprocess::{butterworth2, svf_step};
use crate::imu::ImuSample;
use crate::lie::so3;
use crate::linalg::{cholesky_lower, cholesky_solve};
use crate::Real;

/// One unscented update of the forward pass.
struct Update<T: Real> {
    /// The sample it ran at.
    index: usize,
    /// Its prior; `None` when the chain is broken before it (initialisation, reset).
    prior: Option<Prior<T>>,
    posterior: (UnitQuaternion<T>, Vector3<T>, Matrix6<T>),
}

/// A smoothed estimate at one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Smoothed<T: Real> {
    /// Orientation, body to world (ENU).
    pub world_from_body: UnitQuaternion<T>,
    /// Gyro bias, rad/s (that of the update at or before the sample, smoothed).
    pub gyro_bias_rps: Vector3<T>,
}

/// `(√2 − 1)^{1/4}`: a second-order Butterworth low-pass run forwards and backwards with this fraction of a time
/// constant has its −3 dB point where the low-pass run once has it (`(1 + x⁴)² = 2` at `x = (√2 − 1)^{1/4}`).
const ZERO_PHASE_TAU_FRACTION: f64 = 0.802_741_902_281_751_3;

impl<T: Real> AttitudeFilter<T> {
    /// Runs the filter over `samples` (with `mag_body`, one per sample, when given) from its current state, then
    /// smooths backwards: one smoothed estimate per sample (`None` for the samples before the filter was
    /// initialised, which it did not accept as a first measurement). With the accelerometer low-pass configured the
    /// smoothing runs on a second pass over the zero-phase low-passed accelerometer (module documentation).
    ///
    /// The filter is left in the state of the causal pass over the samples (as [`step`](Self::step) over each
    /// would leave it), so that it can continue causally. An error stops the causal pass: it returns the sample's
    /// index with the error, and the filter keeps the state of the sample before.
    pub fn smooth(
        &mut self,
        samples: &[ImuSample<T>],
        mag_body: Option<&[Vector3<T>]>,
    ) -> Result<Vec<Option<Smoothed<T>>>, (usize, AttitudeError)> {
        let Some(tau) = self.config.acc_lowpass_time_s else { return self.smoothed_pass(samples, mag_body) };
        let start = self.clone();
        // (1) The causal pass: the frame the accelerometer is filtered in, and the filter's final state.
        let mut frame: Vec<Option<UnitQuaternion<T>>> = Vec::with_capacity(samples.len());
        for (k, sample) in samples.iter().enumerate() {
            self.step(sample, mag_body.map(|m| &m[k])).map_err(|e| (k, e))?;
            frame.push(self.world_from_body());
        }
        // (2) The accelerometer through the zero-phase low-pass in that frame (before the filter's first estimate,
        // in the frame of that estimate).
        let Some(first) = frame.iter().flatten().next().copied() else {
            return Ok(vec![None; samples.len()]);
        };
        let mut held = first;
        let frame: Vec<UnitQuaternion<T>> = frame
            .into_iter()
            .map(|q| {
                held = q.unwrap_or(held);
                held
            })
            .collect();
        let filtered = zero_phase_lowpass(samples, &frame, tau * nalgebra::convert::<f64, T>(ZERO_PHASE_TAU_FRACTION));
        let readings: Vec<ImuSample<T>> =
            samples.iter().zip(&filtered).map(|(s, a)| ImuSample { acc_body_mps2: *a, ..*s }).collect();
        // (3) The filter again from the same start on those readings, without its own low-pass, and smoothed.
        let mut config = start.config;
        config.acc_lowpass_time_s = None;
        let mut second = start;
        second.config = config;
        second.lowpass_coefficients = [T::zero(); 4];
        second.smoothed_pass(&readings, mag_body)
    }

    /// The forward pass keeping what the backward pass needs, then the backward pass.
    fn smoothed_pass(
        &mut self,
        samples: &[ImuSample<T>],
        mag_body: Option<&[Vector3<T>]>,
    ) -> Result<Vec<Option<Smoothed<T>>>, (usize, AttitudeError)> {
        let mut forward: Vec<Option<(UnitQuaternion<T>, Vector3<T>)>> = Vec::with_capacity(samples.len());
        let mut updates: Vec<Update<T>> = Vec::new();
        for (k, sample) in samples.iter().enumerate() {
            let mut prior = None;
            let report = self.step_recorded(sample, mag_body.map(|m| &m[k]), Some(&mut prior)).map_err(|e| (k, e))?;
            let state = self.state();
            forward.push(state.map(|s| (s.current_world_from_body(), s.gyro_bias_rps)));
            let Some(s) = state else { continue };
            if report.initialized || prior.is_some() || report.reset {
                let prior = if report.reset || report.initialized { None } else { prior };
                updates.push(Update { index: k, prior, posterior: (s.world_from_body, s.gyro_bias_rps, s.covariance) });
            }
        }
        let corrections = backward(&updates);
        Ok(interpolate(samples, &forward, &updates, &corrections))
    }
}

/// The accelerometer readings rotated into the world by `frame` (one orientation per sample), low-passed there
/// forwards and then backwards by the second-order Butterworth filter of time constant `tau` (each run starting in
/// the steady state of its first input), and rotated back into the body.
fn zero_phase_lowpass<T: Real>(samples: &[ImuSample<T>], frame: &[UnitQuaternion<T>], tau: T) -> Vec<Vector3<T>> {
    let mut world: Vec<Vector3<T>> = samples.iter().zip(frame).map(|(s, q)| q * s.acc_body_mps2).collect();
    // The coefficients of each interval, `coefficients[k]` between samples k and k + 1.
    let coefficients: Vec<(T, T, T)> =
        samples.windows(2).map(|w| butterworth2(crate::imu::duration_s::<T>(w[0].t_ns, w[1].t_ns), tau)).collect();
    let (Some(&first), Some(n)) = (world.first(), world.len().checked_sub(1)) else { return world };
    let mut states = [Vector3::zeros(), first];
    for (a, &co) in world[1..].iter_mut().zip(&coefficients) {
        *a = svf_step(&mut states, a, co);
    }
    let mut states = [Vector3::zeros(), world[n]];
    for (a, &co) in world[..n].iter_mut().rev().zip(coefficients.iter().rev()) {
        *a = svf_step(&mut states, a, co);
    }
    world.iter().zip(frame).map(|(a, q)| q.inverse() * a).collect()
}

/// The smoothed corrections `[Log(R^s·(R⁺)ᵀ), b^s − b⁺]` at every update, and the corrections
/// `[Log(R^s_k·(R⁻_k)ᵀ), …]` relative to each update's prior (zero where the chain breaks).
fn backward<T: Real>(updates: &[Update<T>]) -> Vec<(Vector6<T>, Vector6<T>)> {
    let n = updates.len();
    let mut out = vec![(Vector6::zeros(), Vector6::zeros()); n];
    let Some(last) = updates.last() else { return out };
    let (mut rs, mut bs, mut ps) = last.posterior;
    for k in (0..n.saturating_sub(1)).rev() {
        let (r_post, b_post, p_post) = updates[k].posterior;
        let next = &updates[k + 1];
        let Some(prior) = next.prior.as_ref() else {
            (rs, bs, ps) = (r_post, b_post, p_post);
            continue;
        };
        let rot = so3::log(&(rs * prior.world_from_body.inverse()));
        let db = bs - prior.gyro_bias_rps;
        let delta = Vector6::new(rot.x, rot.y, rot.z, db.x, db.y, db.z);
        let Some(l) = cholesky_lower(&prior.covariance) else {
            (rs, bs, ps) = (r_post, b_post, p_post);
            continue;
        };
        // G = C·(P⁻)⁻¹ = ((P⁻)⁻¹·Cᵀ)ᵀ.
        let gain = cholesky_solve(&l, &prior.cross.transpose()).transpose();
        let corr = gain * delta;
        out[k + 1].1 = delta;
        let smoothed_rot = so3::exp(&Vector3::new(corr[0], corr[1], corr[2])) * r_post;
        let smoothed_bias = b_post + Vector3::new(corr[3], corr[4], corr[5]);
        let p_s = p_post + gain * (ps - prior.covariance) * gain.transpose();
        out[k].0 = corr;
        (rs, bs, ps) = (smoothed_rot, smoothed_bias, (p_s + p_s.transpose()) * nalgebra::convert::<f64, T>(0.5));
    }
    out
}

/// Each sample's forward estimate with the corrections of the updates around it, interpolated by time.
fn interpolate<T: Real>(
    samples: &[ImuSample<T>],
    forward: &[Option<(UnitQuaternion<T>, Vector3<T>)>],
    updates: &[Update<T>],
    corrections: &[(Vector6<T>, Vector6<T>)],
) -> Vec<Option<Smoothed<T>>> {
    let mut out = Vec::with_capacity(samples.len());
    let mut u = 0usize;
    for (j, f) in forward.iter().enumerate() {
        let Some((q, b)) = *f else {
            out.push(None);
            continue;
        };
        while u + 1 < updates.len() && updates[u + 1].index <= j {
            u += 1;
        }
        let correction = match (updates.get(u), updates.get(u + 1)) {
            (Some(a), _) if a.index >= j => corrections[u].0,
            (Some(a), Some(b)) if b.prior.is_some() => {
                let (t0, t1) = (samples[a.index].t_ns, samples[b.index].t_ns);
                let alpha: T = nalgebra::convert((samples[j].t_ns - t0) as f64 / (t1 - t0) as f64);
                corrections[u].0 * (T::one() - alpha) + corrections[u + 1].1 * alpha
            }
            (Some(_), _) => corrections[u].0,
            (None, _) => Vector6::zeros(),
        };
        let rot = so3::exp(&Vector3::new(correction[0], correction[1], correction[2])) * q;
        let bias = b + Vector3::new(correction[3], correction[4], correction[5]);
        out.push(Some(Smoothed { world_from_body: rot, gyro_bias_rps: bias }));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The samples, the frame of each and the world-frame accelerations.
    type Bump = (Vec<ImuSample<f64>>, Vec<UnitQuaternion<f64>>, Vec<Vector3<f64>>);

    /// A Gaussian bump on a constant, 40 s at 100 Hz, in a frame turning about z.
    fn bump_in_turning_frame() -> Bump {
        let (mut samples, mut frame, mut world) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..4000usize {
            let t = k as f64 * 0.01;
            let a_world = Vector3::new((-(t - 20.0).powi(2) / 2.0).exp(), 0.0, 9.81);
            let q = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.3 * t));
            samples.push(ImuSample {
                t_ns: k as i64 * 10_000_000,
                gyr_body_rps: Vector3::new(0.0, 0.0, 0.3),
                acc_body_mps2: q.inverse() * a_world,
            });
            frame.push(q);
            world.push(a_world);
        }
        (samples, frame, world)
    }

    #[test]
    fn the_zero_phase_lowpass_keeps_a_constant_and_does_not_delay_a_bump() {
        let (samples, frame, world) = bump_in_turning_frame();
        let out = zero_phase_lowpass(&samples, &frame, 1.0);
        let out_world: Vec<Vector3<f64>> = out.iter().zip(&frame).map(|(a, q)| q * a).collect();
        // The constant (z) passes unchanged, in the body frame rotated back exactly.
        for a in &out_world {
            assert!((a.z - 9.81).abs() < 1e-9 && a.y.abs() < 1e-12, "{a:?}");
        }
        // The bump (1 s wide, at 20 s) is flattened but its peak stays at 20 s: no lag (a causal pass of the same
        // filter delays it by about τ).
        let peak = (0..out_world.len()).max_by(|&i, &j| out_world[i].x.total_cmp(&out_world[j].x)).unwrap();
        assert_eq!(peak, 2000, "peak at sample {peak}");
        assert!(out_world[peak].x < 0.9 * world[2000].x && out_world[peak].x > 0.2);
        // Symmetric about the peak, to the rounding of the two runs' ends.
        for d in [50, 100, 200] {
            let (l, r) = (out_world[2000 - d].x, out_world[2000 + d].x);
            assert!((l - r).abs() < 1e-3 * out_world[peak].x, "at ±{d}: {l} and {r}");
        }
        let mut states = [Vector3::zeros(), world[0]];
        let causal: Vec<f64> = world.iter().map(|a| svf_step(&mut states, a, butterworth2(0.01, 1.0)).x).collect();
        let causal_peak = (0..causal.len()).max_by(|&i, &j| causal[i].total_cmp(&causal[j])).unwrap();
        assert!(causal_peak > 2050, "the causal filter's peak at {causal_peak}");
    }
}
