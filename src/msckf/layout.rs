//! The error-state layout of the MSCKF, named once: the IMU blocks, the optional calibration blocks, the clones and
//! the landmarks (the order of the crate conventions, `[δθ, δp, δv, δb_g, δb_a, calibration…, clones…,
//! landmarks…]`). Every offset in the filter comes from here; none is typed by hand.
//!
//! The landmarks (features kept in the state, module [`landmark`](super::landmark)) come last: a new clone is
//! inserted before them (a block move of `3·l` rows and columns per image), while a new landmark is appended, so
//! that it can join an update's compressed system without moving its columns.

use core::ops::Range;

/// Orientation error `δθ` (world frame, rad).
pub const THETA: Range<usize> = 0..3;
/// Position error `δp` (world frame, m).
pub const POS: Range<usize> = 3..6;
/// Velocity error `δv` (world frame, m/s).
pub const VEL: Range<usize> = 6..9;
/// Gyro-bias error `δb_g` (rad/s).
pub const GYRO_BIAS: Range<usize> = 9..12;
/// Accelerometer-bias error `δb_a` (m/s²).
pub const ACCEL_BIAS: Range<usize> = 12..15;
/// The IMU error state, `[δθ, δp, δv, δb_g, δb_a]`.
pub const IMU: Range<usize> = 0..IMU_DIM;
/// Entries of the IMU error state.
pub const IMU_DIM: usize = 15;
/// Entries of one clone, `(δθ_i, δp_i)`.
pub const CLONE_DIM: usize = 6;
/// Entries of one clone with its velocity, `(δθ_i, δp_i, δv_i)`: Shelley 2014's pose `π_{B_i}` (Sec. 6.2.3), for
/// the rolling shutter (Eqs. (6.55)–(6.67)).
pub const CLONE_WITH_VELOCITY_DIM: usize = 9;
/// Entries of one landmark, its world position `δp_f`.
pub const LANDMARK_DIM: usize = 3;
/// Entries of the calibration blocks that every capacity `D` has room for: extrinsic rotation (3), translation
/// (3), time offset (1).
pub const CALIBRATION_DIM: usize = 7;
/// Entries of the pinhole block `[fx, fy, cx, cy]` (px).
pub const INTRINSICS_DIM: usize = 4;
/// Entries of the distortion block `[k1, k2, p1, p2]`.
pub const DISTORTION_DIM: usize = 4;
/// Entries of the IMU shape block `[T⃗_g, T⃗_s, T⃗_a]` (module [`imu_shape`](super::imu_shape)).
pub const IMU_SHAPE_DIM: usize = super::imu_shape::IMU_SHAPE_DIM;

/// The error-state dimension that `N` clones and `L` landmarks need with the extrinsic and time-offset blocks:
/// `22 + 6N + 3L`. A filter's capacity `D` must be at least this (checked at compile time); the camera blocks
/// need [`INTRINSICS_DIM`] and [`DISTORTION_DIM`] more and the IMU shape [`IMU_SHAPE_DIM`], checked when a filter
/// is made ([`Layout::dim_with`]).
pub const fn max_dim(clones: usize, landmarks: usize) -> usize {
    IMU_DIM + CALIBRATION_DIM + CLONE_DIM * clones + LANDMARK_DIM * landmarks
}

/// Compile-time check of a filter's capacity: evaluating `Capacity::<N, D, L>::OK` fails the build when
/// `D < 22 + 6N + 3L`.
pub struct Capacity<const N: usize, const D: usize, const L: usize = 0>;

impl<const N: usize, const D: usize, const L: usize> Capacity<N, D, L> {
    /// Evaluated in the constructors.
    pub const OK: () = assert!(D >= max_dim(N, L), "MSCKF capacity: D must be at least 22 + 6N + 3L");
}

/// Which calibration blocks the error state holds (Shelley 2014 Sec. 6.2.3: the camera–IMU pose, the time
/// offset, the camera's intrinsics and its distortion, the IMU's shape matrices). A block left out is fixed at
/// its given value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Blocks {
    /// The camera–IMU rotation (3).
    pub extrinsic_rotation: bool,
    /// The camera–IMU translation (3).
    pub extrinsic_translation: bool,
    /// The camera–IMU time offset (1).
    pub time_offset: bool,
    /// The focal lengths and principal point `[fx, fy, cx, cy]` (4).
    pub intrinsics: bool,
    /// The radial and tangential distortion `[k1, k2, p1, p2]` (4).
    pub distortion: bool,
    /// The IMU's shape matrices `T_g`, `T_s`, `T_a` (27).
    pub imu_shape: bool,
    /// The rolling shutter's readout time `t_r` (1). (Serialized blocks without it read as false.)
    #[cfg_attr(feature = "serde", serde(default))]
    pub readout_time: bool,
    /// Each clone's velocity (3 more per clone), which the rolling-shutter measurement needs (Eq. (6.67)).
    /// (Serialized blocks without it read as false.)
    #[cfg_attr(feature = "serde", serde(default))]
    pub clone_velocity: bool,
}

/// Where each block of the error state lies, for the enabled calibration blocks. A disabled block has no entries,
/// so enabling one is a configuration change.
#[derive(Debug, Clone, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Layout {
    /// Extrinsic rotation `δφ` (3), when estimated.
    pub extrinsic_rotation: Option<Range<usize>>,
    /// Extrinsic translation `δp_bc` (3), when estimated.
    pub extrinsic_translation: Option<Range<usize>>,
    /// Time offset `δt_d` (1), when estimated.
    pub time_offset: Option<usize>,
    /// Pinhole parameters `[δfx, δfy, δcx, δcy]` (4), when estimated. (Serialized layouts without it have none.)
    #[cfg_attr(feature = "serde", serde(default))]
    pub intrinsics: Option<Range<usize>>,
    /// Distortion `[δk1, δk2, δp1, δp2]` (4), when estimated. (Serialized layouts without it have none.)
    #[cfg_attr(feature = "serde", serde(default))]
    pub distortion: Option<Range<usize>>,
    /// IMU shape `[δT⃗_g, δT⃗_s, δT⃗_a]` (27), when estimated. (Serialized layouts without it have none.)
    #[cfg_attr(feature = "serde", serde(default))]
    pub imu_shape: Option<Range<usize>>,
    /// Readout time `δt_r` (1), when estimated. (Serialized layouts without it have none.)
    #[cfg_attr(feature = "serde", serde(default))]
    pub readout_time: Option<usize>,
    /// First entry of the clones.
    pub clones_start: usize,
    /// Entries of one clone: [`CLONE_DIM`], or [`CLONE_WITH_VELOCITY_DIM`] with the clones' velocities.
    /// (Serialized layouts without it have [`CLONE_DIM`].)
    #[cfg_attr(feature = "serde", serde(default = "clone_dim_without_velocity"))]
    pub clone_dim: usize,
}

#[cfg(feature = "serde")]
fn clone_dim_without_velocity() -> usize {
    CLONE_DIM
}

/// The next `n` entries from `*next` when `on`.
const fn block(on: bool, next: &mut usize, n: usize) -> Option<Range<usize>> {
    if on {
        *next += n;
        Some(*next - n..*next)
    } else {
        None
    }
}

impl Layout {
    /// The layout for the enabled blocks, in the order extrinsic rotation, extrinsic translation, time offset,
    /// readout time, intrinsics, distortion, IMU shape (the IMU shape last: the compression order relies on it).
    pub const fn new(blocks: Blocks) -> Self {
        let mut next = IMU_DIM;
        let extrinsic_rotation = block(blocks.extrinsic_rotation, &mut next, 3);
        let extrinsic_translation = block(blocks.extrinsic_translation, &mut next, 3);
        let time_offset = match block(blocks.time_offset, &mut next, 1) {
            Some(r) => Some(r.start),
            None => None,
        };
        let readout_time = match block(blocks.readout_time, &mut next, 1) {
            Some(r) => Some(r.start),
            None => None,
        };
        let intrinsics = block(blocks.intrinsics, &mut next, INTRINSICS_DIM);
        let distortion = block(blocks.distortion, &mut next, DISTORTION_DIM);
        let imu_shape = block(blocks.imu_shape, &mut next, IMU_SHAPE_DIM);
        Layout {
            extrinsic_rotation,
            extrinsic_translation,
            time_offset,
            intrinsics,
            distortion,
            imu_shape,
            readout_time,
            clones_start: next,
            clone_dim: if blocks.clone_velocity { CLONE_WITH_VELOCITY_DIM } else { CLONE_DIM },
        }
    }

    /// Whether the camera model (intrinsics or distortion) is estimated.
    pub const fn estimates_camera(&self) -> bool {
        self.intrinsics.is_some() || self.distortion.is_some()
    }

    /// The columns of the estimated camera blocks and the entries of `d_params` (a pixel coordinate's
    /// derivatives with respect to `[fx, fy, cx, cy, k1, k2, p1, p2]`) that go there.
    pub fn camera_columns<T: Copy>(&self, d_params: [T; 8]) -> impl Iterator<Item = (usize, T)> {
        [(self.intrinsics.clone(), 0), (self.distortion.clone(), INTRINSICS_DIM)]
            .into_iter()
            .filter_map(|(r, offset)| r.map(|r| (r, offset)))
            .flat_map(move |(r, offset)| r.enumerate().map(move |(k, col)| (col, d_params[offset + k])))
    }

    /// The entries of clone `i` (0 = oldest).
    pub const fn clone_range(&self, i: usize) -> Range<usize> {
        let at = self.clones_start + self.clone_dim * i;
        at..at + self.clone_dim
    }

    /// The orientation entries of clone `i`.
    pub const fn clone_theta(&self, i: usize) -> Range<usize> {
        let at = self.clones_start + self.clone_dim * i;
        at..at + 3
    }

    /// The position entries of clone `i`.
    pub const fn clone_pos(&self, i: usize) -> Range<usize> {
        let at = self.clones_start + self.clone_dim * i + 3;
        at..at + 3
    }

    /// The velocity entries of clone `i`, when the clones hold their velocities.
    pub const fn clone_vel(&self, i: usize) -> Option<Range<usize>> {
        if self.clone_dim == CLONE_WITH_VELOCITY_DIM {
            let at = self.clones_start + self.clone_dim * i + 6;
            Some(at..at + 3)
        } else {
            None
        }
    }

    /// The dimension up to the end of `clones` clones: the active dimension without landmarks, and where the
    /// landmarks start.
    pub const fn dim(&self, clones: usize) -> usize {
        self.clones_start + self.clone_dim * clones
    }

    /// The active dimension with `clones` clones and `landmarks` landmarks.
    pub const fn dim_with(&self, clones: usize, landmarks: usize) -> usize {
        self.dim(clones) + LANDMARK_DIM * landmarks
    }

    /// The entries of landmark `j` with `clones` clones in the window.
    pub const fn landmark_range(&self, clones: usize, j: usize) -> Range<usize> {
        let at = self.dim(clones) + LANDMARK_DIM * j;
        at..at + LANDMARK_DIM
    }
}
