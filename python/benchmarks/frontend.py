"""The front end beside OpenCV on the same rendered images: liefuse.vision.Tracker against FAST +
cv2.calcOpticalFlowPyrLK (the same feature count, window, pyramid levels, iterations and forward-backward check;
cv2.setNumThreads(1)), with and without the gyro rotation as the start of each track (OpenCV through
OPTFLOW_USE_INITIAL_FLOW). The images: a textured plane 4 m ahead (liefuse.vision.render_plane, known geometry),
752x480, 20 Hz, the camera swinging and turning, the exposure drifting by +-15%; every track's true position follows
from the pixel where it was first seen.

Usage: python3 python/benchmarks/frontend.py [--frames N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

import liefuse

CAMERA = (458.654, 457.296, 367.215, 248.375)
W, H = 752, 480
DISTANCE = 4.0


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(v))
    if angle < 1e-15:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = v / angle
    return np.concatenate([[math.cos(angle / 2)], axis * math.sin(angle / 2)])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def rot_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def pose(k: int) -> tuple[np.ndarray, np.ndarray, float]:
    """cam_from_first (w, x, y, z), the centre in the first camera's frame (m), the exposure gain of frame k."""
    t = k / 20.0
    rotvec = np.array([0.06 * math.sin(0.9 * t), 0.09 * math.sin(0.6 * t + 0.5), 0.05 * math.sin(0.4 * t)])
    centre = np.array([0.3 * math.sin(0.5 * t), 0.12 * math.sin(0.7 * t), 0.25 * math.sin(0.3 * t)])
    return quat_from_rotvec(rotvec), centre, 1.0 + 0.15 * math.sin(0.35 * t)


def plane_point(uv: np.ndarray, q: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The points of the plane z = DISTANCE (first camera's frame) seen at pixels uv (N, 2) from the pose."""
    fx, fy, cx, cy = CAMERA
    rays = np.stack([(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy, np.ones(len(uv))], axis=1)
    rays = rays @ rot_matrix(q)  # first_from_cam · ray, row-wise: R^T applied as rays @ R
    s = (DISTANCE - c[2]) / rays[:, 2]
    return c + rays * s[:, None]


def project(p: np.ndarray, q: np.ndarray, c: np.ndarray) -> np.ndarray:
    fx, fy, cx, cy = CAMERA
    cam = (p - c) @ rot_matrix(q).T
    return np.stack([fx * cam[:, 0] / cam[:, 2] + cx, fy * cam[:, 1] / cam[:, 2] + cy], axis=1)


class Scorer:
    """Each track's scene point (from where it was first seen) and the errors of its later positions."""

    def __init__(self) -> None:
        self.points: dict[int, np.ndarray] = {}
        self.lengths: dict[int, int] = {}
        self.errors: list[float] = []
        self.counts: list[int] = []

    def frame(self, ids: np.ndarray, uv: np.ndarray, q: np.ndarray, c: np.ndarray) -> None:
        self.counts.append(len(ids))
        new = [i for i, t in enumerate(ids) if int(t) not in self.points]
        if new:
            for i, p in zip(new, plane_point(uv[new], q, c)):
                self.points[int(ids[i])] = p
        old = [i for i, t in enumerate(ids) if i not in set(new)]
        if old:
            truth = project(np.array([self.points[int(ids[i])] for i in old]), q, c)
            self.errors.extend(np.linalg.norm(uv[old] - truth, axis=1).tolist())
        for t in ids:
            self.lengths[int(t)] = self.lengths.get(int(t), 0) + 1

    def summary(self, times_ms: list[float]) -> dict:
        e = np.array(self.errors)
        inliers = e[e <= 1.0]
        lengths = np.array(list(self.lengths.values()))
        return {
            "features_per_frame": float(np.mean(self.counts[1:])),
            "rms_error_px": float(np.sqrt(np.mean(inliers**2))) if len(inliers) else float("nan"),
            "median_error_px": float(np.median(e)) if len(e) else float("nan"),
            "outlier_fraction": float(np.mean(e > 1.0)) if len(e) else float("nan"),
            "track_length_median": float(np.median(lengths)),
            "tracks_10_frames_or_more": float(np.mean(lengths >= 10)),
            "ms_per_frame_median": float(np.median(times_ms[1:])),
            "ms_per_frame_mean": float(np.mean(times_ms[1:])),
        }


def run_liefuse(frames, with_prior: bool) -> dict:
    tracker = liefuse.vision.Tracker(CAMERA, W, H)
    scorer, times = Scorer(), []
    previous = None
    for k, (image, q, c) in enumerate(frames):
        rotation = tuple(quat_mul(q, quat_conj(previous))) if (with_prior and previous is not None) else None
        start = time.perf_counter()
        tracker.track(image, k * 50_000_000, rotation)
        times.append(1e3 * (time.perf_counter() - start))
        tracks = tracker.tracks
        scorer.frame(tracks["id"], tracks["uv_px"], q, c)
        previous = q
    return scorer.summary(times)


def run_opencv(cv2, frames, with_prior: bool) -> dict:
    fast = cv2.FastFeatureDetector_create(threshold=20, nonmaxSuppression=True)
    lk = dict(winSize=(11, 11), maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01))
    fx, fy, cx, cy = CAMERA
    k_matrix = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    scorer, times = Scorer(), []
    prev_image, prev_q = None, None
    pts = np.zeros((0, 1, 2), np.float32)
    ids = np.zeros(0, np.int64)
    next_id = 0
    for k, (image, q, c) in enumerate(frames):
        start = time.perf_counter()
        if prev_image is not None and len(pts):
            flags, guess = 0, None
            if with_prior:
                # The rotation-only prediction: K·R·K⁻¹ on each point.
                r = rot_matrix(quat_mul(q, quat_conj(prev_q)))
                h = k_matrix @ r @ np.linalg.inv(k_matrix)
                guess = cv2.perspectiveTransform(pts.astype(np.float64), h).astype(np.float32)
                flags = cv2.OPTFLOW_USE_INITIAL_FLOW
            new, status, _ = cv2.calcOpticalFlowPyrLK(prev_image, image, pts, guess, flags=flags, **lk)
            back, status_back, _ = cv2.calcOpticalFlowPyrLK(image, prev_image, new, pts.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
            fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
            inside = (new[:, 0, 0] >= 0) & (new[:, 0, 1] >= 0) & (new[:, 0, 0] <= W - 1) & (new[:, 0, 1] <= H - 1)
            keep = (status[:, 0] == 1) & (status_back[:, 0] == 1) & (fb < 0.5) & inside
            pts, ids = new[keep], ids[keep]
        if len(pts) < 150:
            mask = np.full((H, W), 255, np.uint8)
            for x, y in pts.reshape(-1, 2):
                cv2.circle(mask, (int(round(x)), int(round(y))), 15, 0, -1)
            keypoints = sorted(fast.detect(image, mask), key=lambda kp: -kp.response)
            chosen: list[tuple[float, float]] = []
            for kp in keypoints:
                if len(pts) + len(chosen) >= 150:
                    break
                if all((kp.pt[0] - a) ** 2 + (kp.pt[1] - b) ** 2 >= 225 for a, b in chosen):
                    chosen.append(kp.pt)
            if chosen:
                pts = np.concatenate([pts, np.array(chosen, np.float32).reshape(-1, 1, 2)])
                ids = np.concatenate([ids, np.arange(next_id, next_id + len(chosen))])
                next_id += len(chosen)
        times.append(1e3 * (time.perf_counter() - start))
        scorer.frame(ids, pts.reshape(-1, 2).astype(np.float64), q, c)
        prev_image, prev_q = image, q
    return scorer.summary(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    frames = []
    for k in range(args.frames):
        q, c, gain = pose(k)
        image = liefuse.vision.render_plane(CAMERA, W, H, tuple(q), tuple(c), DISTANCE, 0.01, gain)
        frames.append((image, q, c))
    results = {
        "liefuse, gyro prior": run_liefuse(frames, True),
        "liefuse": run_liefuse(frames, False),
    }
    try:
        import cv2

        cv2.setNumThreads(1)
        results["OpenCV " + cv2.__version__ + ", gyro prior"] = run_opencv(cv2, frames, True)
        results["OpenCV " + cv2.__version__] = run_opencv(cv2, frames, False)
    except ImportError:
        print("OpenCV (cv2) is not installed: liefuse alone", file=sys.stderr)
    keys = list(next(iter(results.values())).keys())
    print(f"{'':28}" + "".join(f"{k[:26]:>28}" for k in keys))
    for name, r in results.items():
        print(f"{name:28}" + "".join(f"{r[k]:28.4f}" for k in keys))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
