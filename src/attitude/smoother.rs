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

use std::vec::Vec;

use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};

use super::filter::{AttitudeError, AttitudeFilter, Prior};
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

impl<T: Real> AttitudeFilter<T> {
    /// Runs the filter over `samples` (with `mag_body`, one per sample, when given) from its current state, then
    /// smooths backwards: one smoothed estimate per sample (`None` for the samples before the filter was
    /// initialised, which it did not accept as a first measurement). The filter is left in the forward pass's final state
    /// (the smoothed estimate at the last sample equals it). An error stops the forward pass: it returns the
    /// sample's index with the error, and the filter keeps the state of the sample before.
    pub fn smooth(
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
