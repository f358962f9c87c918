"""Reference projections of pacer's camera model by OpenCV (an implementation we did not
write), for the tests of crates/pacer-world/src/camera.

usage: python tools/reference/opencv_camera.py < request.json > answer.json
(needs `pip install opencv-python-headless numpy`; .ci/run makes that venv).

The request holds cameras, each with its camera_matrix K (9 values), distortion_model,
distortion_coefficients, the mount (translation in base_link, roll/pitch/yaw of the camera
body frame: x along the optical axis, y left, z up; R = Rz(yaw) Ry(pitch) Rx(roll)),
base_link points to project and pixels to undistort. The answer gives, per camera, the
pixels of the points (cv2.projectPoints or cv2.fisheye.projectPoints, with the extrinsics as
rvec/tvec) and the normalised undistorted coordinates of the pixels (cv2.undistortPoints or
cv2.fisheye.undistortPoints, iterated to convergence; OpenCV 4.6 or later).
"""

import json
import sys

import cv2
import numpy as np


def rot_rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


# Optical axes (x right, y down, z forward) in the body frame (x forward, y left, z up).
BODY_FROM_OPT = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)


def answer(cam):
    K = np.array(cam["K"], dtype=float).reshape(3, 3)
    D = np.array(cam["D"], dtype=float)
    r_base_from_opt = rot_rpy(*cam["rpy"]) @ BODY_FROM_OPT
    t = np.array(cam["translation"], dtype=float)
    r_opt_from_base = r_base_from_opt.T
    rvec, _ = cv2.Rodrigues(r_opt_from_base)
    tvec = -r_opt_from_base @ t
    pts = np.array(cam["points"], dtype=float).reshape(-1, 1, 3)
    pix = np.array(cam["pixels"], dtype=float).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    if cam["model"] == "equidistant":
        proj, _ = cv2.fisheye.projectPoints(pts, rvec, tvec.reshape(3, 1), K, D)
        und = cv2.fisheye.undistortPoints(pix, K, D, criteria=crit)
    else:
        proj, _ = cv2.projectPoints(pts, rvec, tvec, K, D)
        und = cv2.undistortPoints(pix, K, D, None, None, None, crit)
    return {"projected": proj.reshape(-1, 2).tolist(), "undistorted": und.reshape(-1, 2).tolist()}


def main():
    req = json.load(sys.stdin)
    json.dump({"cameras": [answer(c) for c in req["cameras"]]}, sys.stdout)


if __name__ == "__main__":
    main()
