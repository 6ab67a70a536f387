#!/usr/bin/env python3
"""Generate tests/fixtures/camera_models.json: reference projections and unprojections
computed by pycolmap's own camera model code, for semloc's camera model tests.

How to run (from the repository root, with a venv outside the repository):

    python3 -m venv /work/venvs/geometry
    /work/venvs/geometry/bin/pip install pycolmap==4.2.1 numpy
    /work/venvs/geometry/bin/python tests/scripts/gen_camera_fixtures.py > tests/fixtures/camera_models.json

The output is deterministic (fixed seed). For every model semloc supports it stores:
  - "unproject": [px, py, nx, ny]  pixel -> undistorted normalized coordinates (cam_from_img),
    over a grid that includes the exact image corners and edges, plus random pixels;
  - "project": [X, Y, Z, px, py]   camera-frame point -> pixel (img_from_cam), for points
    along the unprojected rays at random depths and random points in front of the camera.
Pixels pycolmap cannot unproject are stored with nx = ny = null.
"""
import json
import sys

import numpy as np
import pycolmap

# Realistic calibrations: barrel distortion typical of automotive / wide lenses, and
# fisheye lenses whose image corners stay below ~80 degrees off-axis.
CAMERAS = [
    ("SIMPLE_PINHOLE", 1024, 768, [1000.0, 512.0, 384.0]),
    ("PINHOLE", 1280, 720, [1100.0, 1050.0, 640.5, 359.5]),
    ("SIMPLE_RADIAL", 1024, 768, [1200.0, 511.3, 384.9, -0.08]),
    ("RADIAL", 1280, 960, [900.0, 640.0, 480.0, -0.12, 0.03]),
    ("OPENCV", 1280, 720, [800.0, 805.0, 641.2, 358.7, -0.28, 0.07, 0.0005, -0.0003]),
    ("FULL_OPENCV", 1280, 960,
     [700.0, 702.0, 640.0, 480.0, -0.3, 0.1, 0.001, -0.0005, -0.01, 0.05, -0.02, 0.005]),
    ("SIMPLE_RADIAL_FISHEYE", 1280, 960, [650.0, 640.0, 480.0, 0.05]),
    ("RADIAL_FISHEYE", 1280, 960, [600.0, 641.0, 479.0, 0.03, -0.005]),
    ("OPENCV_FISHEYE", 1280, 960, [620.0, 622.0, 640.0, 480.0, -0.02, 0.004, -0.001, 0.0002]),
]


def main():
    rng = np.random.default_rng(20190922)
    out = {
        "generator": "tests/scripts/gen_camera_fixtures.py",
        "pycolmap_version": pycolmap.__version__,
        "cameras": [],
    }
    for model, width, height, params in CAMERAS:
        cam = pycolmap.Camera(model=model, width=width, height=height, params=params)
        gx = np.linspace(0.0, width, 7)
        gy = np.linspace(0.0, height, 5)
        grid = np.array([[x, y] for y in gy for x in gx])
        rand = rng.uniform([0.0, 0.0], [width, height], size=(10, 2))
        pixels = np.vstack([grid, rand])
        unproject = []
        project = []
        for px in pixels:
            n = cam.cam_from_img(px)
            if n is None or not np.all(np.isfinite(n)):
                unproject.append([float(px[0]), float(px[1]), None, None])
                continue
            n = np.asarray(n, dtype=float).reshape(2)
            unproject.append([float(px[0]), float(px[1]), float(n[0]), float(n[1])])
            depth = rng.uniform(0.5, 80.0)
            p = np.array([n[0], n[1], 1.0]) * depth
            q = cam.img_from_cam(p)
            if q is not None:
                q = np.asarray(q, dtype=float).reshape(2)
                project.append([float(p[0]), float(p[1]), float(p[2]), float(q[0]), float(q[1])])
        for _ in range(8):
            p = np.array([rng.uniform(-1.0, 1.0), rng.uniform(-0.7, 0.7), 1.0]) * rng.uniform(1.0, 50.0)
            q = cam.img_from_cam(p)
            if q is not None:
                q = np.asarray(q, dtype=float).reshape(2)
                project.append([float(p[0]), float(p[1]), float(p[2]), float(q[0]), float(q[1])])
        out["cameras"].append({
            "model": model, "width": width, "height": height, "params": params,
            "unproject": unproject, "project": project,
        })
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
