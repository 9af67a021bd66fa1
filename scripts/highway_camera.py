#!/usr/bin/env python3
"""The highway camera of the validation matrix (Z-H-XU/Benchmark-Visibility), derived once from
the road's markings: writes fixtures/highway/camera.json.

usage: highway_camera.py FRAME OUT.json   (FRAME: VideoFrame/Data20200202/2020-02-02-11-42.jpg,
a clear frame; needs numpy, scipy and PIL)

The benchmark has no calibration photos and no GIS. The camera is a pinhole (no distortion,
principal point at the image centre, square pixels) looking along a flat road: focal length f,
pitch and roll, the road's direction ψ from the camera's heading, the camera's height h above the
road and its lateral distance to the nearest line are fitted by least squares to
- the three lines of a two-lane carriageway (the shoulder line, the dashed lane line and the line
  by the median barrier), 3.75 m apart (the Chinese expressway lane), parallel to the road;
- the ends of four dashes of the lane line: 6 m dashes with 9 m gaps (GB 5768).
The lines' pixels are found as the brightest pixel near a hand-placed guide line, on columns
40 px apart; the dashes' ends where the lane line's brightness crosses 20 grey levels above its
surroundings. The world frame is local: the camera heading north, at (500 000, 3 000 000) in
EPSG:32650, the road at height 0 (the flat DTM that scripts/validate writes around it).
"""
import json
import sys

import numpy as np
from PIL import Image
from scipy.optimize import least_squares

LANE_M, DASH_M, GAP_M = 3.75, 6.0, 9.0
# Guide lines (two pixels each, full resolution) for the three lines, from a look at the frame.
GUIDES = {
    "shoulder": ((934.5, 985.1), (1471.0, 573.9)),
    "lane": ((769.6, 703.6), (1411.5, 497.0)),
    "barrier": ((0.0, 750.9), (1429.2, 467.2)),
}


def line_pixels(image, guide, step=40, half=14, min_contrast=25):
    (x0, y0), (x1, y1) = guide
    points = []
    for x in np.arange(max(0, x0), min(image.shape[1] - 1, x1), step):
        y = y0 + (y1 - y0) * (x - x0) / (x1 - x0)
        ys = np.arange(int(y) - half, int(y) + half + 1)
        ys = ys[(ys >= 0) & (ys < image.shape[0])]
        column = image[ys, int(x)] - np.median(image[ys, int(x)])
        if column.max() > min_contrast:
            points.append((x, ys[np.argmax(column)]))
    return np.array(points, float)


def dash_ends(image, line, min_contrast=20):
    slope, offset = np.polyfit(line[:, 0], line[:, 1], 1)
    xs = np.arange(int(line[0, 0]) - 10, image.shape[1])
    on = []
    for x in xs:
        y = int(slope * x + offset)
        on.append(image[y - 6:y + 7, x].max() - np.median(image[y - 20:y + 21, x]) > min_contrast)
    ends, start = [], None
    for x, lit in zip(xs, on):
        if lit and start is None:
            start = x
        if not lit and start is not None:
            if x - start > 3:
                ends += [start, x - 1]
            start = None
    ends = np.array(ends[:8], float)
    return np.stack([ends, slope * ends + offset], 1)


def world_to_camera(pitch, roll):
    # Camera x right, y down, z forward; world x east, y north (the heading), z up.
    base = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
    cp, sp = np.cos(pitch), np.sin(pitch)
    tilt = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    cr, sr = np.cos(roll), np.sin(roll)
    spin = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return spin @ tilt @ base


def main():
    frame, out = sys.argv[1], sys.argv[2]
    image = np.asarray(Image.open(frame).convert("L")).astype(float)
    height_px, width_px = image.shape
    cx, cy = (width_px - 1) / 2, (height_px - 1) / 2
    lines = {name: line_pixels(image, guide) for name, guide in GUIDES.items()}
    dashes = dash_ends(image, lines["lane"])
    # Along the road from the first dash's near end: each dash's two ends, a period apart.
    along = np.array([k * (DASH_M + GAP_M) + e for k in range(4) for e in (0.0, DASH_M)])[: len(dashes)]

    def project(points, f, pitch, roll, h):
        q = (world_to_camera(pitch, roll) @ (points - [0, 0, h]).T).T
        return np.stack([cx + f * q[:, 0] / q[:, 2], cy + f * q[:, 1] / q[:, 2]], 1)

    def ground(lateral, s, psi):
        road = np.array([np.sin(psi), np.cos(psi), 0])
        left = np.array([-np.cos(psi), np.sin(psi), 0])
        return lateral[:, None] * left + s[:, None] * road

    def residuals(p):
        f, pitch, psi, h, near, roll, s0 = p
        out = []
        for k, name in enumerate(("shoulder", "lane", "barrier")):
            a, b = project(ground(np.full(2, near + k * LANE_M), np.array([30.0, 300.0]), psi), f, pitch, roll, h)
            d = b - a
            obs = lines[name]
            out.append(((obs[:, 0] - a[0]) * d[1] - (obs[:, 1] - a[1]) * d[0]) / np.hypot(*d))
        out.append((project(ground(np.full(len(along), near + LANE_M), s0 + along, psi), f, pitch, roll, h) - dashes).ravel())
        return np.concatenate(out)

    best = None
    for f0 in (800, 1200, 1800, 2500):
        for psi0 in (0.3, 0.6, 0.9):
            fit = least_squares(residuals, [f0, 0.1, psi0, 8, 4, 0.0, 20],
                                bounds=([200, -0.5, -1.5, 1, 0, -0.3, 1], [6000, 0.8, 1.5, 60, 40, 0.3, 400]))
            if best is None or fit.cost < best.cost:
                best = fit
    f, pitch, psi, h, near, roll, s0 = best.x
    rms = float(np.sqrt(np.mean(best.fun ** 2)))
    sigma = np.sqrt(np.diag(np.linalg.inv(best.jac.T @ best.jac) * np.mean(best.fun ** 2)))
    camera = {
        "image_size": [width_px, height_px],
        "camera_matrix": [[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]],
        "dist_coeffs": [0.0, 0.0, 0.0, 0.0, 0.0],
        "pose": {
            "crs": "EPSG:32650",
            "vertical_reference": "local: the road surface is height 0",
            "position": [500000.0, 3000000.0, h],
            "rotation_world_to_camera": world_to_camera(pitch, roll).tolist(),
        },
        "calibration": {
            "method": "scripts/highway_camera.py: lane lines 3.75 m apart and 6 m / 9 m dashes",
            "frame": frame.split("PublishedData/")[-1],
            "rms_px": rms,
            "road_direction_from_heading_deg": float(np.degrees(psi)),
            "sigma": {"focal_px": float(sigma[0]), "pitch_deg": float(np.degrees(sigma[1])),
                      "roll_deg": float(np.degrees(sigma[5])), "height_m": float(sigma[3])},
        },
    }
    with open(out, "w", encoding="utf-8") as fh:
        json.dump(camera, fh, indent=2)
        fh.write("\n")
    print(f"f {f:.0f} ± {sigma[0]:.0f} px, pitch {np.degrees(pitch):.2f}°, roll {np.degrees(roll):.2f}°, "
          f"height {h:.2f} ± {sigma[3]:.2f} m, road {np.degrees(psi):.1f}° right of the heading, "
          f"rms {rms:.2f} px over {len(best.fun)} residuals -> {out}")


if __name__ == "__main__":
    main()
