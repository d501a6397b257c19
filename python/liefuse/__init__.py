"""liefuse: attitude estimation on Lie groups.

The intrinsic unscented Kalman filter on SO(3)xR^3 of Kang 2018 (orientation and gyro bias), whose measurement is
the solution of Wahba's problem from the accelerometer and magnetometer. Conventions: Hamilton quaternions, w first,
body-to-world, world frame ENU (x east, y north, z up), SI units.
"""

from ._liefuse import AttitudeFilter, __version__

__all__ = ["AttitudeFilter", "__version__"]
