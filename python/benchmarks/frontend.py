"""The front end beside OpenCV on the same rendered images: liefuse.vision.Tracker against FAST +
cv2.calcOpticalFlowPyrLK (the same feature count, window, pyramid levels, iterations and forward-backward check;
cv2.setNumThreads(1)), with and without the gyro rotation as the start of each track (OpenCV through
OPTFLOW_USE_INITIAL_FLOW). The images: a textured plane 4 m ahead (liefuse.vision.render_plane, known geometry),
752x480, 20 Hz, the camera swinging and turning, the exposure drifting by +-15%; every track's true position follows
from the pixel where it was first seen.

With --euroc DIR/mav0 the images are instead a folder that `liefuse sim-vio --render` wrote (a textured room around a
real trajectory, with lens distortion, sensor noise and the exposure drift; its scene.yaml gives the room): both
trackers get the true rotation since the previous image as their start, undistorted, rotated and distorted again;
the errors are also given by track age (1-10 images: the estimator's window; and all ages without a cut).

Usage: python3 python/benchmarks/frontend.py [--frames N] [--euroc DIR/mav0] [--json OUT]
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


class RoomSequence:
    """A rendered EuRoC-layout folder: camera, room, the image list and the camera pose at every image."""

    def __init__(self, mav0: str) -> None:
        import os
        import re

        def numbers(text: str, key: str) -> list[float]:
            m = re.search(key + r":\s*\[([^\]]*)\]", text, re.S)
            if m is None:
                raise ValueError(f"{key} not found")
            return [float(v) for v in m.group(1).replace("\n", " ").split(",")]

        cam_yaml = open(os.path.join(mav0, "cam0/sensor.yaml")).read()
        body_from_cam = np.array(numbers(cam_yaml.split("T_BS:")[1], "data")).reshape(4, 4)
        self.camera = tuple(numbers(cam_yaml, "intrinsics"))
        self.distortion = tuple(numbers(cam_yaml, "distortion_coefficients"))
        self.width, self.height = (int(v) for v in numbers(cam_yaml, "resolution"))
        scene = open(os.path.join(mav0, "scene.yaml")).read()
        self.lo, self.hi = np.array(numbers(scene, "min_m")), np.array(numbers(scene, "max_m"))
        rows = [l.strip().split(",") for l in open(os.path.join(mav0, "cam0/data.csv")) if not l.startswith("#")]
        self.images = [(int(r[0]), os.path.join(mav0, "cam0/data", r[1].strip())) for r in rows if len(r) == 2]
        gt = np.loadtxt(os.path.join(mav0, "state_groundtruth_estimate0/data.csv"), delimiter=",", comments="#")
        self.poses = []  # (R world_from_cam, centre)
        for t, _ in self.images:
            k = min(max(int(np.searchsorted(gt[:, 0], t)), 1), len(gt) - 1)
            a = (t - gt[k - 1, 0]) / (gt[k, 0] - gt[k - 1, 0])
            p = (1 - a) * gt[k - 1, 1:4] + a * gt[k, 1:4]
            q0, q1 = gt[k - 1, 4:8], gt[k, 4:8]
            q = (1 - a) * q0 + a * (q1 if np.dot(q0, q1) >= 0 else -q1)  # nlerp over 2.5 ms
            r_wb = rot_matrix(q / np.linalg.norm(q))
            self.poses.append((r_wb @ body_from_cam[:3, :3], p + r_wb @ body_from_cam[:3, 3]))

    def distort(self, xy: np.ndarray) -> np.ndarray:
        k1, k2, p1, p2 = self.distortion
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        fx, fy, cx, cy = self.camera
        return np.stack([fx * xd + cx, fy * yd + cy], axis=1)

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """Normalised coordinates by Gauss-Newton (numerical Jacobian), 20 iterations."""
        fx, fy, cx, cy = self.camera
        xy = np.stack([(uv[:, 0] - cx) / fx, (uv[:, 1] - cy) / fy], axis=1)
        target = uv.copy()
        for _ in range(20):
            f = self.distort(xy) - target
            h = 1e-7
            jx = (self.distort(xy + [h, 0]) - self.distort(xy)) / h
            jy = (self.distort(xy + [0, h]) - self.distort(xy)) / h
            det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
            dx = (jy[:, 1] * f[:, 0] - jy[:, 0] * f[:, 1]) / det
            dy = (-jx[:, 1] * f[:, 0] + jx[:, 0] * f[:, 1]) / det
            xy = xy - np.stack([dx, dy], axis=1)
        return xy

    def rotation(self, k: int) -> np.ndarray:
        """cam_cur_from_cam_prev at image k (k >= 1)."""
        return self.poses[k][0].T @ self.poses[k - 1][0]

    def predict(self, uv: np.ndarray, k: int) -> np.ndarray:
        rays = np.concatenate([self.undistort(uv), np.ones((len(uv), 1))], axis=1) @ self.rotation(k).T
        return self.distort(rays[:, :2] / rays[:, 2:3])

    def scene_points(self, uv: np.ndarray, k: int) -> np.ndarray:
        r, c = self.poses[k]
        d = np.concatenate([self.undistort(uv), np.ones((len(uv), 1))], axis=1) @ r.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(d > 0, (self.hi - c) / d, (self.lo - c) / d)
        t = np.where(np.isfinite(t) & (t > 0), t, np.inf).min(axis=1)
        return c + d * t[:, None]

    def project(self, p: np.ndarray, k: int) -> np.ndarray:
        r, c = self.poses[k]
        cam = (p - c) @ r
        return self.distort(cam[:, :2] / cam[:, 2:3])


class AgeScorer:
    """Scorer for a RoomSequence: the errors also by track age."""

    def __init__(self, seq: RoomSequence) -> None:
        self.seq = seq
        self.points: dict[int, np.ndarray] = {}
        self.lengths: dict[int, int] = {}
        self.errors: list[tuple[int, float]] = []
        self.counts: list[int] = []

    def frame(self, ids: np.ndarray, uv: np.ndarray, k: int) -> None:
        self.counts.append(len(ids))
        new = [i for i, t in enumerate(ids) if int(t) not in self.points]
        if new:
            for i, p in zip(new, self.seq.scene_points(uv[new], k)):
                self.points[int(ids[i])] = p
        newset = set(new)
        old = [i for i in range(len(ids)) if i not in newset]
        if old:
            truth = self.seq.project(np.array([self.points[int(ids[i])] for i in old]), k)
            for i, e in zip(old, np.linalg.norm(uv[old] - truth, axis=1)):
                self.errors.append((self.lengths[int(ids[i])], float(e)))
        for t in ids:
            self.lengths[int(t)] = self.lengths.get(int(t), 0) + 1

    def summary(self, times_ms: list[float]) -> dict:
        ages = np.array([a for a, _ in self.errors])
        e = np.array([v for _, v in self.errors])
        window = e[ages <= 10]
        lengths = np.array(list(self.lengths.values()))
        inliers = e[e <= 1.0]
        return {
            "features_per_frame": float(np.mean(self.counts[1:])),
            "rms_error_px": float(np.sqrt(np.mean(inliers**2))),
            "outlier_fraction": float(np.mean(e > 1.0)),
            "rms_age_1_px": float(np.sqrt(np.mean(e[ages == 1] ** 2))),
            "rms_age_1_10_px": float(np.sqrt(np.mean(window**2))),
            "over_2px_age_1_10": float(np.mean(window > 2.0)),
            "rms_all_ages_px": float(np.sqrt(np.mean(e**2))),
            "track_length_median": float(np.median(lengths)),
            "tracks_10_frames_or_more": float(np.mean(lengths >= 10)),
            "ms_per_frame_median": float(np.median(times_ms[1:])),
            "ms_per_frame_mean": float(np.mean(times_ms[1:])),
        }


def run_room_liefuse(seq: RoomSequence, images) -> dict:
    tracker = liefuse.vision.Tracker(seq.camera, seq.width, seq.height, distortion=seq.distortion)
    scorer, times = AgeScorer(seq), []
    for k, (t_ns, image) in enumerate(images):
        rotation = None
        if k > 0:
            rotation = tuple(quat_from_matrix(seq.rotation(k)))
        start = time.perf_counter()
        tracker.track(image, t_ns, rotation)
        times.append(1e3 * (time.perf_counter() - start))
        tracks = tracker.tracks
        scorer.frame(tracks["id"], tracks["uv_px"], k)
    return scorer.summary(times)


def quat_from_matrix(r: np.ndarray) -> np.ndarray:
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return np.array([w, x, y, z])


def run_room_opencv(cv2, seq: RoomSequence, images) -> dict:
    fast = cv2.FastFeatureDetector_create(threshold=20, nonmaxSuppression=True)
    lk = dict(winSize=(11, 11), maxLevel=3, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01))
    W_, H_ = seq.width, seq.height
    scorer, times = AgeScorer(seq), []
    prev_image = None
    pts = np.zeros((0, 1, 2), np.float32)
    ids = np.zeros(0, np.int64)
    next_id = 0
    for k, (_, image) in enumerate(images):
        start = time.perf_counter()
        if prev_image is not None and len(pts):
            guess = seq.predict(pts.reshape(-1, 2).astype(np.float64), k).astype(np.float32).reshape(-1, 1, 2)
            new, status, _ = cv2.calcOpticalFlowPyrLK(prev_image, image, pts, guess, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
            back, status_back, _ = cv2.calcOpticalFlowPyrLK(image, prev_image, new, pts.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
            fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
            inside = (new[:, 0, 0] >= 0) & (new[:, 0, 1] >= 0) & (new[:, 0, 0] <= W_ - 1) & (new[:, 0, 1] <= H_ - 1)
            keep = (status[:, 0] == 1) & (status_back[:, 0] == 1) & (fb < 0.5) & inside
            pts, ids = new[keep], ids[keep]
        if len(pts) < 150:
            mask = np.full((H_, W_), 255, np.uint8)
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
        scorer.frame(ids, pts.reshape(-1, 2).astype(np.float64), k)
        prev_image = image
    return scorer.summary(times)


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
    ap.add_argument("--euroc", default=None, help="a mav0 folder written by liefuse sim-vio --render")
    args = ap.parse_args()
    if args.euroc:
        import cv2

        cv2.setNumThreads(1)
        seq = RoomSequence(args.euroc)
        images = [(t, cv2.imread(p, cv2.IMREAD_GRAYSCALE)) for t, p in seq.images[: args.frames]]
        results = {
            "liefuse, rotation prior": run_room_liefuse(seq, images),
            "OpenCV " + cv2.__version__ + ", rotation prior": run_room_opencv(cv2, seq, images),
        }
        keys = list(next(iter(results.values())).keys())
        for k in keys:
            print(f"{k:28}" + "".join(f"{r[k]:>16.4f}" for r in results.values()))
        print("columns: " + " | ".join(results))
        if args.json:
            with open(args.json, "w") as f:
                json.dump(results, f, indent=1)
        return 0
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
