"""Measuring on a plane: raw pixels to plane coordinates in mm and back, with their 1 sigma.

**What the sigma covers** (``sources``, first order):

- ``"profile"``: the spread of the profile's fitted parameters (its stored covariance,
  :class:`calib.profiles.profile.ParameterCovariance`, poses marginalised) carried to the
  plane point. The plane is estimated with the profile, so a parameter change moves the
  plane too: the plane's pose follows ``dp/dtheta = -(J_p^T J_p)^-1 J_p^T J_theta`` (the
  pose refinement's own optimum condition over the plane's view), and much of a
  parameter error cancels (a longer focal length also puts the plane farther away).
- ``"pose"``: the spread of the plane's pose from its view's noise (:attr:`Plane.covariance`).
- ``"pixel"``: the noise of the measured pixel itself, ``pixel_sigma_px`` per
  coordinate (your detector's; 0 when the pixel is exact, the default leaves it out).

The two first are independent (the calibration's corners and the plane's view are
different images), so their covariances add. What it does not cover: the lens
model's own error, a target not flat or not as specified, a thickness not as given,
a camera or plane that moved since (docs/planes.md).

With ``x = plane point``, ``q = pixel``, ``p = pose``, ``theta = profile parameters``
and ``q(x, p, theta)`` the projection (:mod:`calib.planes.geometry`), the implicit
function theorem on ``q(x, p, theta) = q_measured`` gives
``dx = -(dq/dx)^-1 (dq/dp dp + dq/dtheta_total dtheta - dq)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calib.camera import FloatArray, as_points
from calib.checks.uncertainty import covariance_of
from calib.errors import InvalidInputError, InvalidParameterError, ShapeError
from calib.planes.geometry import derivatives, intersect_plane, parameter_names, project_plane
from calib.planes.plane import Plane, PlaneLengths, PlanePoints
from calib.profiles.profile import Profile

#: What a plane point's sigma covers and what it does not (shown wherever it is).
COVERS = (
    "first order, the spread that the calibration's corner noise (the profile's parameter "
    "covariance) and the plane view's corner noise (the plane's pose covariance) give, and "
    "the measured pixels' own noise when given. It does not cover the lens model's own "
    "error, a target not flat or not as specified, a thickness not as given, or a camera "
    "or plane that moved since."
)

#: What an uncertainty may cover (see the module's docstring).
SOURCES = ("profile", "pose", "pixel")

#: The default: the profile's and the plane's uncertainty (the pixels taken as exact).
DEFAULT_SOURCES = ("profile", "pose")

#: Points per chunk (bounds the memory of the per-point Jacobians).
CHUNK = 65536


def check_plane(profile: Profile, plane: Plane) -> None:
    """Refuse a plane estimated for another image size than the profile's.

    Raises:
        InvalidInputError: naming both sizes.
    """
    if not isinstance(plane, Plane):
        raise InvalidInputError(f"plane must be a calib.planes.Plane, got {type(plane).__name__}")
    if tuple(plane.image_size) != tuple(profile.image_size):
        w, h = plane.image_size
        pw, ph = profile.image_size
        raise InvalidInputError(
            f"the plane was estimated on {w}x{h} images but the profile is of a {pw}x{ph} "
            "camera: a plane belongs to the camera (and image size) it was estimated with"
        )


def pixels_to_plane(
    profile: Profile,
    plane: Plane,
    pixels: ArrayLike,
    *,
    sources: Sequence[str] = DEFAULT_SOURCES,
    pixel_sigma_px: float = 0.0,
) -> PlanePoints:
    """Plane coordinates (mm) of raw pixels, with their 1 sigma.

    Args:
        profile: the camera's profile (the one the plane was estimated with).
        plane: the measurement plane.
        pixels: raw pixels ``(..., 2)`` of the profile's image size.
        sources: what the sigma covers, of :data:`SOURCES` (module docstring); empty:
            no sigma (``sigma`` and ``covariance`` None), and no covariance needed.
        pixel_sigma_px: the measured pixels' own noise (px per coordinate), with "pixel".

    Returns:
        :class:`PlanePoints`: ``points`` ``(..., 2)`` mm in the plane's frame, NaN where
        the pixel's ray does not meet the plane in front of the camera (``valid``
        False); ``sigma`` ``(..., 2)`` mm along x and y, ``covariance`` ``(..., 2, 2)``.

    Raises:
        InvalidInputError: a plane of another image size; "profile" asked for with a
            profile that has no covariance (recalibrate to get one).
        InvalidParameterError: an unknown source or a bad ``pixel_sigma_px``.

    Example:
        >>> from calib.simulate import chessboard_camera
        >>> from calib.calibration.calibrate import calibrate
        >>> from calib.models import make_model
        >>> from calib.planes.estimate import estimate_plane
        >>> cam = chessboard_camera(make_model("r2r4", [-0.2, 0.05]))
        >>> profile = calibrate(cam.views(), cam.image_size, "r2r4").to_profile()
        >>> plane = estimate_plane(profile, cam.object_points, cam.project()[0])
        >>> got = pixels_to_plane(profile, plane, cam.project()[0][:2], sources=())
        >>> bool(np.allclose(got.points, cam.object_points[:2, :2], atol=1e-6))
        True
    """
    check_plane(profile, plane)
    wanted = _sources(sources, pixel_sigma_px, allow_pixel=True)
    q = as_points(pixels, "pixels")
    flat = q.reshape(-1, 2)
    pose = _pose(plane)
    xy, ok = intersect_plane(profile.intrinsics, profile.model, pose, flat)
    pts = np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)
    cov = _covariances(profile, plane, pts, ok, wanted, pixel_sigma_px, True)
    return _result(xy, ok, cov, q.shape[:-1], wanted)


def plane_to_pixels(
    profile: Profile,
    plane: Plane,
    points_mm: ArrayLike,
    *,
    sources: Sequence[str] = DEFAULT_SOURCES,
) -> PlanePoints:
    """Raw pixels of plane points (mm), with their 1 sigma in px: the inverse of :func:`pixels_to_plane`.

    Args:
        profile: the camera's profile.
        plane: the measurement plane.
        points_mm: ``(..., 2)`` plane coordinates in mm.
        sources: "profile" and/or "pose" (as for :func:`pixels_to_plane`); empty: no sigma.

    Returns:
        :class:`PlanePoints` with ``points`` in raw pixels, NaN where the plane point is
        behind the camera or beyond the lens's valid field.

    Raises:
        As :func:`pixels_to_plane`.
    """
    check_plane(profile, plane)
    wanted = _sources(sources, 0.0, allow_pixel=False)
    X = as_points(points_mm, "plane points")
    flat = X.reshape(-1, 2)
    pts = np.concatenate([flat, np.zeros((len(flat), 1))], axis=1)
    q, ok = project_plane(profile.intrinsics, profile.model, _pose(plane), pts)
    ok = ok & np.isfinite(q).all(axis=1)
    cov = _covariances(profile, plane, pts, ok, wanted, 0.0, False)
    return _result(q, ok, cov, X.shape[:-1], wanted)


def mm_per_pixel(profile: Profile, plane: Plane, pixel: ArrayLike | None = None) -> float | None:
    """The plane's scale at a raw pixel (default the image centre): mm per pixel.

    The square root of the area on the plane of one pixel there (the geometric mean
    of the scales along u and v, the Jacobian's determinant by central differences); None where the pixel's ray misses the plane.
    """
    check_plane(profile, plane)
    w, h = profile.image_size
    c = np.array([(w - 1) / 2.0, (h - 1) / 2.0]) if pixel is None else as_points(pixel).reshape(2)
    steps = np.array([[-0.5, 0.0], [0.5, 0.0], [0.0, -0.5], [0.0, 0.5]])
    xy, ok = intersect_plane(profile.intrinsics, profile.model, _pose(plane), c + steps)
    if not ok.all():
        return None
    du, dv = xy[1] - xy[0], xy[3] - xy[2]  # central differences, one pixel across
    return float(np.sqrt(abs(du[0] * dv[1] - du[1] * dv[0])))


def _pose(plane: Plane) -> FloatArray:
    return np.concatenate([plane.rvec, plane.tvec]).astype(np.float64)


def _sources(sources: Sequence[str], pixel_sigma: float, allow_pixel: bool) -> tuple[str, ...]:
    if isinstance(sources, str):
        sources = (sources,)
    allowed = SOURCES if allow_pixel else SOURCES[:2]
    unknown = [s for s in sources if s not in allowed]
    if unknown:
        raise InvalidParameterError(
            f"uncertainty sources must be of {list(allowed)}, got {unknown}"
        )
    if not (isinstance(pixel_sigma, int | float) and 0.0 <= pixel_sigma < 1e6):
        raise InvalidParameterError(f"pixel_sigma_px must be a number >= 0, got {pixel_sigma!r}")
    return tuple(s for s in allowed if s in sources)


def _gain_by_params(profile: Profile, plane: Plane) -> FloatArray:
    """``(6, M)`` how the plane's pose follows the profile parameters: ``dp/dtheta``.

    Raises:
        InvalidInputError: the profile has no covariance (says to recalibrate).
    """
    cov = covariance_of(profile)
    D = derivatives(profile, _pose(plane), plane.view_points, cov.parameters)
    assert D.by_params is not None
    Jp = D.by_pose.reshape(-1, 6)
    Jt = D.by_params.reshape(len(Jp), -1)
    gain = np.asarray(-np.linalg.solve(Jp.T @ Jp, Jp.T @ Jt), dtype=np.float64)
    return gain


def _covariances(
    profile: Profile,
    plane: Plane,
    pts: FloatArray,
    ok: NDArray[np.bool_],
    wanted: tuple[str, ...],
    pixel_sigma: float,
    to_plane: bool,
) -> FloatArray | None:
    """``(N, 2, 2)`` covariances of the ``ok`` plane points ``(N, 3)`` (NaN elsewhere), chunked."""
    if not wanted:
        return None
    cov = np.full((len(pts), 2, 2), np.nan)
    gain = _gain_by_params(profile, plane) if "profile" in wanted else None
    for start in range(0, len(pts), CHUNK):
        sel = np.flatnonzero(ok[start : start + CHUNK]) + start
        cov[sel] = _point_covariance(profile, plane, pts[sel], wanted, gain, pixel_sigma, to_plane)
    return cov


@dataclass(frozen=True)
class _Gains:
    """How plane points (or their pixels) change per source, ``(N, 2, K)`` each, None if not asked.

    ``pixel`` is ``dx/dq`` (``(N, 2, 2)``), the change per change of the measured pixel.
    """

    pose: FloatArray | None
    profile: FloatArray | None
    pixel: FloatArray | None


def _gains(
    profile: Profile,
    plane: Plane,
    pts: FloatArray,
    wanted: tuple[str, ...],
    gain: FloatArray | None,
    to_plane: bool,
) -> _Gains:
    names = parameter_names(profile) if gain is not None else None
    D = derivatives(profile, _pose(plane), pts, names)
    # implicit function theorem on q(x, p, theta) = q_measured (module docstring)
    A: FloatArray = np.asarray(
        -np.linalg.inv(D.by_point) if to_plane else np.broadcast_to(np.eye(2), D.by_point.shape),
        dtype=np.float64,
    )
    return _Gains(
        A @ D.by_pose if "pose" in wanted else None,
        A @ (D.by_params + D.by_pose @ gain)
        if gain is not None and D.by_params is not None
        else None,
        -A if "pixel" in wanted and to_plane else None,
    )


def _point_covariance(
    profile: Profile,
    plane: Plane,
    pts: FloatArray,
    wanted: tuple[str, ...],
    gain: FloatArray | None,
    pixel_sigma: float,
    to_plane: bool,
) -> FloatArray:
    """``(N, 2, 2)`` covariance of plane points (``to_plane``) or of their pixels."""
    g = _gains(profile, plane, pts, wanted, gain, to_plane)
    out = np.zeros((len(pts), 2, 2))
    if g.pose is not None:
        out += g.pose @ plane.covariance @ g.pose.transpose(0, 2, 1)
    if g.profile is not None:
        out += g.profile @ covariance_of(profile).matrix @ g.profile.transpose(0, 2, 1)
    if g.pixel is not None:
        out += pixel_sigma**2 * (g.pixel @ g.pixel.transpose(0, 2, 1))
    return out


def lengths_on_plane(
    profile: Profile,
    plane: Plane,
    pixels_a: ArrayLike,
    pixels_b: ArrayLike,
    *,
    sources: Sequence[str] = DEFAULT_SOURCES,
    pixel_sigma_px: float = 0.0,
) -> PlaneLengths:
    """Distances on the plane (mm) between pairs of raw pixels, with their 1 sigma.

    The sigma of a length is not that of its two ends: a pose or parameter error moves
    both ends alike, and much of it cancels in their difference, so the covariance is
    carried jointly: ``d length = u^T (dx_b - dx_a)`` with ``u`` the unit direction from
    a to b. The pixel noise (``"pixel"``) of the two ends is independent.

    Args:
        profile: the camera's profile.
        plane: the measurement plane.
        pixels_a: raw pixels ``(..., 2)`` of one end of each length.
        pixels_b: raw pixels ``(..., 2)`` of the other end (the same shape).
        sources: what the sigma covers, as for :func:`pixels_to_plane`.
        pixel_sigma_px: the measured pixels' own noise, with "pixel".

    Returns:
        :class:`PlaneLengths` ``(...)``; NaN where an end's ray misses the plane.

    Raises:
        As :func:`pixels_to_plane`; ShapeError for ends of different shapes.
    """
    check_plane(profile, plane)
    wanted = _sources(sources, pixel_sigma_px, allow_pixel=True)
    a, b = as_points(pixels_a, "pixels_a"), as_points(pixels_b, "pixels_b")
    if a.shape != b.shape:
        raise ShapeError(f"pixels_a {a.shape} and pixels_b {b.shape} must have one shape")
    n = a[..., 0].size
    xy, ok = intersect_plane(
        profile.intrinsics,
        profile.model,
        _pose(plane),
        np.concatenate([a.reshape(-1, 2), b.reshape(-1, 2)]),
    )
    delta = xy[n:] - xy[:n]
    both = ok[:n] & ok[n:]
    length = np.where(both, np.hypot(delta[:, 0], delta[:, 1]), np.nan)
    sigma = None
    if wanted:
        var = np.full(n, np.nan)
        gain = _gain_by_params(profile, plane) if "profile" in wanted else None
        u = delta / np.where(length > 0, length, 1.0)[:, None]
        for start in range(0, n, CHUNK // 2):
            sel = np.flatnonzero(both[start : start + CHUNK // 2]) + start
            ends = np.concatenate([xy[sel], xy[sel + n]])
            g = _gains(
                profile,
                plane,
                np.concatenate([ends, np.zeros((len(ends), 1))], axis=1),
                wanted,
                gain,
                True,
            )
            k, uk = len(sel), u[sel][:, None, :]
            total = np.zeros(k)
            for G, cov in ((g.pose, plane.covariance), (g.profile, None)):
                if G is not None:
                    row = (uk @ (G[k:] - G[:k]))[:, 0]  # (k, K): d length / d source
                    C = covariance_of(profile).matrix if cov is None else cov
                    total += np.einsum("ni,ij,nj->n", row, C, row)
            if g.pixel is not None:
                ends_gain = np.concatenate(
                    [(uk @ g.pixel[:k])[:, 0], (uk @ g.pixel[k:])[:, 0]], axis=1
                )
                total += pixel_sigma_px**2 * np.sum(ends_gain**2, axis=1)
            var[sel] = total
        sigma = np.sqrt(np.maximum(var, 0.0)).reshape(a.shape[:-1])
    return PlaneLengths(length.reshape(a.shape[:-1]), both.reshape(a.shape[:-1]), sigma, wanted)


def _result(
    points: FloatArray,
    ok: np.ndarray,
    cov: FloatArray | None,
    shape: tuple[int, ...],
    wanted: tuple[str, ...],
) -> PlanePoints:
    points = np.where(ok[:, None], points, np.nan).reshape(*shape, 2)
    sigma = None
    if cov is not None:
        sigma = np.sqrt(np.maximum(np.stack([cov[:, 0, 0], cov[:, 1, 1]], axis=1), 0.0))
        sigma = sigma.reshape(*shape, 2)
        cov = cov.reshape(*shape, 2, 2)
    return PlanePoints(points, ok.reshape(shape), sigma, cov, wanted)
