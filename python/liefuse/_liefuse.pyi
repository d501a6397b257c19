"""Type stubs of the compiled module ``liefuse._liefuse``."""

import os
from typing import Any, Dict, List, Optional, Tuple, TypedDict, Union, final

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = [
    "AttitudeFilter",
    "AxybResult",
    "axyb_residuals",
    "camera_imu",
    "output_name",
    "VioDataset",
    "replay_log",
    "run_vio",
    "simulate",
    "solve_axyb",
    "Tracker",
    "render_plane",
    "reproject_plane",
    "vector_use_names",
    "vio_default_options",
    "__version__",
]

class UpdateReport(TypedDict):
    """What the last update did."""

    initialized: bool
    """This sample initialised the filter (its gyro reading was not integrated)."""
    acc: str
    """How the accelerometer was used: 'used', 'pending' (gathered for the next update), 'rejected_norm', ..."""
    mag: str
    """How the magnetometer was used: 'used', 'absent', 'rejected_norm', 'rejected_parallel', 'not_usable',
    'rejected_unexplained' (not explained by the hard-iron model), ..."""
    dof: int
    """Degrees of freedom of the measurement: 3 (gravity and field), 2 (gravity only) or 0 (none)."""
    innovation: npt.NDArray[np.float64]
    """Innovation, rad, world frame, shape (3,)."""
    nis: float
    """Normalised innovation squared."""
    gyro_clipped_axes: int
    """Bit i set: gyro axis i was clipped at this sample (all three for a stuck gyro)."""
    gyro_stuck: bool
    """The gyro is stuck (bit-identical readings while the accelerometer shows motion)."""
    reset: bool
    """The orientation was reset from the measurement after inconsistent innovations."""

class Options(TypedDict, total=False):
    """Filter options: the serde form of the Rust ``AttitudeConfig`` (units in the names or below); a key left out
    keeps its default. A test checks that these keys are the config's fields."""

    gyro_noise_density: float
    """Gyroscope white-noise density, rad/s/sqrt(Hz)."""
    gyro_bias_random_walk: float
    """Gyroscope bias random walk, rad/s^2/sqrt(Hz)."""
    acc_direction_noise_density: float
    """Direction noise density of the normalised accelerometer, rad*sqrt(s)."""
    mag_direction_noise_density: float
    """Direction noise density of the normalised magnetometer, rad*sqrt(s)."""
    gravity_mps2: float
    """Gravity norm used by the accelerometer gate, m/s^2."""
    acc_norm_gate: Optional[float]
    """Reject the accelerometer when |norm/g - 1| exceeds this; None disables."""
    mag_norm_gate: Optional[float]
    """Reject the magnetometer when |norm/norm_ref - 1| exceeds this; None disables."""
    nis_gate: Optional[float]
    """Chi-square gate on the normalised innovation; None disables."""
    mag_field_angle_rad: Optional[float]
    """Angle between up and the magnetic field, rad; None measures it at the first sample."""
    initial_attitude_std_rad: float
    """Initial orientation standard deviation, rad."""
    initial_bias_std_rps: float
    """Initial gyro-bias standard deviation, rad/s."""
    ukf_alpha: float
    """Unscented-transform scaling, 0 < alpha <= 1."""
    ukf_beta: float
    """Unscented-transform prior parameter (2 for a Gaussian)."""
    mean_iterations: int
    """Maximum iterations of the group mean, 1 to 10."""
    max_dt_s: float
    """Largest accepted sample interval, s."""
    acc_lowpass_time_s: Optional[float]
    """Time constant of the accelerometer low-pass in the strapdown frame, s; None uses the raw sample (thesis)."""
    mag_update: str
    """'heading' (gravity, then a heading-only magnetometer update) or 'wahba' (the thesis's measurement)."""
    mag_dip_gate_rad: Optional[float]
    """Reject the magnetometer when its angle from up differs from the reference by more than this, rad."""
    mag_new_field_time_s: Optional[float]
    """After this long (s) of a consistent but different field, it becomes the reference; None never."""
    gyro_scale_noise: Optional[float]
    """Rate-proportional process noise (gyro scale and misalignment errors), sqrt(s); None disables."""
    update_rate_hz: Optional[float]
    """Rate of the unscented and measurement updates, Hz; samples in between are gathered. None: every sample."""
    rest_detection: Optional[RestDetection]
    """Rest detection with a gyro-bias measurement at rest; None disables it. A partial dict keeps the defaults of
    the keys it leaves out."""
    max_gyro_rps: float
    """Largest plausible gyro reading, rad/s: a larger one is refused (ValueError)."""
    max_acc_mps2: float
    """Largest plausible accelerometer reading, m/s^2: a larger one is refused."""
    faults: Optional[FaultDetection]
    """Clipped and stuck sensors and the reset on inconsistent innovations; None disables."""
    hard_iron: Optional[HardIron]
    """Online estimation of a body-fixed magnetic offset (a magnet attached to the sensor); None (default) off.
    ``{}`` turns it on with its defaults."""
    mag_time_std_s: Optional[float]
    """Uncertainty of the magnetometer's sample time, s: the direction variance grows by (|omega|*sigma_t)^2."""

class HardIron(TypedDict, total=False):
    """Hard-iron estimator settings, relative to the first reading's norm; they mirror the Rust ``HardIron``."""

    initial_offset_std: float
    """Standard deviation of the offset before any rotation, per axis, relative."""
    noise: float
    """Measurement noise per axis, relative."""
    field_random_walk: float
    """Random walk of the world field in the strapdown frame, relative per sqrt(s)."""
    offset_random_walk: float
    """Random walk of the offset, relative per sqrt(s)."""
    nis_gate: float
    """Chi-square (3 dof) gate: a reading above it is not explained by the model, neither learnt from nor used."""
    max_offset_std: float
    """The corrected field serves the heading once the offset's relative standard deviation is below this."""
    offset_error_time_s: float
    """How long an offset error persists, s (the heading updates within it share it)."""
    zero_offset_gate: float
    """Before the offset is learnt, the raw reading serves while a zero offset is plausible (chi-square, 3 dof)."""

class FaultDetection(TypedDict, total=False):
    """Sensor-fault settings; they mirror the Rust ``FaultDetection``."""

    gyro_range_rps: Optional[float]
    """The gyro's range, rad/s, when known (a reading at it is clipped); None detects pinned readings only."""
    acc_range_mps2: Optional[float]
    """The accelerometer's range, m/s^2, when known; None detects pinned readings beyond 2 g only."""
    pinned_samples: int
    """Bit-identical readings in a row on an axis that mark it clipped."""
    pinned_min_rate_rps: float
    """Smallest rate, rad/s, of a pinned gyro reading taken as clipping."""
    stuck_time_s: float
    """How long all axes must repeat, while the other sensor shows motion, to call a sensor stuck, s."""
    reset_nis: float
    """Normalised innovation squared above which an update counts as inconsistent."""
    reset_after_s: float
    """How long updates must stay inconsistent before the orientation is reset, s."""

class RestDetection(TypedDict, total=False):
    """Rest detection settings; they mirror the Rust ``RestDetection``."""

    gyro_threshold_rps: float
    """Largest gyro deviation from its low-passed value (and low-passed rate), rad/s."""
    acc_threshold_mps2: float
    """Largest accelerometer deviation from its low-passed value, m/s^2."""
    min_duration_s: float
    """How long the thresholds must hold, s."""
    lowpass_time_s: float
    """Time constant of the low-pass filters, s."""
    bias_noise_density: float
    """Noise density of the bias measurement, rad/s*sqrt(s)."""

@final
class AttitudeFilter:
    """The attitude filter on the IMU's integer nanosecond clock.

    Each sample carries its time ``t_ns`` (int64 nanoseconds on the IMU clock, any epoch): the filter integrates
    the gyro over the interval since the previous sample, so irregular rates and short gaps (up to ``max_dt_s``)
    are handled. Times from float seconds: ``t_ns = np.round(t_s * 1e9).astype(np.int64)`` (a float64 holds
    seconds to about 0.1 us over a day; integers keep the nanosecond).

    Args:
        **options: see :class:`Options`; an unknown name raises TypeError, an invalid value ValueError.
    """

    def __new__(cls, **options: object) -> "AttitudeFilter": ...
    @staticmethod
    def default_options() -> Options:
        """The default options."""
    @property
    def options(self) -> Options:
        """The options in force."""
    @property
    def t_ns(self) -> Optional[int]:
        """The time of the estimate on the IMU clock, ns; None before initialisation."""
    def update(
        self, t_ns: int, gyr: npt.ArrayLike, acc: npt.ArrayLike, mag: Optional[npt.ArrayLike] = None
    ) -> None:
        """Process one sample.

        Args:
            t_ns: time of the sample on the IMU clock, ns; later than the previous sample.
            gyr: angular rate, rad/s, body frame, shape (3,).
            acc: specific force, m/s^2, body frame, shape (3,).
            mag: magnetic field, any unit, body frame, shape (3,), or None (6-axis).

        Raises:
            ValueError: wrong shape, a non-finite value, a zero vector, a time not after the previous sample or a
                gap above max_dt_s; the state is unchanged.
        """
    def update_batch(
        self,
        t_ns: npt.NDArray[np.int64],
        gyr: npt.ArrayLike,
        acc: npt.ArrayLike,
        mag: Optional[npt.ArrayLike] = None,
        offline: bool = False,
    ) -> npt.NDArray[np.float64]:
        """Process N samples (releases the GIL); equal to N calls of :meth:`update`, or with ``offline=True`` the
        estimates of the forward-backward (Rauch-Tung-Striebel) smoother over the batch, for post-processing.

        Args:
            t_ns: times of the samples on the IMU clock, ns, shape (N,), int64 (a float array is a TypeError, not
                truncated), strictly increasing.
            gyr: angular rates, rad/s, shape (N, 3), any float dtype, C or F order.
            acc: specific forces, m/s^2, shape (N, 3).
            mag: magnetic field, any unit, shape (N, 3), or None (6-axis).
            offline: smooth the batch (uses every sample for every estimate; with the accelerometer low-pass, on a
                second pass over the zero-phase low-passed accelerometer); the filter ends in the causal pass's
                final state, as without it.

        Returns:
            Orientation after each sample, body-to-ENU, w x y z, shape (N, 4), float64; NaN rows before the
            filter initialised.

        Raises:
            ValueError: wrong shapes or lengths, times not increasing, a non-finite value or a zero vector (checked
                before any sample is processed, so the state is unchanged); a sample the filter rejects (a gap above
                max_dt_s, or a first time not after the filter's) stops the batch there, keeping the state before it.
        """
    @property
    def initialized(self) -> bool:
        """Whether a sample has initialised the filter."""
    @property
    def quat(self) -> Optional[npt.NDArray[np.float64]]:
        """Orientation, body-to-ENU, w x y z, shape (4,); None before initialisation."""
    @property
    def gyro_bias(self) -> Optional[npt.NDArray[np.float64]]:
        """Gyroscope bias, rad/s, body frame, shape (3,); None before initialisation."""
    @property
    def covariance(self) -> Optional[npt.NDArray[np.float64]]:
        """Covariance of the error [dtheta (world frame, rad), db_g (rad/s)], shape (6, 6)."""
    @property
    def last_report(self) -> Optional[UpdateReport]:
        """What the last update did; None before any."""
    def reset(self) -> None:
        """Forget the state; the next sample initialises the filter again."""
    def __getstate__(self) -> dict[str, object]:
        """For pickle and copy: the options, the state and the last report as plain Python objects."""
    def __setstate__(self, state: dict[str, object], /) -> None:
        """Restore what ``__getstate__`` gave (a state the filter would not accept raises ``ValueError``)."""

@final
class AxybResult:
    """What ``solve_axyb`` found, beside X and Y."""

    @property
    def X(self) -> npt.NDArray[np.float64]:
        """X of A_i X = Y B_i, (4, 4)."""
    @property
    def Y(self) -> npt.NDArray[np.float64]:
        """Y of A_i X = Y B_i, (4, 4)."""
    @property
    def cost(self) -> float:
        """1/2 sum ||A_i X - Y B_i||^2 at the solution."""
    @property
    def translation_weight(self) -> float:
        """The weight zeta of translation errors in the final solve (given, or estimated from the residuals)."""
    @property
    def iterations(self) -> int:
        """Iterations of the local descent that ended at the solution."""
    @property
    def total_iterations(self) -> int:
        """Iterations of all local descents."""
    @property
    def converged(self) -> bool:
        """Whether that descent met its step tolerance."""
    @property
    def method(self) -> str:
        """'local' or 'global'."""
    @property
    def samples(self) -> int:
        """Uniform starts drawn by the global search."""
    @property
    def local_minima(self) -> int:
        """Distinct local minima they reached."""
    @property
    def certified(self) -> bool:
        """Whether the global search stopped by its Bayesian rules (not its sample budget), or needed no sampling
        because its minimum is dual-certified."""
    @property
    def dual_certified(self) -> bool:
        """Whether the solution carries a certificate of global optimality by Lagrangian duality (global method)."""
    @property
    def initial_guess_cost(self) -> float:
        """Cost reached by the local descent from the closed-form initial guess."""
    @property
    def improved_on_initial_guess(self) -> bool:
        """Whether the global search found a lower minimum than that local descent."""
    @property
    def axis_spread(self) -> float:
        """How well the motion determines the rotations (0: all about one axis; 1: isotropic)."""
    @property
    def hessian_eigenvalues(self) -> npt.NDArray[np.float64]:
        """Eigenvalues of the Hessian of the reduced cost at the solution, ascending, (6,)."""
    @property
    def mean_rotation_residual_rad(self) -> float:
        """Mean rotation residual on the pairs, rad (Eq. (3.6.22))."""
    @property
    def mean_translation_residual(self) -> float:
        """Mean translation residual on the pairs (Eq. (3.6.23))."""

def solve_axyb(
    a: npt.ArrayLike, b: npt.ArrayLike, method: str = "global", **options: object
) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], AxybResult]:
    """Solves A_i X = Y B_i; see liefuse.calib.solve_axyb."""

def axyb_residuals(
    a: npt.ArrayLike, b: npt.ArrayLike, x: npt.ArrayLike, y: npt.ArrayLike
) -> Tuple[float, float]:
    """Validation errors (Eqs. (3.6.22)-(3.6.23)) of X and Y on pairs."""

def replay_log(
    source: Union[str, "os.PathLike[str]", bytes],
    output: Optional[Union[str, "os.PathLike[str]"]] = None,
    *,
    return_output: bool = False,
    use_mag: bool = True,
    imu_topic: Optional[str] = None,
    mag_topic: Optional[str] = None,
    strict: bool = False,
    max_record_mib: int = 64,
    reorder_window_s: float = 0.05,
    plot: Optional[Union[str, "os.PathLike[str]"]] = None,
    **filter_options: object,
) -> Tuple[Dict[str, Any], Optional[bytes]]:
    """The compiled replay behind liefuse.replay: (result with use codes, output bytes if return_output)."""

def vector_use_names() -> List[str]:
    """The names of the sensor-use codes of replay_log (index = code)."""

def output_name(input: Union[str, "os.PathLike[str]"]) -> str:
    """The name of a log's output in a folder of outputs: STEM.liefuse.mcap."""

@final
class VioDataset:
    """A visual-inertial dataset (see liefuse.vio)."""

    @staticmethod
    def read(path: Union[str, "os.PathLike[str]"]) -> "VioDataset": ...
    @staticmethod
    def from_arrays(
        imu_t_ns: npt.ArrayLike,
        gyr: npt.ArrayLike,
        acc: npt.ArrayLike,
        feature_t_ns: npt.ArrayLike,
        feature_id: npt.ArrayLike,
        feature_uv: npt.ArrayLike,
        camera: Union[str, "os.PathLike[str]", "VioDataset"],
        groundtruth_t_ns: Optional[npt.ArrayLike] = None,
        groundtruth: Optional[npt.ArrayLike] = None,
    ) -> "VioDataset": ...
    def write(self, path: Union[str, "os.PathLike[str]"]) -> None: ...
    @property
    def imu(self) -> Dict[str, npt.NDArray[Any]]:
        """t_ns (N,), gyr (N, 3), acc (N, 3)."""
    @property
    def features(self) -> Dict[str, npt.NDArray[Any]]:
        """t_ns (M,), feature_id (M,), uv (M, 2)."""
    @property
    def groundtruth(self) -> Optional[Dict[str, npt.NDArray[Any]]]:
        """t_ns (K,), state (K, 16); None without ground truth."""
    @property
    def camera(self) -> Dict[str, Any]:
        """The camera.yaml fields."""
    @property
    def landmarks(self) -> Optional[npt.NDArray[np.float64]]:
        """The simulator's landmarks (L, 3); None otherwise."""
    @property
    def frames(self) -> int:
        """Images with observations."""

def simulate(
    trajectory: Union[str, "os.PathLike[str]", npt.ArrayLike],
    seed: int = 1,
    *,
    features_per_frame: int = 100,
    pixel_noise_px: float = 1.0,
    imu_rate_hz: float = 400.0,
    camera_rate_hz: float = 10.0,
    calibration_error: Optional[str] = None,
    rolling_shutter_s: float = 0.0,
) -> VioDataset:
    """Simulates a dataset; see liefuse.vio.simulate."""

def run_vio(dataset: VioDataset, **options: object) -> Dict[str, Any]:
    """Runs the MSCKF; see liefuse.vio.run."""

def vio_default_options() -> Dict[str, Any]:
    """The run options and their defaults."""

def camera_imu(
    path: Union[str, "os.PathLike[str]"],
    *,
    method: str = "gray-box",
    lever_arm_stride: int = 4,
    accel_bias_prior_mps2: float = 0.1,
    max_shift_s: float = 0.03,
    max_rms_px: float = 2.0,
    imu_noise_scale: Optional[float] = None,
    validation_fraction: float = 0.2,
    estimate_time_offset: bool = True,
) -> Dict[str, Any]:
    """Camera-IMU calibration from a recording folder; see liefuse.calib."""

@final
class Tracker:
    """The feature tracker of liefuse.vision (FAST-9 on a grid, pyramidal KLT, two-point RANSAC)."""

    def __new__(
        cls,
        camera: Tuple[float, float, float, float],
        width: int,
        height: int,
        distortion: Optional[Tuple[float, float, float, float]] = None,
        **options: object,
    ) -> "Tracker": ...
    @staticmethod
    def default_options() -> Dict[str, Any]:
        """The options (the fields of TrackerConfig other than the camera and the image size)."""
    def track(
        self,
        image: npt.NDArray[np.uint8],
        t_ns: int,
        rotation: Optional[Tuple[float, float, float, float]] = None,
    ) -> Dict[str, Any]:
        """Tracks into a (height, width) uint8 image taken at t_ns; rotation: the camera now from the camera at
        the previous image (w, x, y, z), or None. Returns what the frame did."""
    @property
    def tracks(self) -> Dict[str, npt.NDArray[Any]]:
        """id (N,) uint64, uv_px (N, 2), xy_normalized (N, 2), length (N,) uint32."""
    @property
    def last_report(self) -> Optional[Dict[str, Any]]:
        """What the last frame did, or None."""

def render_plane(
    camera: Tuple[float, float, float, float],
    width: int,
    height: int,
    cam_from_first: Optional[Tuple[float, float, float, float]] = None,
    centre_m: Optional[Tuple[float, float, float]] = None,
    distance_m: float = 4.0,
    texture_unit_m: float = 0.01,
    gain: float = 1.0,
) -> npt.NDArray[np.uint8]:
    """The image of a textured plane distance_m ahead of a first camera, seen from a pose: (height, width) uint8."""

def reproject_plane(
    uv_first: npt.NDArray[np.float64],
    camera: Tuple[float, float, float, float],
    cam_from_first: Optional[Tuple[float, float, float, float]] = None,
    centre_m: Optional[Tuple[float, float, float]] = None,
    distance_m: float = 4.0,
) -> npt.NDArray[np.float64]:
    """Where points seen at uv_first (N, 2) by the first camera appear from the pose: (N, 2) pixels."""
