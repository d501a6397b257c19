"""liefuse: attitude estimation and sensor calibration on Lie groups.

The intrinsic unscented Kalman filter on SO(3)xR^3 of Kang 2018 (orientation and gyro bias), whose measurement is
the solution of Wahba's problem from the accelerometer and magnetometer. Conventions: Hamilton quaternions, w first,
body-to-world, world frame ENU (x east, y north, z up), SI units.

``liefuse.calib`` holds the two-frame AX = YB calibration of Kang 2018 (``liefuse.calib.solve_axyb``).
"""

from . import calib
from ._liefuse import AttitudeFilter, __version__

__all__ = ["AttitudeFilter", "calib", "__version__"]
