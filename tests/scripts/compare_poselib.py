#!/usr/bin/env python3
"""Time and accuracy of PoseLib's estimate_absolute_pose on problems written by semloc.

Not part of the test suite. How it was run:
    /work/venvs/geometry/bin/pip install poselib numpy
    (write /tmp/semloc_problems.txt with a small Rust program using the generator of
     benches/geometry.rs: lines "problem N OUTLIER qw qx qy qz tx ty tz", then N lines
     "x y X Y Z" with normalized image points)
    /work/venvs/geometry/bin/python tests/scripts/compare_poselib.py /tmp/semloc_problems.txt
Single thread, PINHOLE f=1000, 6 px threshold, PoseLib's default iteration bounds.
"""
import sys
import time

import numpy as np
import poselib

FOCAL = 1000.0


def read(path):
    lines = open(path).read().split("\n")
    i = 0
    while i < len(lines):
        if not lines[i].startswith("problem"):
            i += 1
            continue
        parts = lines[i].split()
        n, outliers = int(parts[1]), float(parts[2])
        truth = np.array([float(v) for v in parts[3:10]])
        rows = np.array([[float(v) for v in lines[i + 1 + k].split()] for k in range(n)])
        yield n, outliers, truth, rows[:, :2], rows[:, 2:]
        i += 1 + n


def rot_err_deg(q1, q2):
    d = abs(float(np.dot(q1, q2)))
    return np.degrees(2 * np.arccos(min(1.0, d)))


def center(q, t):
    w, x, y, z = q
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    return -r.T @ t


def main():
    camera = {"model": "PINHOLE", "width": 1280, "height": 960, "params": [FOCAL, FOCAL, 0.0, 0.0]}
    for n, outliers, truth, x, X in read(sys.argv[1]):
        px = x * FOCAL
        reps, ok, pos, rot = 20, 0, 0.0, 0.0
        t0 = time.perf_counter()
        for s in range(reps):
            pose, info = poselib.estimate_absolute_pose(
                px, X, camera, {"max_reproj_error": 6.0, "seed": s}, {})
            q = pose.q  # w, x, y, z
            pe = np.linalg.norm(center(q, pose.t) - center(truth[:4], truth[4:]))
            re = rot_err_deg(q, truth[:4])
            ok += pe < 0.1 and re < 1.0
            pos += pe
            rot += re
        dt = (time.perf_counter() - t0) * 1e3 / reps
        print(f"poselib n={n} o={outliers}: {dt:.3f} ms/estimate, success {ok}/{reps}, "
              f"mean pos err {pos / reps:.4f} m, rot {rot / reps:.4f} deg, iterations {info['iterations']}")


if __name__ == "__main__":
    main()
