"""Virtual cameras: the seed's simulations (model.md section 7) and synthetic images.

A :class:`VirtualCamera` is a true camera -- intrinsics, any registered lens
model as the truth, poses world-to-camera -- looking at a planar target. It
projects the target exactly (optionally with Gaussian noise) into
:class:`~calib.targets.views.View` s, so calibration can be checked against the
truth (:mod:`calib.trials` repeats that over noise draws and tabulates every
model's fitted parameters, RMS and f(r) error); :func:`wide_angle_camera` is an
OpenCV fisheye camera of 140-180 degrees, :func:`ray_error` how far a fit's
rays are from its truth's; :func:`straight_lines`
measures how straight a grid of lines stays after distortion by the truth and
undistortion by a fit; :func:`render_chessboards` draws the raw images a
virtual camera sees of a chessboard, so the whole image pipeline runs without
real data.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from calib.camera import FloatArray, Intrinsics, pixel_grid
from calib.checks.diff import fit_rotation
from calib.errors import InvalidParameterError
from calib.models import LensModel, make_model
from calib.points import rotation_matrix
from calib.targets.base import Target
from calib.targets.chessboard import ChessboardTarget
from calib.targets.views import View


def rotation_zyz(a: float, b: float, c: float) -> FloatArray:
    """``R = Rz(a) Ry(b) Rz(c)`` (ZYZ Euler angles in radians, model.md section 7)."""

    def rz(t: float) -> FloatArray:
        return np.array(
            [[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0], [0, 0, 1]]
        )

    cb, sb = math.cos(b), math.sin(b)
    ry: FloatArray = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    return rz(a) @ ry @ rz(c)


def target_grid(points_per_side: int = 16, size: float = 20.0) -> FloatArray:
    """A square planar target ``(n^2, 3)``: an n x n grid spanning ``[0, size]^2``, Z = 0.

    The seed does not state its layout; 256 points on about 20 x 20 units,
    placed so the poses of model.md section 7 look at it, is the reading here.
    """
    g = np.linspace(0.0, size, points_per_side)
    X, Y = np.meshgrid(g, g)
    return np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)


@dataclass(frozen=True)
class VirtualCamera:
    """A true camera and target.

    Attributes:
        intrinsics: true camera matrix.
        model: the true lens model.
        rvecs, tvecs: ``(V, 3)`` poses camera-from-target (``X_c = R X + t``).
        object_points: ``(N, 3)`` target points, Z = 0.
        image_size: ``(width, height)``.
        noise: standard deviation of the pixel noise of the experiment (px).
    """

    intrinsics: Intrinsics
    model: LensModel
    rvecs: FloatArray
    tvecs: FloatArray
    object_points: FloatArray
    image_size: tuple[int, int]
    noise: float = 0.0
    name: str = "virtual"

    def project(self) -> list[FloatArray]:
        """Exact pixels ``(N, 2)`` of the target in every view.

        Through the lens's rays (:meth:`calib.models.LensModel.distort_rays`), so
        a wide-angle truth projects every point of its field, 90 degrees off the
        axis and beyond too; a point outside the valid field is NaN.
        """
        out = []
        for r, t in zip(self.rvecs, self.tvecs, strict=True):
            cam = self.object_points @ rotation_matrix(r).T + np.asarray(t, dtype=np.float64)
            xy_d, _ = self.model.distort_rays(cam)
            out.append(self.intrinsics.pixels_from_normalized(xy_d))
        return out

    def views(self, noise: float = 0.0, rng: np.random.Generator | None = None) -> list[View]:
        """The views, with zero-mean Gaussian noise of std ``noise`` px per coordinate.

        Raises:
            InvalidParameterError: ``noise > 0`` without a random generator.
        """
        if noise < 0 or (noise > 0 and rng is None):
            raise InvalidParameterError("noise must be >= 0 and needs a random generator rng")
        out = []
        for i, uv in enumerate(self.project()):
            if noise > 0 and rng is not None:
                uv = uv + rng.normal(0.0, noise, uv.shape)
            out.append(View(f"view{i + 1}", self.object_points, uv))
        return out


# Poses of model.md section 7: (theta_a, theta_b, theta_c, tx, ty, tz).
_Pose = tuple[float, float, float, float, float, float]
_CAMERA1_POSES: tuple[_Pose, ...] = (
    (-0.1, 0.1, 0.2, -10, -10, 25),
    (0.2, 0.5236, 0.1, -10, -10, 28),
    (0.1, -0.3927, 0.01, -10, -10, 28),
    (0.4488, 0.3142, -0.21, -10, -10, 30),
    (-0.2094, 0.1, 0.1, -10, -10, 28),
)
_CAMERA2_POSES: tuple[_Pose, ...] = (
    (-1.89, 2.83, -1.95, 12.16, -12.64, -31.90),
    (-1.26, 2.94, -1.29, 10.39, -16.31, -33.44),
    (-1.51, 2.78, -1.53, 13.03, -12.09, -24.50),
    (-1.46, 2.81, -1.47, 12.88, -13.07, -27.26),
    (-0.80, 2.59, -0.74, 11.16, -11.69, -23.99),
)


def virtual_camera(number: int, truth: LensModel | None = None) -> VirtualCamera:
    """Camera 1 or 2 of model.md section 7.

    Camera 1: A = [[200, 0.5, 110], [0, 200, 110], [0, 0, 1]], r2r4 (-0.22, 0.19),
    noise 0.5 px. Camera 2: A = [[260, -0.2741, 140.0581], [0, 255.1489,
    113.1727], [0, 0, 1]], r2r4 (-0.3554, 0.1633), noise 0.25 px; its poses put
    the target at negative Z_c, and since projection is unchanged when all
    camera coordinates are negated, ``X_c <- -X_c``: on the plane Z = 0 that is
    the proper rotation ``R diag(-1, -1, 1)`` with translation ``-t``. The
    target is :func:`target_grid` (256 points on [0, 20]^2); the image sizes
    (224 x 256 and 288 x 240) are the smallest multiples of 16 holding every
    projected point.

    Args:
        number: 1 or 2.
        truth: another true lens model instead of the seed's r2r4.

    Raises:
        InvalidParameterError: not 1 or 2.
    """
    if number == 1:
        K = Intrinsics(200.0, 0.5, 200.0, 110.0, 110.0)
        default = make_model("r2r4", {"k1": -0.22, "k2": 0.19})
        poses, flip, size, noise = _CAMERA1_POSES, False, (224, 256), 0.5
    elif number == 2:
        K = Intrinsics(260.0, -0.2741, 255.1489, 140.0581, 113.1727)
        default = make_model("r2r4", {"k1": -0.3554, "k2": 0.1633})
        poses, flip, size, noise = _CAMERA2_POSES, True, (288, 240), 0.25
    else:
        raise InvalidParameterError(f"virtual camera must be 1 or 2, got {number!r}")
    rvecs, tvecs = [], []
    for a, b, c, *t in poses:
        R = rotation_zyz(a, b, c)
        tv = np.array(t, dtype=np.float64)
        if flip:
            R, tv = R @ np.diag([-1.0, -1.0, 1.0]), -tv
        rvecs.append(cv2.Rodrigues(R)[0].ravel())
        tvecs.append(tv)
    return VirtualCamera(
        K,
        truth or default,
        np.array(rvecs),
        np.array(tvecs),
        target_grid(),
        size,
        noise,
        f"camera {number}",
    )


def chessboard_camera(
    truth: LensModel,
    pattern: tuple[int, int] = (9, 6),
    square_size: float = 25.0,
    image_size: tuple[int, int] = (640, 480),
    focal: float = 560.0,
    views: int = 8,
    fill: float = 0.55,
) -> VirtualCamera:
    """:func:`target_camera` looking at a chessboard (``pattern`` = inner corners)."""
    return target_camera(
        truth, ChessboardTarget(pattern, square_size), image_size, focal, views, fill
    )


def target_camera(
    truth: LensModel,
    target: Target,
    image_size: tuple[int, int] = (640, 480),
    focal: float = 560.0,
    views: int = 8,
    fill: float | Sequence[float] = 0.55,
    spread: float = 0.18,
) -> VirtualCamera:
    """A virtual camera looking at a target from ``views`` tilted poses.

    The target's centre sits on rays spread over the image (``spread`` of its
    size off the centre), at the distance where the target spans about ``fill``
    of the image width or height (its points' extent plus a square each side,
    whichever side is tighter), tilted by
    20-35 deg about alternating axes; the poses are deterministic. A ``fill``
    above 1 puts part of the target outside the image (a view only a partial
    target like ChArUco can use).

    Args:
        truth: the true lens model.
        target: the target; its object points become the camera's.
        image_size: ``(width, height)``.
        focal: focal length in pixels (no skew, principal point at the centre).
        views: number of poses (>= 3).
        fill: fraction of the image width the target spans, one for all views or one per view.
        spread: how far off the image centre the target's centre lies (fraction of the size).

    Raises:
        InvalidParameterError: fewer than 3 views, or not one fill per view.
    """
    if views < 3:
        raise InvalidParameterError(f"need at least 3 views, got {views}")
    fills = [float(fill)] * views if isinstance(fill, int | float) else [float(f) for f in fill]
    if len(fills) != views or not all(f > 0 for f in fills):
        raise InvalidParameterError(f"fill must be > 0, one value or one per view, got {fill!r}")
    w, h = image_size
    K = Intrinsics(focal, 0.0, focal, (w - 1) / 2.0, (h - 1) / 2.0)
    obj = target.object_points()
    centre = (obj.min(axis=0) + obj.max(axis=0)) / 2.0
    # The target's extent (points plus a square each side) relative to the image's.
    extent = max(
        (float(np.ptp(obj[:, 0])) + 2.0 * target.square_size) / w,
        (float(np.ptp(obj[:, 1])) + 2.0 * target.square_size) / h,
    )
    rvecs, tvecs = [], []
    for i in range(views):
        depth = focal * extent / fills[i]
        angle = 2.0 * math.pi * i / views
        tilt = math.radians(20.0 + 15.0 * ((i * 7) % 4) / 3.0)
        axis = np.array([math.cos(angle + 0.5), math.sin(angle + 0.5), 0.0])
        R = cv2.Rodrigues(axis * tilt)[0] @ rotation_zyz(0.0, 0.0, 0.15 * math.sin(3 * angle))
        offset = spread * np.array([w * math.cos(angle), h * math.sin(angle)]) / focal * depth
        t = np.array([offset[0], offset[1], depth]) - R @ centre
        rvecs.append(cv2.Rodrigues(R)[0].ravel())
        tvecs.append(t)
    return VirtualCamera(K, truth, np.array(rvecs), np.array(tvecs), obj, (w, h), 0.0, target.kind)


#: The OpenCV fisheye (``kannala-brandt``) lens of :func:`wide_angle_camera`: nearly
#: equidistant, a little compressed towards the rim, as 2-3 mm machine-vision lenses are.
WIDE_ANGLE_TRUTH = {"k1": -0.02, "k2": 0.003, "k3": -0.0005, "k4": 0.00002}

#: Where :func:`wide_angle_camera` aims its boards: ``(u, v, tilt, size)``, the aimed
#: pixel as fractions of the half width and half height from the image centre (so
#: ``(±1, ±1)`` are the image's corners), the tilt in degrees and a scale of the
#: angle the board spans. One board near the centre, a ring half way out, smaller
#: (farther) boards into the four image corners and towards the four edges, each
#: tilted about an axis across its line of sight.
_WIDE_AIMS: tuple[tuple[float, float, float, float], ...] = (
    (0.0, 0.0, 40.0, 1.0),
    *((0.45 * su, 0.45 * sv, 40.0, 1.0) for su, sv in ((1, 1), (-1, 1), (-1, -1), (1, -1))),
    *((0.95 * su, 0.95 * sv, 40.0, 0.7) for su, sv in ((1, 1), (-1, 1), (-1, -1), (1, -1))),
    *((0.9 * su, 0.9 * sv, 40.0, 0.8) for su, sv in ((1, 0), (0, 1), (-1, 0), (0, -1))),
)


def wide_angle_camera(
    field_deg: float = 160.0,
    truth: LensModel | None = None,
    pattern: tuple[int, int] = (11, 8),
    square_size: float = 25.0,
    image_size: tuple[int, int] = (1024, 768),
    board_half_angle_deg: float = 18.0,
    margin_px: float = 6.0,
) -> VirtualCamera:
    """A wide-angle virtual camera: an OpenCV fisheye lens over ``field_deg`` of image diagonal.

    The focal length is the one that puts the image's corner pixel at
    ``field_deg / 2`` off the axis through the truth (no skew, principal point at
    the centre). A chessboard (``pattern`` inner corners) is seen from the
    13 poses of :data:`_WIDE_AIMS`: its centre on the ray of a pixel part way to an
    image corner or edge, facing the camera across that ray and tilted by 40
    degrees, at the distance where it spans about ``2 board_half_angle_deg`` of the
    field. A board whose corners would leave the image (``margin_px`` inside the
    border) is moved back towards the centre until they all lie inside it, so every
    view is a whole board a detector finds, and the outer boards reach the outer field.

    Args:
        field_deg: the diagonal field of view (degrees, below 360 and within the
            truth's valid angle).
        truth: the true lens (default the ``kannala-brandt`` lens :data:`WIDE_ANGLE_TRUTH`).
        pattern: inner corners ``(columns, rows)``.
        square_size: the board's square (mm).
        image_size: ``(width, height)``.
        board_half_angle_deg: half the angle a board spans seen from the camera.
        margin_px: how far inside the image border every corner stays.

    Raises:
        InvalidParameterError: a field the truth does not reach.
    """
    lens = truth or make_model("kannala-brandt", WIDE_ANGLE_TRUTH)
    half = math.radians(field_deg) / 2.0
    if not (0.0 < half < lens.valid_angle()):
        raise InvalidParameterError(
            f"field_deg must be positive and within the lens's valid field "
            f"({2 * math.degrees(lens.valid_angle()):.1f} deg), got {field_deg!r}"
        )
    w, h = image_size
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    r_corner = float(np.hypot(*c))  # the corner pixel's distance from the centre
    xy_d, _ = lens.distort_rays(np.array([math.sin(half), 0.0, math.cos(half)]))
    focal = r_corner / float(xy_d[0])
    K = Intrinsics(focal, 0.0, focal, float(c[0]), float(c[1]))
    target = ChessboardTarget(pattern, square_size)
    obj = target.object_points()
    centre = (obj.min(axis=0) + obj.max(axis=0)) / 2.0
    board_half = 0.5 * float(np.hypot(*np.ptp(obj[:, :2], axis=0)))
    rvecs, tvecs = [], []
    for i, (fu, fv, tilt, size) in enumerate(_WIDE_AIMS):
        depth = board_half / math.tan(math.radians(size * board_half_angle_deg))
        aim = np.array([fu, fv]) * c
        for shrink in np.linspace(1.0, 0.0, 41):
            R, t = _facing_pose(lens, K, c + shrink * aim, depth, tilt, 0.7 * i + 0.5, centre)
            cam = VirtualCamera(K, lens, R[None], t[None], obj, image_size)
            uv = cam.project()[0]
            inside = np.isfinite(uv).all() and np.all(uv >= margin_px)
            if inside and np.all(uv <= np.array([w - 1, h - 1]) - margin_px):
                break
        else:  # pragma: no cover - the central pose always fits
            raise InvalidParameterError(f"board {i} does not fit in a {w}x{h} image")
        rvecs.append(R)
        tvecs.append(t)
    return VirtualCamera(
        K, lens, np.array(rvecs), np.array(tvecs), obj, image_size, 0.0,
        f"wide-angle {field_deg:g} deg",
    )  # fmt: skip


def _facing_pose(
    lens: LensModel,
    K: Intrinsics,
    pixel: FloatArray,
    depth: float,
    tilt_deg: float,
    tilt_azimuth: float,
    centre: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Rodrigues rotation and translation of a board whose centre is on ``pixel``'s ray.

    The board faces the camera across that ray (its z axis along the ray), then
    tilts by ``tilt_deg`` about an axis across the ray at ``tilt_azimuth``.
    """
    ray, _ = lens.undistort_rays(K.normalized_from_pixels(pixel))
    d = ray / np.linalg.norm(ray)
    # the rotation taking the optical axis to d (about z x d)
    axis = np.cross([0.0, 0.0, 1.0], d)
    s = float(np.linalg.norm(axis))
    align = np.eye(3) if s < 1e-12 else cv2.Rodrigues(axis / s * math.atan2(s, d[2]))[0]
    across = align @ np.array([math.cos(tilt_azimuth), math.sin(tilt_azimuth), 0.0])
    R = cv2.Rodrigues(across * math.radians(tilt_deg))[0] @ align
    t = depth * d - R @ centre
    return cv2.Rodrigues(R)[0].ravel(), t


# -- errors against the truth -----------------------------------------------------


def radial_error(fitted: LensModel, truth: LensModel, r_max: float, samples: int = 512) -> float:
    """Largest ``|f_fit(r) - f_true(r)|`` over ``(0, r_max]``.

    f is read off ``distort`` on rays at 8 angles (``|x_d_fit - x_d_true| / r``),
    so models with non-radial terms are compared by their whole displacement.
    """
    r = np.linspace(r_max / samples, r_max, samples)
    angles = np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False)
    pts = np.stack(
        [np.outer(r, np.cos(angles)), np.outer(r, np.sin(angles))], axis=-1
    )  # (samples, 8, 2)
    diff = np.linalg.norm(fitted.distort(pts) - truth.distort(pts), axis=-1) / r[:, None]
    return float(np.max(diff))


def ray_error(
    camera: VirtualCamera, intrinsics: Intrinsics, model: LensModel, pixels: FloatArray
) -> FloatArray:
    """How far a fit's rays are from the truth's, in pixels, after the best rotation.

    Every raw pixel ``(N, 2)`` is unprojected by the fit (:meth:`LensModel.undistort_rays`,
    any field), rotated by the rotation that best maps the fit's rays onto the truth's
    (a camera turned as a whole sees the same; :func:`calib.checks.diff.fit_rotation`)
    and projected by the true camera; the result is its distance from the pixel.

    Returns:
        ``(N,)`` px, NaN where either camera has no ray.
    """
    v_fit, ok_fit = model.undistort_rays(intrinsics.normalized_from_pixels(pixels))
    v_true, ok_true = camera.model.undistort_rays(camera.intrinsics.normalized_from_pixels(pixels))
    both = ok_fit & ok_true
    R = fit_rotation(v_fit[both], v_true[both])
    xy_d, ok = camera.model.distort_rays(v_fit @ R.T)
    back = camera.intrinsics.pixels_from_normalized(xy_d)
    err = np.linalg.norm(back - pixels, axis=-1)
    return np.where(both & ok, err, np.nan)


def straight_lines(
    camera: VirtualCamera,
    intrinsics: Intrinsics,
    model: LensModel,
    lines: int = 11,
    samples: int = 101,
) -> dict[str, float]:
    """The seed's straight-lines test.

    A grid of ``lines`` horizontal and vertical straight lines in the true
    undistorted image (pixels of the true camera, spanning the image) is
    distorted by the truth and undistorted by a fit (its ``intrinsics`` and
    ``model``), back to pixels with the fitted camera matrix.

    Returns:
        ``{"max_deviation_px": largest distance from the true line,
        "max_bow_px": largest distance from the best straight line through the
        result}``; NaN when the fit cannot undistort some point.
    """
    w, h = camera.image_size
    K = camera.intrinsics
    t = np.linspace(0.0, 1.0, samples)
    pixel_lines = []
    for s in np.linspace(0.05, 0.95, lines):
        pixel_lines.append(np.stack([t * (w - 1), np.full_like(t, s * (h - 1))], axis=1))
        pixel_lines.append(np.stack([np.full_like(t, s * (w - 1)), t * (h - 1)], axis=1))
    ideal = np.stack(pixel_lines)  # (L, samples, 2) true undistorted pixels
    raw = K.pixels_from_normalized(camera.model.distort(K.normalized_from_pixels(ideal)))
    xy, ok = model.undistort(intrinsics.normalized_from_pixels(raw))
    if not ok.all():
        return {"max_deviation_px": math.nan, "max_bow_px": math.nan}
    back = intrinsics.pixels_from_normalized(xy)
    deviation = float(np.max(np.linalg.norm(back - ideal, axis=-1)))
    bow = 0.0
    for line in back:
        centred = line - line.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        bow = max(bow, float(np.max(np.abs(centred @ vt[1]))))
    return {"max_deviation_px": deviation, "max_bow_px": bow}


def largest_radius(camera: VirtualCamera) -> float:
    """The largest undistorted normalized radius of the target in any view (its r2)."""
    radii = []
    for r, t in zip(camera.rvecs, camera.tvecs, strict=True):
        cam = camera.object_points @ rotation_matrix(r).T + t
        radii.append(np.max(np.hypot(cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2])))
    return float(max(radii))


# -- synthetic images ---------------------------------------------------------------

#: Texture resolution of :func:`render_targets`: texels per square (or grid spacing).
TEXELS_PER_SQUARE = 96


def render_chessboards(
    camera: VirtualCamera, pattern: tuple[int, int], square_size: float, **options: Any
) -> list[NDArray[np.uint8]]:
    """The views of a chessboard; see :func:`render_targets` for the options."""
    return render_targets(camera, ChessboardTarget(pattern, square_size), **options)


#: A rectangle ``(x0, y0, x1, y1)`` in raw-image pixels.
Rect = tuple[float, float, float, float]


def render_targets(
    camera: VirtualCamera,
    target: Target,
    *,
    views: Sequence[int] | None = None,
    hide: Mapping[int, Sequence[Rect]] | None = None,
    supersample: int = 2,
    blur_sigma: float = 0.0,
    noise_sigma: float = 0.0,
    rng: np.random.Generator | None = None,
    dark: int = 30,
    light: int = 225,
    hidden_level: int = 128,
) -> list[NDArray[np.uint8]]:
    """Render the raw images a virtual camera sees of a target in its poses.

    The exact distortion is applied by tracing every raw pixel's ray through the
    model: :meth:`calib.models.LensModel.undistort_rays` (closed-form inverse where
    the truth has one, otherwise the converged iterative one; over the whole field,
    90 degrees off the axis and beyond for a wide-angle lens) gives its ray in the
    camera frame, which meets the target plane, where the printed target
    (:meth:`calib.targets.base.Target.draw` at :data:`TEXELS_PER_SQUARE` texels per
    square: OpenCV's own board image for ChArUco, anti-aliased circles for
    circle grids) is sampled bilinearly. Pixels are averaged over
    ``supersample^2`` sub-pixels (anti-aliasing), then optionally blurred and
    noised. The tables are built once for all views.

    Args:
        camera: the virtual camera; its own target points are ignored.
        target: what to draw; its object points are where ``target.object_points()``
            says, so ``camera.project()`` of a camera made for this target gives
            the exact pixels.
        views: indices of the poses (default all).
        hide: per view index, rectangles of raw pixels covered by a uniform
            object of grey level ``hidden_level`` (a partly hidden target).
        supersample: sub-pixels per side (>= 1).
        blur_sigma: Gaussian blur std in pixels (0: none).
        noise_sigma: Gaussian noise std in grey levels (0: none; needs ``rng``).
        rng: random generator for the noise.
        dark: grey level of the target's black.
        light: grey level of the target's white (also the background).
        hidden_level: grey level of the objects of ``hide``.

    Returns:
        One ``(H, W)`` uint8 image per view.

    Raises:
        InvalidParameterError: bad supersampling, noise without a generator.
    """
    if supersample < 1:
        raise InvalidParameterError(f"supersample must be >= 1, got {supersample}")
    if noise_sigma > 0 and rng is None:
        raise InvalidParameterError("noise_sigma > 0 needs a random generator rng")
    w, h = camera.image_size
    s = int(supersample)
    # Sub-pixel (U, V) of the s-times finer grid is raw pixel ((U + 0.5)/s - 0.5, ...).
    S = np.array([[s, 0.0, (s - 1) / 2.0], [0.0, s, (s - 1) / 2.0], [0.0, 0.0, 1.0]])
    K_fine = Intrinsics.from_matrix(S @ camera.intrinsics.K)
    fine_pixels = pixel_grid((w * s, h * s), w * s, h * s).reshape(-1, 2)
    unit, valid = camera.model.undistort_rays(K_fine.normalized_from_pixels(fine_pixels))
    rays = np.where(valid[:, None], unit, 0.0).T  # (3, n) camera-frame rays, any field
    ppu = TEXELS_PER_SQUARE / target.square_size
    texture, margin = target.draw(ppu)
    # Texel value 0 (black) -> dark, 255 (white) -> light.
    shade = (dark + (light - dark) * (texture.astype(np.float32) / 255.0)).astype(np.float32)
    images = []
    for v in range(len(camera.rvecs)) if views is None else views:
        R = rotation_matrix(camera.rvecs[v])
        H = np.column_stack([R[:, 0], R[:, 1], camera.tvecs[v]])  # target plane -> rays
        q = np.linalg.inv(H) @ rays
        ahead = valid & (q[2] > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            # Target point (x, y) is texel ((x + margin) ppu - 0.5, ...) of the drawing.
            tu = np.where(ahead, (q[0] / q[2] + margin) * ppu - 0.5, -1e6)
            tv = np.where(ahead, (q[1] / q[2] + margin) * ppu - 0.5, -1e6)
        fine = cv2.remap(
            shade,
            np.clip(tu, -1e6, 1e6).astype(np.float32).reshape(h * s, w * s),
            np.clip(tv, -1e6, 1e6).astype(np.float32).reshape(h * s, w * s),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float(light),
        )
        image: NDArray[Any] = fine
        if s > 1:
            image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
        for x0, y0, x1, y1 in (hide or {}).get(v, ()):
            _cover(image, (x0, y0, x1, y1), float(hidden_level))
        if blur_sigma > 0:
            image = cv2.GaussianBlur(image, (0, 0), blur_sigma)
        if noise_sigma > 0 and rng is not None:
            image = image + rng.normal(0.0, noise_sigma, image.shape).astype(np.float32)
        images.append(np.clip(np.rint(image), 0, 255).astype(np.uint8))
    return images


def _cover(image: NDArray[Any], rect: Rect, level: float) -> None:
    """Fill a rectangle of raw pixels (edges at pixel boundaries, clipped to the image)."""
    h, w = image.shape
    x0, y0, x1, y1 = (round(c) for c in rect)
    image[max(y0, 0) : min(y1, h), max(x0, 0) : min(x1, w)] = level
