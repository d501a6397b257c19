//! Features kept in the state (the hybrid MSCKF–SLAM filter of Li and Mourikis 2012; OpenVINS's "SLAM features"):
//! a feature tracked for longer than the clone window becomes a landmark, a world position in the error state
//! (global XYZ, [`LANDMARK_DIM`] entries after the clones), updated by its pixel in every image that sees it and
//! marginalised when it is lost. Shelley 2014 marginalises every feature; a landmark constrains the drift for as
//! long as it is seen instead of for one window.
//!
//! **Delayed initialisation** (Li and Mourikis 2012, Sec. III-C; OpenVINS's `StateHelper::initialize`): the track's
//! stacked, linearised residual `r = H_x·x̃ + H_f·p̃_f + n` is split by the QR factorisation of `H_f`,
//! `[Q₁ Q₂]ᵀ r`: `Q₂ᵀr` is the MSCKF's null-space-projected measurement (Shelley 2014 Eqs. (6.76)–(6.78)), gated
//! with the χ² test and then used in the update like any track, and `Q₁ᵀr = H₁·x̃ + R₁·p̃_f + n₁` (`R₁` 3×3
//! upper-triangular, invertible) determines the landmark: `p̂_f = p_f + R₁⁻¹Q₁ᵀr`, `P_fx = −A·P`,
//! `P_ff = A·P·Aᵀ + σ²R₁⁻¹R₁⁻ᵀ` with `A = R₁⁻¹H₁`. The two parts have independent noise (`Q` is orthogonal), so the
//! track's information is used once.
//!
//! **Update**: the pixel of landmark `f` in the newest clone `c`, `z = π(R_bcᵀ(R_wcᵀ(p_f − p_wc) − p_bc))` with
//! the Jacobians of [`pixel_jacobians_landmark`] (clone, extrinsics, landmark: first-estimate geometry for the
//! clone and the landmark, so that `∂h/∂p_c = −∂h/∂p_f` and the global translation stays unobservable), gated with
//! the χ² 95% quantile of 2 degrees of freedom and stacked into the same compressed update as the tracks.
//!
//! **Two parametrisations** ([`LandmarkParametrization`], one per filter): global XYZ, `δp_f` (above), and
//! anchored inverse depth (Civera, Davison and Montiel 2008; OpenVINS's `ANCHORED_INVERSE_DEPTH`), `(α, β, ρ)`
//! in the camera of an anchor clone, `p_f = R_wA(R_bc·(α, β, 1)/ρ + p_bc) + p_wA` ([`anchored_jacobians`]). An
//! anchored landmark is initialised as the XYZ one and then re-expressed, `δλ = G_f·δp_f + G_A·δx_A + G_c·δx_c`
//! (anchor pose, extrinsics; [`inverse_depth_jacobians`]), by `P ← J·P·Jᵀ`; its anchor is the newest clone,
//! and when the anchor leaves the window the landmark moves to the newest clone by the same transform of the
//! composition (`λ' = g(f(λ, A), A')`), before the old anchor's block is marginalised. A pixel's Jacobian is the
//! chain `∂z/∂p_f·∂p_f/∂(λ, A, c)` beside the observing clone's blocks. Every Jacobian of the form is evaluated
//! at the landmark's first-estimate world point and the clones' first estimates, so that an anchored landmark,
//! which does not move with the world, leaves the pixel blind to yaw and translation as the XYZ one does (the
//! translation gauge then has no landmark block).

use nalgebra::{Dyn, Isometry3, Matrix2x3, Matrix3, SMatrix, Vector3};

use super::chi2::chi2_95;
use super::filter::{Msckf, MsckfError, TrackObservation};
use super::layout::LANDMARK_DIM;
#[cfg(doc)]
use super::measurement::pixel_jacobians_landmark;
use super::state::{Anchor, Landmark};
use super::update::normalized_innovation;
use crate::lie::so3;
use crate::linalg::cholesky_lower;
use crate::Real;

/// How a landmark is held in the error state (module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum LandmarkParametrization {
    /// The world position `p_f`, error `δp_f` (the default: measured better, BENCHMARKS.md "Issue 20").
    #[default]
    GlobalXyz,
    /// `(α, β, ρ)` in the camera of an anchor clone, error `(δα, δβ, δρ)`; re-anchored when the anchor clone
    /// leaves the window.
    AnchoredInverseDepth,
}

/// The world point of inverse-depth parameters `λ = (α, β, ρ)` in the camera of the IMU pose `anchor`:
/// `R_wA(R_bc·(α, β, 1)/ρ + p_bc) + p_wA`. `None` unless `ρ > 0` and the point is finite.
pub fn anchored_point<T: Real>(
    anchor: &Isometry3<T>,
    imu_from_cam: &Isometry3<T>,
    inv_depth: &Vector3<T>,
) -> Option<Vector3<T>> {
    let rho = inv_depth.z;
    if !(rho.is_finite() && rho > T::zero()) {
        return None;
    }
    let p_c = Vector3::new(inv_depth.x / rho, inv_depth.y / rho, T::one() / rho);
    let p = anchor * (imu_from_cam * nalgebra::Point3::from(p_c));
    p.coords.iter().all(|v| v.is_finite()).then_some(p.coords)
}

/// Jacobians of a world point with respect to the anchored form's error states (each 3×3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnchoredJacobians<T: Real> {
    /// `∂p_f/∂λ = R_wA·R_bc·∂((α, β, 1)/ρ)/∂(α, β, ρ)`.
    pub d_inv_depth: Matrix3<T>,
    /// `∂p_f/∂δθ_A = −[p_f − p_wA]×` (world-frame rotation error of the anchor clone); `∂p_f/∂p_wA = I`.
    pub d_theta: Matrix3<T>,
    /// `∂p_f/∂δφ = −R_wA·[R_bc·p_c]×` (extrinsic rotation error, IMU frame).
    pub d_rot_extrinsic: Matrix3<T>,
    /// `∂p_f/∂p_bc = R_wA`.
    pub d_pos_extrinsic: Matrix3<T>,
}

/// [`AnchoredJacobians`] of [`anchored_point`], linearised at the anchor pose `anchor` and the world point
/// `point` (the parameters `λ` and `R_bc·p_c` are those of `point` in `anchor`'s camera, so that `p_f` and `λ`
/// agree). `None` when `point` is not in front of that camera.
pub fn anchored_jacobians<T: Real>(
    anchor: &Isometry3<T>,
    imu_from_cam: &Isometry3<T>,
    point: &Vector3<T>,
) -> Option<AnchoredJacobians<T>> {
    let (p_c, u) = camera_point(anchor, imu_from_cam, point)?;
    let r_wa = anchor.rotation.to_rotation_matrix().into_inner();
    let r_bc = imu_from_cam.rotation.to_rotation_matrix().into_inner();
    // ∂((α, β, 1)/ρ)/∂(α, β, ρ) in the point's camera coordinates (1/ρ = z, α/ρ² = x·z, β/ρ² = y·z).
    let (x, y, z) = (p_c.x, p_c.y, p_c.z);
    let m = Matrix3::new(z, T::zero(), -x * z, T::zero(), z, -y * z, T::zero(), T::zero(), -z * z);
    Some(AnchoredJacobians {
        d_inv_depth: r_wa * r_bc * m,
        d_theta: -so3::hat(&(point - anchor.translation.vector)),
        d_rot_extrinsic: -(r_wa * so3::hat(&u)),
        d_pos_extrinsic: r_wa,
    })
}

/// `p_c = R_bcᵀ(R_wAᵀ(p_f − p_wA) − p_bc)`, the world point in the camera of IMU pose `anchor`, and `u = R_bc·p_c`;
/// `None` unless it is in front of that camera (depth above 1 mm).
fn camera_point<T: Real>(
    anchor: &Isometry3<T>,
    imu_from_cam: &Isometry3<T>,
    point: &Vector3<T>,
) -> Option<(Vector3<T>, Vector3<T>)> {
    let x_b = anchor.rotation.inverse_transform_vector(&(point - anchor.translation.vector));
    let u = x_b - imu_from_cam.translation.vector;
    let p_c = imu_from_cam.rotation.inverse_transform_vector(&u);
    (p_c.z.is_finite() && p_c.z > crate::c::<T>(1e-3)).then_some((p_c, u))
}

/// The inverse-depth parameters `λ = (x/z, y/z, 1/z)` of a world point in the camera of IMU pose `anchor` (the
/// mean of [`inverse_depth_jacobians`] without its Jacobians); `None` as there.
pub fn inverse_depth<T: Real>(
    anchor: &Isometry3<T>,
    imu_from_cam: &Isometry3<T>,
    point: &Vector3<T>,
) -> Option<Vector3<T>> {
    let (p_c, _) = camera_point(anchor, imu_from_cam, point)?;
    let inv = T::one() / p_c.z;
    let lam = Vector3::new(p_c.x * inv, p_c.y * inv, inv);
    lam.iter().all(|v| v.is_finite()).then_some(lam)
}

/// The inverse-depth parameters of a world point in an anchor camera and their Jacobians (each 3×3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InverseDepthJacobians<T: Real> {
    /// `λ = (x/z, y/z, 1/z)` of `p_c = R_bcᵀ(R_wAᵀ(p_f − p_wA) − p_bc)`.
    pub inv_depth: Vector3<T>,
    /// `∂λ/∂p_f` (`∂λ/∂p_wA` is its negative).
    pub d_point: Matrix3<T>,
    /// `∂λ/∂δθ_A`.
    pub d_theta: Matrix3<T>,
    /// `∂λ/∂δφ`.
    pub d_rot_extrinsic: Matrix3<T>,
    /// `∂λ/∂p_bc`.
    pub d_pos_extrinsic: Matrix3<T>,
}

/// [`InverseDepthJacobians`] of world point `point` in the camera of IMU pose `anchor`; `None` unless the point
/// is in front of it (depth above 1 mm) and everything is finite.
pub fn inverse_depth_jacobians<T: Real>(
    anchor: &Isometry3<T>,
    imu_from_cam: &Isometry3<T>,
    point: &Vector3<T>,
) -> Option<InverseDepthJacobians<T>> {
    let (p_c, u) = camera_point(anchor, imu_from_cam, point)?;
    let r_wa = anchor.rotation.to_rotation_matrix().into_inner();
    let r_bc = imu_from_cam.rotation.to_rotation_matrix().into_inner();
    let inv = T::one() / p_c.z;
    let lam = Vector3::new(p_c.x * inv, p_c.y * inv, inv);
    let inv2 = inv * inv;
    let m = Matrix3::new(inv, T::zero(), -p_c.x * inv2, T::zero(), inv, -p_c.y * inv2, T::zero(), T::zero(), -inv2);
    let r_ca = r_bc.transpose() * r_wa.transpose();
    let d_point = m * r_ca;
    let out = InverseDepthJacobians {
        inv_depth: lam,
        d_point,
        d_theta: d_point * so3::hat(&(point - anchor.translation.vector)),
        d_rot_extrinsic: m * r_bc.transpose() * so3::hat(&u),
        d_pos_extrinsic: -(m * r_bc.transpose()),
    };
    let finite = |m: &Matrix3<T>| m.iter().all(|v| v.is_finite());
    (lam.iter().all(|v| v.is_finite()) && finite(&out.d_point) && finite(&out.d_theta) && finite(&out.d_rot_extrinsic))
        .then_some(out)
}

/// Inserts `size` zero rows and columns at `at` into the leading `dim × dim` block of `p` (those from `at` on move
/// by `size`; `dim + size ≤ D`).
pub(super) fn insert_block<T: Real, const D: usize>(p: &mut SMatrix<T, D, D>, dim: usize, at: usize, size: usize) {
    if at < dim {
        let to = |i: usize| if i >= at { i + size } else { i };
        // Backwards in both indices: a destination is never a source still to be read. (Entries with both
        // indices before `at` stay.)
        for j in (0..dim).rev() {
            let rows = if j >= at { 0 } else { at };
            for i in (rows..dim).rev() {
                p[(to(i), to(j))] = p[(i, j)];
            }
        }
    }
    for k in at..at + size {
        for i in 0..dim + size {
            p[(k, i)] = T::zero();
            p[(i, k)] = T::zero();
        }
    }
}

/// Removes the `size` rows and columns at `at` from the leading `dim × dim` block of `p` (those after them move
/// up by `size`, the freed last ones are zeroed): the marginalisation of a Gaussian's block.
pub(super) fn remove_block<T: Real, const D: usize>(p: &mut SMatrix<T, D, D>, dim: usize, at: usize, size: usize) {
    let from = |i: usize| if i >= at { i + size } else { i };
    for j in 0..dim - size {
        let rows = if j >= at { 0 } else { at };
        for i in rows..dim - size {
            p[(i, j)] = p[(from(i), from(j))];
        }
    }
    for k in dim - size..dim {
        for i in 0..dim {
            p[(k, i)] = T::zero();
            p[(i, k)] = T::zero();
        }
    }
}

impl<T: Real, const N: usize, const D: usize, const L: usize> Msckf<T, N, D, L> {
    /// The landmarks in the state, in the order of their blocks.
    pub fn landmarks(&self) -> impl Iterator<Item = &Landmark<T>> {
        self.state.mean.landmarks.iter().take(self.state.n_landmarks).flatten()
    }

    /// The number of landmarks.
    pub fn landmark_count(&self) -> usize {
        self.state.n_landmarks
    }

    /// The index of the landmark of feature `feature_id`.
    pub fn landmark_index(&self, feature_id: u64) -> Option<usize> {
        self.landmarks().position(|l| l.feature_id == feature_id)
    }

    /// Makes feature `feature_id` a landmark from its track (module documentation: the `Q₁ᵀr` part, after the χ²
    /// gate of the `Q₂ᵀr` part when it is enabled). The track's `Q₂ᵀr` part is not used here: give the same track
    /// to the next update ([`Msckf::add_track`]). Returns whether the landmark was added: not when the state
    /// holds `L` landmarks or this feature already, the track cannot be triangulated or fails the gate, or its
    /// covariance would not be positive definite. Call it outside an update (one in progress is dropped).
    pub fn initialize_landmark(&mut self, feature_id: u64, track: &[TrackObservation<T>]) -> Result<bool, MsckfError> {
        if self.state.n_landmarks == L || self.landmark_index(feature_id).is_some() {
            return Ok(false);
        }
        self.abandon_update();
        let Some((rows, p_f)) = self.project_track(track)? else {
            return Ok(false);
        };
        if self.config.chi2_gate && !self.projected_track_passes_gate(rows) {
            return Ok(false);
        }
        let dim = self.dim();
        let sigma2 = self.config.pixel_noise_px * self.config.pixel_noise_px;
        let buf = self.ws.rows.as_slice();
        // H_f's factor R₁ (column-major, rows × 3) and H₁ = rows 0..3 of the projected H_x (rows × dim after it).
        let r1 = Matrix3::from_fn(|i, j| if i <= j { buf[j * rows + i] } else { T::zero() });
        let Some(r1_inv) = r1.try_inverse().filter(|m| m.iter().all(|v| v.is_finite())) else {
            return Ok(false);
        };
        let h1 = |i: usize, j: usize| buf[rows * 3 + j * rows + i];
        // A = R₁⁻¹H₁ (3 × dim, in work_a's first rows), a = R₁⁻¹Q₁ᵀr.
        for j in 0..dim {
            for i in 0..3 {
                self.ws.work_a[(i, j)] = (0..3).fold(T::zero(), |acc, k| acc + r1_inv[(i, k)] * h1(k, j));
            }
        }
        let r_top = Vector3::new(self.ws.res[0], self.ws.res[1], self.ws.res[2]);
        let correction = r1_inv * r_top;
        // X = A·P (3 × dim, in work_b's first rows), P_ff = X·Aᵀ + σ²R₁⁻¹R₁⁻ᵀ.
        {
            let a = self.ws.work_a.view((0, 0), (3, dim));
            let p = self.state.cov.view((0, 0), (dim, dim));
            let mut x = self.ws.work_b.view_mut((0, 0), (3, dim));
            x.gemm(T::one(), &a, &p, T::zero());
        }
        let mut p_ff = r1_inv * r1_inv.transpose() * sigma2;
        for i in 0..3 {
            for k in 0..3 {
                p_ff[(i, k)] +=
                    (0..dim).fold(T::zero(), |acc, j| acc + self.ws.work_b[(i, j)] * self.ws.work_a[(k, j)]);
            }
        }
        let p_ff = (p_ff + p_ff.transpose()) * crate::c::<T>(0.5);
        let pos = p_f + correction;
        let finite =
            pos.iter().all(|v| v.is_finite()) && (0..3).all(|i| (0..dim).all(|j| self.ws.work_b[(i, j)].is_finite()));
        if !finite || cholesky_lower(&p_ff).is_none() {
            return Ok(false);
        }
        // The anchored form: the newest clone anchors it; the transform's Jacobians at the first estimates.
        let anchored = match self.config.landmark_parametrization {
            LandmarkParametrization::GlobalXyz => None,
            LandmarkParametrization::AnchoredInverseDepth => {
                let Some(k) = self.state.n_clones.checked_sub(1) else {
                    return Ok(false);
                };
                let Some(anchor) = self.state.mean.clones[k] else {
                    return Ok(false);
                };
                let ext = &self.state.mean.imu_from_cam;
                let lin =
                    if self.config.first_estimate_jacobians { &anchor.first_estimate } else { &anchor.world_from_body };
                let lin_point = if self.config.first_estimate_jacobians { &p_f } else { &pos };
                let (Some(g), Some(mean)) =
                    (inverse_depth_jacobians(lin, ext, lin_point), inverse_depth(&anchor.world_from_body, ext, &pos))
                else {
                    return Ok(false);
                };
                Some((k, anchor.id, g, mean))
            }
        };
        let cov = &mut self.state.cov;
        for i in 0..3 {
            for j in 0..dim {
                let v = -self.ws.work_b[(i, j)];
                cov[(dim + i, j)] = v;
                cov[(j, dim + i)] = v;
            }
            for k in 0..3 {
                cov[(dim + i, dim + k)] = p_ff[(i, k)];
            }
        }
        let mut anchor = None;
        if let Some((k, clone_id, g, inv_depth)) = anchored {
            // δλ = G_f·δp_f + G_θ·δθ_A − G_f·δp_A + G_φ·δφ + G_p·δp_bc.
            let blocks =
                self.anchor_blocks(dim, k, &g.d_point, &g.d_theta, &-g.d_point, &g.d_rot_extrinsic, &g.d_pos_extrinsic);
            if !self.transform_landmark_rows(dim, dim + 3, &blocks) {
                remove_block(&mut self.state.cov, dim + 3, dim, LANDMARK_DIM);
                return Ok(false);
            }
            anchor = Some(Anchor { clone_id, inv_depth });
        }
        let j = self.state.n_landmarks;
        self.state.mean.landmarks[j] =
            Some(Landmark { feature_id, pos_world_m: pos, first_estimate_m: p_f, refusals: 0, anchor });
        self.state.n_landmarks += 1;
        Ok(true)
    }

    /// The blocks of an anchored form's transform rows (module documentation): `(column, G)` for the landmark's
    /// own block at `at`, the anchor clone `k`'s orientation and position, and the extrinsics when estimated.
    #[allow(clippy::too_many_arguments)]
    fn anchor_blocks(
        &self,
        at: usize,
        k: usize,
        d_landmark: &Matrix3<T>,
        d_theta: &Matrix3<T>,
        d_pos: &Matrix3<T>,
        d_rot_extrinsic: &Matrix3<T>,
        d_pos_extrinsic: &Matrix3<T>,
    ) -> [Option<(usize, Matrix3<T>)>; 7] {
        let mut out = [None; 7];
        out[0] = Some((at, *d_landmark));
        out[1] = Some((self.layout.clone_theta(k).start, *d_theta));
        out[2] = Some((self.layout.clone_pos(k).start, *d_pos));
        out[3] = self.layout.extrinsic_rotation.as_ref().map(|r| (r.start, *d_rot_extrinsic));
        out[4] = self.layout.extrinsic_translation.as_ref().map(|r| (r.start, *d_pos_extrinsic));
        out
    }

    /// Replaces the landmark rows and columns at `at` (of the leading `dim × dim` block) by those of
    /// `δλ' = Σ G_b·δx_b` (`blocks`: `(column, G_b)`, the landmark's own block among them): `P ← J·P·Jᵀ` with `J`
    /// the identity but for those rows. Returns false, changing nothing, when the new block is not numerically
    /// positive definite or not finite.
    pub(super) fn transform_landmark_rows(
        &mut self,
        at: usize,
        dim: usize,
        blocks: &[Option<(usize, Matrix3<T>)>],
    ) -> bool {
        let cov = &self.state.cov;
        let x = &mut self.ws.work_b;
        for j in 0..dim {
            for i in 0..3 {
                x[(i, j)] = T::zero();
            }
        }
        for &(b, g) in blocks.iter().flatten() {
            for j in 0..dim {
                for i in 0..3 {
                    x[(i, j)] += g[(i, 0)] * cov[(b, j)] + g[(i, 1)] * cov[(b + 1, j)] + g[(i, 2)] * cov[(b + 2, j)];
                }
            }
        }
        let mut block = Matrix3::zeros();
        for (b, g) in blocks.iter().flatten() {
            block += x.fixed_view::<3, 3>(0, *b) * g.transpose();
        }
        let block = (block + block.transpose()) * crate::c::<T>(0.5);
        let finite = block.iter().all(|v| v.is_finite()) && (0..3).all(|i| (0..dim).all(|j| x[(i, j)].is_finite()));
        if !finite || cholesky_lower(&block).is_none() {
            return false;
        }
        let cov = &mut self.state.cov;
        for i in 0..3 {
            for j in 0..dim {
                cov[(at + i, j)] = x[(i, j)];
                cov[(j, at + i)] = x[(i, j)];
            }
        }
        cov.fixed_view_mut::<3, 3>(at, at).copy_from(&block);
        true
    }

    /// Moves the anchored landmarks of the oldest clone to the newest one (module documentation), before the
    /// oldest clone is marginalised; a landmark that cannot be moved (one clone left, or the transform fails)
    /// is marginalised.
    pub(super) fn reanchor_from_oldest(&mut self) -> super::filter::AnchorChanges {
        let n = self.state.n_clones;
        let (Some(old), Some(new)) =
            (self.state.mean.clones[0], n.checked_sub(1).and_then(|k| self.state.mean.clones[k]))
        else {
            return Default::default();
        };
        let (mut moved, mut dropped) = (0, 0);
        let mut j = 0;
        while j < self.state.n_landmarks {
            let Some(lm) = self.state.mean.landmarks[j] else { break };
            if lm.anchor.is_none_or(|a| a.clone_id != old.id) {
                j += 1;
                continue;
            }
            if n < 2 || !self.move_anchor(j, &old, &new, n - 1) {
                self.marginalize_landmark(lm.feature_id);
                dropped += 1;
                continue;
            }
            moved += 1;
            j += 1;
        }
        super::filter::AnchorChanges { moved, dropped }
    }

    /// Re-expresses landmark `j` (anchored at clone 0, `old`) in the camera of clone `k` (`new`).
    fn move_anchor(
        &mut self,
        j: usize,
        old: &super::state::ClonedPose<T>,
        new: &super::state::ClonedPose<T>,
        k: usize,
    ) -> bool {
        let Some(lm) = self.state.mean.landmarks[j] else { return false };
        let ext = self.state.mean.imu_from_cam;
        let fej = self.config.first_estimate_jacobians;
        let (old_lin, new_lin, point) = if fej {
            (&old.first_estimate, &new.first_estimate, &lm.first_estimate_m)
        } else {
            (&old.world_from_body, &new.world_from_body, &lm.pos_world_m)
        };
        let (Some(f), Some(g), Some(mean)) = (
            anchored_jacobians(old_lin, &ext, point),
            inverse_depth_jacobians(new_lin, &ext, point),
            inverse_depth(&new.world_from_body, &ext, &lm.pos_world_m),
        ) else {
            return false;
        };
        let at = self.layout.landmark_range(self.state.n_clones, j).start;
        let dim = self.dim();
        // λ' = g(f(λ, A, c), A', c): through p_f to the old anchor's blocks, directly to the new anchor's.
        let mut blocks = self.anchor_blocks(
            at,
            k,
            &(g.d_point * f.d_inv_depth),
            &g.d_theta,
            &-g.d_point,
            &(g.d_point * f.d_rot_extrinsic + g.d_rot_extrinsic),
            &(g.d_point * f.d_pos_extrinsic + g.d_pos_extrinsic),
        );
        blocks[5] = Some((self.layout.clone_theta(0).start, g.d_point * f.d_theta));
        blocks[6] = Some((self.layout.clone_pos(0).start, g.d_point));
        if !self.transform_landmark_rows(at, dim, &blocks) {
            return false;
        }
        if let Some(l) = self.state.mean.landmarks[j].as_mut() {
            l.anchor = Some(Anchor { clone_id: new.id, inv_depth: mean });
        }
        true
    }

    /// Counts an image whose pixel of landmark `feature_id` the gate refused (`refused`) or used (the count
    /// returns to 0); returns the refusals in a row (0 when the feature is not a landmark). Call it outside an
    /// update (an iterated update restores the mean, the count with it).
    pub fn count_refusal(&mut self, feature_id: u64, refused: bool) -> u32 {
        let Some(l) = self.landmark_index(feature_id).and_then(|j| self.state.mean.landmarks[j].as_mut()) else {
            return 0;
        };
        l.refusals = if refused { l.refusals.saturating_add(1) } else { 0 };
        l.refusals
    }

    /// Removes the landmark of feature `feature_id` from the state and the covariance (it is lost, or refused);
    /// returns whether there was one. An update in progress is dropped.
    pub fn marginalize_landmark(&mut self, feature_id: u64) -> bool {
        let Some(j) = self.landmark_index(feature_id) else {
            return false;
        };
        self.abandon_update();
        let at = self.layout.landmark_range(self.state.n_clones, j).start;
        let dim = self.dim();
        remove_block(&mut self.state.cov, dim, at, LANDMARK_DIM);
        let n = self.state.n_landmarks;
        let landmarks = &mut self.state.mean.landmarks;
        landmarks.copy_within(j + 1..n, j);
        landmarks[n - 1] = None;
        self.state.n_landmarks -= 1;
        true
    }

    /// Adds the pixel of landmark `feature_id` in clone `observation.clone_id` to the compressed system of the
    /// current update (module documentation), after the χ² gate on the first pass. Returns whether it was used:
    /// not when the feature is not a landmark, the landmark is behind the camera, or the gate refuses it (the
    /// caller may then marginalise the landmark). An observation of a clone not in the window is an error.
    pub fn add_landmark_observation(
        &mut self,
        feature_id: u64,
        observation: &TrackObservation<T>,
    ) -> Result<bool, MsckfError> {
        let Some(j) = self.landmark_index(feature_id) else {
            return Ok(false);
        };
        let unknown = MsckfError::UnknownClone { id: observation.clone_id };
        let i = self.clone_index(observation.clone_id).ok_or(unknown)?;
        let clone = self.state.mean.clones[i].ok_or(unknown)?;
        let Some(lm) = self.state.mean.landmarks[j] else {
            return Ok(false);
        };
        let feature = if self.config.first_estimate_jacobians { &lm.first_estimate_m } else { &lm.pos_world_m };
        let imu_from_cam = &self.state.mean.imu_from_cam;
        let Some((jac, rolling)) = self.pixel_jacobians(&clone, &lm.pos_world_m, feature, observation.uv_px.y) else {
            return Ok(false);
        };
        // The anchored form: `∂z/∂p_f` through `p_f(λ, A, c)`, at the anchor's and the landmark's first estimates.
        let chain = match lm.anchor {
            None => None,
            // (An update that took the inverse depth through zero leaves a point the form cannot hold: its
            // pixels are refused, and the estimator's policy marginalises it.)
            Some(a) if !(a.inv_depth.z.is_finite() && a.inv_depth.z > T::zero()) => return Ok(false),
            Some(a) => {
                let Some(k) = self.clone_index(a.clone_id) else {
                    return Ok(false);
                };
                let Some(anchor) = self.state.mean.clones[k] else {
                    return Ok(false);
                };
                let lin =
                    if self.config.first_estimate_jacobians { &anchor.first_estimate } else { &anchor.world_from_body };
                let Some(f) = anchored_jacobians(lin, imu_from_cam, feature) else {
                    return Ok(false);
                };
                Some((k, f))
            }
        };
        let dim = self.dim();
        let at_landmark = self.layout.landmark_range(self.state.n_clones, j).start;
        // H (2 × dim, column-major in `rows`); blocks add up (an anchored landmark seen from its anchor).
        let h = &mut self.ws.rows.as_mut_slice()[..2 * dim];
        h.fill(T::zero());
        let mut put = |at: usize, block: &Matrix2x3<T>| {
            for a in 0..2 {
                for b in 0..3 {
                    h[(at + b) * 2 + a] += block[(a, b)];
                }
            }
        };
        put(self.layout.clone_theta(i).start, &jac.d_theta);
        put(self.layout.clone_pos(i).start, &jac.d_pos);
        let (mut d_rot_ext, mut d_pos_ext) = (jac.d_rot_extrinsic, jac.d_pos_extrinsic);
        match chain {
            None => put(at_landmark, &jac.d_feature),
            Some((k, f)) => {
                put(at_landmark, &(jac.d_feature * f.d_inv_depth));
                put(self.layout.clone_theta(k).start, &(jac.d_feature * f.d_theta));
                put(self.layout.clone_pos(k).start, &jac.d_feature);
                d_rot_ext += jac.d_feature * f.d_rot_extrinsic;
                d_pos_ext += jac.d_feature * f.d_pos_extrinsic;
            }
        }
        if let Some(r) = &self.layout.extrinsic_rotation {
            put(r.start, &d_rot_ext);
        }
        if let Some(r) = &self.layout.extrinsic_translation {
            put(r.start, &d_pos_ext);
        }
        if let (Some(rs), Some(r)) = (&rolling, self.layout.clone_vel(i)) {
            put(r.start, &rs.d_vel);
        }
        for a in 0..2 {
            for (col, v) in self.layout.camera_columns(core::array::from_fn(|k| jac.d_intrinsics[(a, k)])) {
                h[col * 2 + a] = v;
            }
            if let (Some(rs), Some(tr)) = (&rolling, self.layout.readout_time) {
                h[tr * 2 + a] = rs.d_readout[a];
            }
        }
        let e = observation.uv_px - jac.uv_px;
        let mut r = [e.x, e.y];
        if !r.iter().all(|v| v.is_finite()) {
            return Ok(false);
        }
        if self.config.chi2_gate && self.ws.iteration == 0 {
            let sigma2 = self.config.pixel_noise_px * self.config.pixel_noise_px;
            let ws = &mut self.ws;
            let h = nalgebra::MatrixView::<T, Dyn, Dyn>::from_slice_generic(
                &ws.rows.as_slice()[..2 * dim],
                Dyn(2),
                Dyn(dim),
            );
            let gamma = normalized_innovation(
                &self.state.cov,
                &h.rows(0, 2),
                &r,
                sigma2,
                (&mut ws.work_a, &mut ws.work_b, &mut ws.work_c),
            );
            if gamma.is_none_or(|g| g > chi2_95::<T>(2)) {
                return Ok(false);
            }
        }
        for a in 0..2 {
            for k in 0..dim {
                self.ws.work_c[(k, a)] = self.ws.rows.as_slice()[k * 2 + a];
            }
        }
        self.add_block_about_prior(&mut r);
        Ok(true)
    }
}
