//! Conversions between the crate's nalgebra types and glam 0.33 (feature `glam`), for code that speaks glam.
//!
//! glam stores quaternions as `(x, y, z, w)` but they are the same Hamilton quaternions: a `world_from_body`
//! converted here still maps body coordinates to world (ENU) coordinates. The conversions are nalgebra's own
//! (`convert-glam033`); these functions name them and normalise what comes from glam.

pub use glam;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// A single-precision orientation as a `glam::Quat`.
pub fn quat_to_glam(q: &UnitQuaternion<f32>) -> glam::Quat {
    (*q).into()
}

/// A double-precision orientation as a `glam::DQuat`.
pub fn dquat_to_glam(q: &UnitQuaternion<f64>) -> glam::DQuat {
    (*q).into()
}

/// A `glam::Quat` as a unit quaternion (normalised: glam does not enforce unit norm).
pub fn quat_from_glam(q: glam::Quat) -> UnitQuaternion<f32> {
    UnitQuaternion::new_normalize(Quaternion::from(q))
}

/// A `glam::DQuat` as a unit quaternion (normalised).
pub fn dquat_from_glam(q: glam::DQuat) -> UnitQuaternion<f64> {
    UnitQuaternion::new_normalize(Quaternion::from(q))
}

/// A vector as a `glam::Vec3`.
pub fn vec3_to_glam(v: &Vector3<f32>) -> glam::Vec3 {
    (*v).into()
}

/// A `glam::Vec3` as a vector.
pub fn vec3_from_glam(v: glam::Vec3) -> Vector3<f32> {
    v.into()
}

/// A vector as a `glam::DVec3`.
pub fn dvec3_to_glam(v: &Vector3<f64>) -> glam::DVec3 {
    (*v).into()
}

/// A `glam::DVec3` as a vector.
pub fn dvec3_from_glam(v: glam::DVec3) -> Vector3<f64> {
    v.into()
}
