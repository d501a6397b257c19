//! Visual-inertial data (feature `std`): the plain file formats that the simulator writes and the estimator reads,
//! the smooth trajectory model, and the simulator.
//!
//! A dataset is a folder with four files (any tool may write them; the readers accept exactly this and reject
//! anything else with the file, line and reason):
//!
//! - `imu.csv`: header `t_s,gx,gy,gz,ax,ay,az`; one row per sample, times strictly increasing; angular rate
//!   (rad/s) and specific force (m/s²) in the IMU frame.
//! - `features.csv`: header `t_s,feature_id,u,v`; one row per observation, distorted pixel coordinates; all rows
//!   of one image share its `t_s` (camera clock), images in increasing time, a feature at most once per image.
//! - `camera.yaml`: `image_width`, `image_height`, `intrinsics: [fx, fy, cx, cy]`,
//!   `distortion: [k1, k2, p1, p2]` (OpenCV radial–tangential), `T_imu_cam` (16 numbers, row-major, the camera's
//!   pose in the IMU frame: `p_imu = T_imu_cam · p_cam`), `time_offset_s` (`t_imu = t_cam + time_offset_s`),
//!   optional `readout_time_s` (a rolling shutter: row `v` read at `t + (v/image_height − ½)·readout_time_s`; 0
//!   or absent: a global shutter), optional `imu_shape:` (`gyro_shape`, `gyro_g_sensitivity`, `accel_shape`, 9
//!   numbers each, row-major; fixed in the estimator or the start of its estimate; absent: the ideal IMU),
//!   `pixel_noise_px`, and an `imu:` map with `gyro_noise_density`, `accel_noise_density`, `gyro_random_walk`,
//!   `accel_random_walk` (continuous densities, SI) and `gravity_mps2`. Other keys are ignored.
//! - `groundtruth.csv`: header `t_s,px,py,pz,qw,qx,qy,qz,vx,vy,vz,bgx,bgy,bgz,bax,bay,baz`: the body (IMU) pose
//!   in the world frame (z up; Hamilton quaternion, w first, body-to-world), world velocity, true biases.
//! - `estimate.csv` (written by the estimator): the ground truth's columns and `std_rx,std_ry,std_rz,std_px,std_py,std_pz`,
//!   the standard deviations of the orientation error (rad) and the position (m).
//!
//! Times are decimal seconds, read exactly to the nanosecond and written with nine decimals.
//!
//! The world frame has z up and gravity `(0, 0, −gravity_mps2)`; the accelerometer measures
//! `R_world_from_bodyᵀ·(a_world − g_world)`.

pub mod euroc;
pub mod files;
pub mod frontend;
pub mod render;
#[cfg(feature = "mcap")]
pub mod ros2;
pub mod run;
pub mod run_options;
pub mod sim;
pub mod spline;
