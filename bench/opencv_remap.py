#!/usr/bin/env python3
"""OpenCV remap anchor for the reference job: 3840x1920 equirect YUV 4:2:0 -> 1920x1080 flat,
hfov 90, bilinear, fixed-point CV_16SC2 maps, one thread. Prints `opencv_remap_bilinear_t1 MS ms`."""
import sys
import time

import cv2
import numpy as np

frames = int(sys.argv[1]) if len(sys.argv) > 1 else 50
cv2.setNumThreads(1)


def maps(sw, sh, w, h, hfov):
    f = (w / 2) / np.tan(np.radians(hfov) / 2)
    i, j = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    x, y, z = (i - w / 2) / f, (h / 2 - j) / f, np.ones_like(i)
    n = np.sqrt(x * x + y * y + z * z)
    a = np.arctan2(x / n, z / n)
    e = np.arcsin(y / n)
    u = (a / (2 * np.pi) + 0.5) * sw - 0.5
    v = (0.5 - e / np.pi) * sh - 0.5
    return cv2.convertMaps(u.astype(np.float32), v.astype(np.float32), cv2.CV_16SC2)


rng = np.random.default_rng(1)
Y = rng.integers(0, 256, (1920, 3840), dtype=np.uint8)
U = rng.integers(0, 256, (960, 1920), dtype=np.uint8)
V = rng.integers(0, 256, (960, 1920), dtype=np.uint8)
my = maps(3840, 1920, 1920, 1080, 90)
mc = maps(1920, 960, 960, 540, 90)
for _ in range(3):
    cv2.remap(Y, my[0], my[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
t = time.perf_counter()
for _ in range(frames):
    cv2.remap(Y, my[0], my[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    cv2.remap(U, mc[0], mc[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    cv2.remap(V, mc[0], mc[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
print(f"opencv_remap_bilinear_t1 {(time.perf_counter() - t) * 1e3 / frames:.3f} ms")
