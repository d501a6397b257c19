"""Visual-inertial odometry: the MSCKF of Shelley 2014 (what ``liefuse vio`` runs) on a dataset folder or on
arrays, and the simulator (what ``liefuse sim-vio`` runs).

A dataset holds the IMU samples, the feature tracks per image (pixel coordinates, distorted), the camera
(``camera.yaml``: intrinsics, distortion, ``imu_from_cam``, time offset, noise) and the ground truth that the run
starts from and is scored against. Conventions: Hamilton quaternions w first, body-to-world, SI units, times in
integer nanoseconds.

Example::

    data = liefuse.vio.simulate("trajectory.txt", seed=1)
    result = liefuse.vio.run(data)          # or liefuse.vio.run("folder/")
    result["position"], result["summary"]["position_rmse_m"]
"""

from __future__ import annotations

import os
from typing import Any, Dict, Optional, Union

import numpy.typing as npt

from ._liefuse import VioDataset, run_vio, vio_default_options
from ._liefuse import simulate as _simulate

__all__ = ["Dataset", "default_options", "from_arrays", "read", "run", "simulate"]

#: The dataset type (``read``, ``from_arrays`` and ``simulate`` make one).
Dataset = VioDataset

PathLike = Union[str, "os.PathLike[str]"]


def read(path: PathLike) -> VioDataset:
    """Read a dataset folder: ``imu.csv``, ``features.csv``, ``camera.yaml`` and ``groundtruth.csv`` (the formats
    of ``liefuse sim-vio``); the readers are strict and an error names the file and the line.

    Raises:
        FileNotFoundError: a file is missing. ValueError: a file is malformed.
    """
    return VioDataset.read(path)


def from_arrays(
    imu_t_ns: npt.ArrayLike,
    gyr: npt.ArrayLike,
    acc: npt.ArrayLike,
    feature_t_ns: npt.ArrayLike,
    feature_id: npt.ArrayLike,
    feature_uv: npt.ArrayLike,
    camera: Union[PathLike, VioDataset],
    groundtruth_t_ns: Optional[npt.ArrayLike] = None,
    groundtruth: Optional[npt.ArrayLike] = None,
) -> VioDataset:
    """A dataset from arrays, checked as the files are.

    Args:
        imu_t_ns: (N,) int64, strictly increasing. gyr, acc: (N, 3) rad/s and m/s², body frame.
        feature_t_ns: (M,) int64 image time (camera clock) of each observation, grouped by image in time order.
        feature_id: (M,) track ids (each once per image). feature_uv: (M, 2) pixel coordinates.
        camera: the path of a ``camera.yaml``, or a dataset whose camera to use.
        groundtruth_t_ns: (K,) int64; groundtruth: (K, 16) px py pz qw qx qy qz vx vy vz bgx bgy bgz bax bay baz
            (needed by :func:`run`, which starts from the first row).

    Raises:
        ValueError: a row breaks a rule (the message names the array and the row).
    """
    return VioDataset.from_arrays(
        imu_t_ns, gyr, acc, feature_t_ns, feature_id, feature_uv, camera, groundtruth_t_ns, groundtruth
    )


def simulate(
    trajectory: Union[PathLike, npt.ArrayLike],
    seed: int = 1,
    *,
    features_per_frame: int = 100,
    pixel_noise_px: float = 1.0,
    imu_rate_hz: float = 400.0,
    camera_rate_hz: float = 10.0,
    calibration_error: Optional[str] = None,
    rolling_shutter_s: float = 0.0,
) -> VioDataset:
    """Simulate a dataset on a trajectory, as ``liefuse sim-vio`` does (the same seed gives the same files):
    EuRoC cam0 and its ADIS16448 noise, landmarks 5-7 m ahead, ``features_per_frame`` tracks per image.

    Args:
        trajectory: a file of ``t px py pz qx qy qz qw`` lines (as in ``../shared/data/trajectories``) or an
            (N, 8) array of them (N >= 4, times increasing).
        calibration_error: ``"imu"``, ``"camera"`` or ``"all"``: sensors that differ from the nominal values the
            dataset states, as ``sim-vio --calibration-error`` (Shelley 2014 Table 8.4's σ₀, from the seed).
        rolling_shutter_s: a rolling shutter's readout time, s (row ``v`` read at ``t + (v/h - 1/2)·t_r``), which
            the dataset's camera states; :func:`run` models it (``readout_time_s=0.0`` leaves it out,
            ``estimate_readout_time=True`` estimates it).
    """
    return _simulate(
        trajectory,
        seed,
        features_per_frame=features_per_frame,
        pixel_noise_px=pixel_noise_px,
        imu_rate_hz=imu_rate_hz,
        camera_rate_hz=camera_rate_hz,
        calibration_error=calibration_error,
        rolling_shutter_s=rolling_shutter_s,
    )


def default_options() -> Dict[str, Any]:
    """The run options and their defaults (the fields of ``liefuse::vio::run::RunOptions``, as ``liefuse vio
    --config`` reads them)."""
    return vio_default_options()


def run(dataset: Union[PathLike, VioDataset], **options: Any) -> Dict[str, Any]:
    """Run the MSCKF on a dataset (or a folder), from the first ground-truth state, as ``liefuse vio`` does; the
    estimates are the CLI's, exactly.

    Args:
        dataset: a :class:`VioDataset` or the path of a dataset folder.
        **options: see :func:`default_options` (``window``, ``estimate_extrinsics``, ``estimate_time_offset``,
            ``estimate_intrinsics``, ``estimate_distortion``, ``estimate_imu_shape``, ``initial_std``,
            ``precision`` ('f64' or 'f32'),
            ...); an unknown name is a TypeError.

    Returns:
        A dict of arrays, one row per processed image: ``t_ns``, ``position`` (N, 3), ``quaternions`` (N, 4)
        body-to-world w x y z, ``velocity``, ``gyro_bias``, ``accel_bias``, ``orientation_std`` and
        ``position_std`` (N, 3), ``imu_variance`` (N, 15) the covariance diagonal of [dtheta, dp, dv, dbg, dba],
        the calibration ``imu_from_cam`` (N, 4, 4), ``imu_from_cam_std`` (N, 6: rotation rad, translation m; NaN
        when not estimated), ``time_offset_s`` and ``time_offset_std_s`` (N,), the camera model ``camera`` and
        ``camera_std`` (N, 8: fx fy cx cy px, k1 k2 p1 p2; NaN std when not estimated), the IMU shape
        ``imu_shape`` and ``imu_shape_std`` (N, 27: T_g, T_s, T_a row-major; NaN std when not estimated),
        ``update_ms`` (N,); and
        ``summary``: the CLI's figures (RMSE, NEES, timings, tracks, final covariance).

    Raises:
        ValueError: the run cannot start or the estimator refused its input; OSError/ValueError from reading.
    """
    if not isinstance(dataset, VioDataset):
        dataset = read(dataset)
    return run_vio(dataset, **options)
