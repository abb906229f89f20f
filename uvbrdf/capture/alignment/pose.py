r"""Homographies, camera poses and calibration from the boards (Hui et al. 2017, Sec. 4).

The plane-to-image homography on all board corners (Hartley & Zisserman 2004, Sec. 4.1,
:func:`fit_homography`); the camera pose :math:`X_c = R X_w + t` by PnP (planar IPPE start,
Collins & Bartoli 2014, then Levenberg-Marquardt, :func:`estimate_pose`); self-calibration of the
intrinsics from all views (Zhang 2000, :func:`calibrate_from_views`); projection of world points
into a photo (:func:`project_points`).  The simulator's own camera poses live here too
(:class:`Poses`, :func:`look_at`, :func:`project_with_depth`).

Conventions: OpenCV camera frame (x right, y down, z forward), camera centre
:math:`C = -R^\top t`; image pixel centres at integer coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.files.capture_io import (
    CameraModel,
)
from uvbrdf.errors import UvbrdfError

__all__ = [
    "fit_homography",
    "Pose",
    "project_points",
    "estimate_pose",
    "pose_errors",
    "calibrate_from_views",
    "Poses",
    "look_at",
    "project_with_depth",
]


def apply_homography(H: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Points ``xy`` (N, 2) mapped by the 3 x 3 homography ``H`` (Hartley & Zisserman, Eq. 2.1).

    Examples
    --------
    >>> apply_homography(np.diag([2.0, 3.0, 1.0]), np.array([[1.0, 1.0]])).tolist()
    [[2.0, 3.0]]
    """
    p = np.c_[xy, np.ones(len(xy))] @ H.T
    return p[:, :2] / p[:, 2:3]


# -- homography, pose, calibration -------------------------------------------------------------
def fit_homography(
    world_xy: ArrayLike, image_points: ArrayLike
) -> tuple[NDArray[np.float64], float]:
    """Least-squares plane-to-image homography (DLT + LM, ``cv2.findHomography``) and its RMS.

    Hartley & Zisserman (2004), Sec. 4.1-4.2.

    Returns
    -------
    H : (3, 3), mapping world (x, y, 1) to image (u, v, 1); rms : float, pixels.

    Examples
    --------
    >>> H0 = np.array([[800., 30, 320], [-20, -790, 240], [0.1, 0.2, 1]])
    >>> xy = np.random.default_rng(1).uniform(-0.1, 0.1, (20, 2))
    >>> uv = apply_homography(H0, xy)
    >>> H, rms = fit_homography(xy, uv)
    >>> bool(rms < 1e-4), bool(np.allclose(H / H[2, 2], H0, atol=1e-5))
    (True, True)
    """
    import cv2

    xy = np.asarray(world_xy, dtype=np.float64)[:, :2]
    uv = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 4 or len(xy) != len(uv):
        raise UvbrdfError(f"fit_homography: need >= 4 matching points, got {len(xy)}, {len(uv)}")
    H, _ = cv2.findHomography(xy, uv, 0)
    if H is None:
        raise UvbrdfError("fit_homography: degenerate point configuration")
    H = H / H[2, 2]
    rms = float(np.sqrt(np.mean(np.sum((apply_homography(H, xy) - uv) ** 2, axis=1))))
    return H, rms


@dataclass
class Pose:
    """A camera pose: :math:`X_c = R X_w + t` (OpenCV), with the reprojection RMS (pixels)."""

    R: NDArray[np.float64]
    t: NDArray[np.float64]
    rms: float = 0.0

    @property
    def centre(self) -> NDArray[np.float64]:
        """Camera centre :math:`C = -R^\\top t` in the world frame (metres)."""
        return -self.R.T @ self.t

    @property
    def rvec(self) -> NDArray[np.float64]:
        import cv2

        return cast(NDArray[np.float64], cv2.Rodrigues(self.R)[0].ravel())

    @property
    def optical_axis(self) -> NDArray[np.float64]:
        """The camera's forward axis (+z of the camera) in the world frame."""
        return self.R.T @ np.array([0.0, 0.0, 1.0])

    def to_world(self, offset_cam: ArrayLike) -> NDArray[np.float64]:
        """A point given in the camera frame, in world coordinates (:math:`C + R^\\top o`)."""
        return self.centre + self.R.T @ np.asarray(offset_cam, dtype=np.float64)


def project_points(
    world: ArrayLike, pose: Pose, K: ArrayLike, dist: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Project world points (N, 3) to pixels (N, 2) with distortion (``cv2.projectPoints``).

    Examples
    --------
    >>> K = np.array([[500., 0, 320], [0, 500, 240], [0, 0, 1]])
    >>> p = Pose(np.diag([1., -1, -1]), np.array([0, 0, 0.5]))   # 0.5 m above, looking down
    >>> project_points([[0.1, 0, 0]], p, K).round(3).tolist()
    [[420.0, 240.0]]
    """
    import cv2

    w = np.asarray(world, dtype=np.float64).reshape(-1, 3)
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    uv, _ = cv2.projectPoints(w, pose.rvec, pose.t.astype(np.float64),
                              np.asarray(K, dtype=np.float64), d)
    return cast(NDArray[np.float64], uv.reshape(-1, 2))


def estimate_pose(
    object_points: ArrayLike, image_points: ArrayLike, K: ArrayLike,
    dist: ArrayLike | None = None,
) -> Pose:
    """Camera pose from planar correspondences: IPPE (Collins & Bartoli 2014) + LM refinement.

    Parameters
    ----------
    object_points : (N, 3) world points on z = 0
    image_points : (N, 2) pixels
    K : (3, 3); dist : OpenCV distortion coefficients or None

    Examples
    --------
    >>> K = np.array([[500., 0, 320], [0, 500, 240], [0, 0, 1]])
    >>> true = Pose(np.diag([1., -1, -1]), np.array([0.01, 0.02, 0.4]))
    >>> X = np.c_[np.random.default_rng(0).uniform(-0.1, 0.1, (30, 2)), np.zeros(30)]
    >>> est = estimate_pose(X, project_points(X, true, K), K)
    >>> bool(np.allclose(est.centre, true.centre, atol=1e-9)), est.rms < 1e-6
    (True, True)
    """
    import cv2

    X = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    uv = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    if len(X) < 4 or len(X) != len(uv):
        raise UvbrdfError(f"estimate_pose: need >= 4 matching points, got {len(X)}, {len(uv)}")
    Km = np.asarray(K, dtype=np.float64)
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    planar = np.allclose(X[:, 2], 0.0)
    flag = cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_ITERATIVE
    ok, rvec, tvec = cv2.solvePnP(X, uv, Km, d, flags=flag)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(X, uv, Km, d, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise UvbrdfError("estimate_pose: PnP failed (degenerate correspondences)")
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-12)
    rvec, tvec = cv2.solvePnPRefineLM(X, uv, Km, d, rvec, tvec, crit)
    R = cv2.Rodrigues(rvec)[0]
    pose = Pose(cast(NDArray[np.float64], R), tvec.ravel().astype(np.float64))
    err = project_points(X, pose, Km, d) - uv
    pose.rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    return pose


def pose_errors(est: Pose, true: Pose) -> tuple[float, float]:
    """Camera-centre distance (metres) and rotation angle between two poses (radians).

    Examples
    --------
    >>> import cv2
    >>> a = Pose(np.eye(3), np.zeros(3))
    >>> b = Pose(cv2.Rodrigues(np.array([0, 0, 0.01]))[0], np.array([0, 0, 0.001]))
    >>> [round(v, 6) for v in pose_errors(a, b)]
    [0.001, 0.01]
    """
    dc = float(np.linalg.norm(est.centre - true.centre))
    dR = est.R @ true.R.T
    ang = float(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0)))
    return dc, ang


def calibrate_from_views(
    object_points: Sequence[NDArray[np.float64]],
    image_points: Sequence[NDArray[np.float64]],
    image_size: tuple[int, int],
    K_guess: ArrayLike | None = None,
) -> tuple[CameraModel, float]:
    """Self-calibrate intrinsics from board correspondences of several views (Zhang 2000).

    ``cv2.calibrateCamera`` with k1, k2 (and p1, p2) distortion, k3 fixed at 0.

    Parameters
    ----------
    object_points, image_points : per view (N_i, 3) and (N_i, 2)
    image_size : (width, height)
    K_guess : optional initial intrinsics (e.g. from EXIF)

    Returns
    -------
    (CameraModel, rms reprojection error in pixels)

    Examples
    --------
    >>> K = np.array([[600., 0, 319.5], [0, 600, 239.5], [0, 0, 1]])
    >>> X = np.c_[np.mgrid[0:7, 0:5].reshape(2, -1).T * 0.02 - 0.06, np.zeros(35)]
    >>> import cv2
    >>> views = [Pose(cv2.Rodrigues(np.array([np.pi + a, b, 0.1]))[0], np.array([0, 0, 0.4]))
    ...          for a, b in [(0.3, 0), (-0.3, 0.1), (0, 0.35), (0.2, -0.3)]]
    >>> uvs = [project_points(X, v, K) for v in views]
    >>> cam, rms = calibrate_from_views([X] * 4, uvs, (640, 480))
    >>> bool(abs(cam.K[0, 0] - 600) < 0.5), rms < 1e-3
    (True, True)
    """
    import cv2

    if len(object_points) < 3:
        raise UvbrdfError(
            f"self-calibration needs board detections in >= 3 photos, got {len(object_points)}; "
            "give the intrinsics in capture.json 'camera'"
        )
    obj = [np.asarray(o, dtype=np.float32).reshape(-1, 3) for o in object_points]
    img = [np.asarray(i, dtype=np.float32).reshape(-1, 1, 2) for i in image_points]
    w, h = image_size
    flags = cv2.CALIB_FIX_K3
    if K_guess is not None:
        K0 = np.asarray(K_guess, dtype=np.float64).copy()
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    else:
        K0 = None
    rms, K, dist, _r, _t = cv2.calibrateCamera(obj, img, (int(w), int(h)), K0, None, flags=flags)
    return CameraModel(cast(NDArray[np.float64], K), cast(NDArray[np.float64], dist.ravel()[:5]),
                       w, h), float(rms)


# -- the simulator's camera poses ---------------------------------------------------------------
def look_at(camera_position: ArrayLike, target: ArrayLike, roll: float = 0.0) -> NDArray:
    """World-to-camera rotation (OpenCV frame) of a camera at ``camera_position`` looking at
    ``target``, with the image's down direction towards world -y before ``roll`` (radians,
    about the optical axis, positive turning the image's x axis towards its y axis).

    Examples
    --------
    >>> R = look_at([0, 0, 1.0], [0, 0, 0])
    >>> R.round(12).tolist() == [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    True
    """
    c = np.asarray(camera_position, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - c
    nz = np.linalg.norm(z)
    if not nz > 0:
        raise UvbrdfError("look_at: camera position equals the target")
    z = z / nz
    down = np.array([0.0, -1.0, 0.0])
    y = down - np.dot(down, z) * z
    if np.linalg.norm(y) < 1e-9:
        y = np.array([1.0, 0.0, 0.0]) - z[0] * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    cr, sr = np.cos(roll), np.sin(roll)
    x, y = cr * x + sr * y, -sr * x + cr * y
    return np.stack([x, y, z])


@dataclass
class Poses:
    """Camera poses: ``rotations`` (Q, 3, 3) world to camera, ``translations`` (Q, 3) with
    :math:`\\mathbf x_c = R\\mathbf x + \\mathbf t`, ``centres`` (Q, 3) :math:`= -R^\\top t`,
    and the look-at points (Q, 3)."""

    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    centres: NDArray[np.float64]
    look_points: NDArray[np.float64]

    def __len__(self) -> int:
        return int(len(self.centres))

    @property
    def optical_axes(self) -> NDArray[np.float64]:
        """(Q, 3) unit optical axes in the world frame (third rows of the rotations)."""
        return self.rotations[:, 2, :].copy()


def project_with_depth(camera: CameraModel, R: ArrayLike, t: ArrayLike,
                   points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pixel coordinates (N, 2) (with the camera's distortion) and depths (N,) of world points.

    Examples
    --------
    >>> from uvbrdf.capture.simulator.hand_held import phone_camera
    >>> cam = phone_camera()
    >>> R = look_at([0, 0, 0.3], [0, 0, 0]); t = -R @ [0, 0, 0.3]
    >>> uv, z = project_with_depth(cam, R, t, [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    >>> uv.round(6).tolist(), z.round(6).tolist()
    ([[319.5, 239.5], [338.166667, 239.5]], [0.3, 0.3])
    """
    import cv2

    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).ravel()
    depth = p @ R[2] + t[2]
    if not np.any(camera.dist):
        pc = p @ R.T + t
        with np.errstate(divide="ignore", invalid="ignore"):
            u = camera.K[0, 0] * pc[:, 0] / pc[:, 2] + camera.K[0, 2]
            v = camera.K[1, 1] * pc[:, 1] / pc[:, 2] + camera.K[1, 2]
        return np.stack([u, v], -1), depth
    rvec, _ = cv2.Rodrigues(R)
    uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), rvec, t, camera.K, camera.dist)
    return cast(NDArray[np.float64], uv.reshape(-1, 2)), depth
