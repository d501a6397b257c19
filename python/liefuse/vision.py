"""The visual front end (``liefuse::vision``): a feature tracker for 8-bit grayscale images (FAST-9 corners on a
grid, pyramidal Lucas-Kanade with gain-invariant patches and a forward-backward check, the two-point RANSAC on the
gyro rotation), and a renderer of a textured plane with known geometry for tests and benchmarks.

Example::

    tracker = liefuse.vision.Tracker((458.654, 457.296, 367.215, 248.375), 752, 480,
                                     distortion=(-0.2834, 0.0740, 0.0002, 0.00002))
    report = tracker.track(image, t_ns, rotation=(w, x, y, z))   # rotation: camera now from camera then
    tracks = tracker.tracks                                      # id, uv_px, xy_normalized, length

Pixels follow OpenCV: the centre of the top-left pixel is (0, 0), x right, y down.
"""

from ._liefuse import Tracker, render_plane, reproject_plane

__all__ = ["Tracker", "render_plane", "reproject_plane"]
