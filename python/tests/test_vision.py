"""liefuse.vision: the tracker on rendered images with known geometry, through the wheel."""

import numpy as np
import pytest

import liefuse

CAMERA = (458.0, 457.0, 367.0, 248.0)
W, H = 752, 480


def test_a_rendered_translation_is_tracked_to_hundredths_of_a_pixel():
    first = liefuse.vision.render_plane(CAMERA, W, H)
    centre = (0.044, -0.029, 0.0)
    second = liefuse.vision.render_plane(CAMERA, W, H, centre_m=centre, gain=1.1)
    assert first.shape == (H, W) and first.dtype == np.uint8
    tracker = liefuse.vision.Tracker(CAMERA, W, H, max_tracks=100)
    report = tracker.track(first, 0)
    assert report["new"] == 100
    before = tracker.tracks
    report = tracker.track(second, 50_000_000)
    after = tracker.tracks
    assert report["kept"] >= 95 and tracker.last_report == report
    kept = np.isin(before["id"], after["id"])
    truth = liefuse.vision.reproject_plane(before["uv_px"][kept], CAMERA, centre_m=centre)
    order = np.searchsorted(after["id"], before["id"][kept])
    error = np.linalg.norm(after["uv_px"][order] - truth, axis=1)
    assert np.sqrt(np.mean(error**2)) < 0.05 and error.max() < 0.2
    # A strided view (every second column of a wider array) is an image too; a refused frame changes nothing.
    wide = np.repeat(second, 2, axis=1)[:, ::2]
    assert not wide.flags["C_CONTIGUOUS"]
    tracker.track(wide, 100_000_000)
    with pytest.raises(ValueError, match="does not follow"):
        tracker.track(second, 100_000_000)
    with pytest.raises(ValueError, match="tracker takes"):
        tracker.track(first[:100], 200_000_000)


def test_options_are_checked_and_the_prior_is_a_unit_quaternion():
    options = liefuse.vision.Tracker.default_options()
    assert options["max_tracks"] == 150 and options["klt"]["half_window"] == 5
    with pytest.raises(TypeError, match="unexpected option 'bogus'"):
        liefuse.vision.Tracker(CAMERA, W, H, bogus=1)
    with pytest.raises(ValueError, match="max_tracks"):
        liefuse.vision.Tracker(CAMERA, W, H, max_tracks=0)
    tracker = liefuse.vision.Tracker(CAMERA, W, H, forward_backward_px=None)
    with pytest.raises(ValueError, match="unit quaternion"):
        tracker.track(liefuse.vision.render_plane(CAMERA, W, H), 0, rotation=(2.0, 0.0, 0.0, 0.0))
