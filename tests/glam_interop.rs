//! Feature `glam`: conversions keep the Hamilton, body-to-world meaning.
#![cfg(feature = "glam")]

use liefuse::glam::glam::DVec3;
use liefuse::glam::{dquat_from_glam, dquat_to_glam, dvec3_to_glam, quat_from_glam, quat_to_glam};
use liefuse::lie::so3;
use liefuse::nalgebra::Vector3;

#[test]
fn an_orientation_rotates_vectors_the_same_way_in_glam() {
    let world_from_body = so3::exp(&Vector3::new(0.3, -1.2, 2.0));
    let v = Vector3::new(1.0, 2.0, 3.0);
    let rotated = world_from_body * v;
    let g = dquat_to_glam(&world_from_body);
    let g_rotated = g * dvec3_to_glam(&v);
    assert!((g_rotated - DVec3::new(rotated.x, rotated.y, rotated.z)).length() < 1e-12);
    assert_eq!(g.w, world_from_body.w, "the same w component");
    assert!(dquat_from_glam(g).angle_to(&world_from_body) < 1e-12);
    let q32 = world_from_body.cast::<f32>();
    assert!(quat_from_glam(quat_to_glam(&q32) * 2.0).angle_to(&q32) < 1e-6, "normalised on the way back");
}
