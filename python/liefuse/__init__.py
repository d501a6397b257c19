"""liefuse: attitude estimation and sensor calibration on Lie groups.

The intrinsic unscented Kalman filter on SO(3)xR^3 of Kang 2018 (orientation and gyro bias), whose measurement is
the solution of Wahba's problem from the accelerometer and magnetometer. Conventions: Hamilton quaternions, w first,
body-to-world, world frame ENU (x east, y north, z up), SI units.

``liefuse.vio`` runs the MSCKF of Shelley 2014 on a dataset folder or arrays, and simulates datasets.
``liefuse.replay`` runs the filter over an MCAP log (the reader of ``liefuse replay``) and returns numpy arrays;
``liefuse.fleet.process`` maps it over many logs on Dask. ``liefuse.calib`` holds the two-frame AX = YB calibration
of Kang 2018 (``liefuse.calib.solve_axyb``). ``liefuse.vision`` holds the feature tracker of the visual front end.
"""

from . import calib, fleet, vio, vision
from ._liefuse import AttitudeFilter, __version__
from ._replay import ReplayError, replay

__all__ = ["AttitudeFilter", "ReplayError", "calib", "fleet", "replay", "vio", "vision", "__version__"]
