"""What a profile must be before it is served: a camera a line can have.

A profile read from outside (an import, a file) is checked before it is stored or
used (:func:`check_profile`): its image size within bounds, a plausible camera
(:func:`calib.camera.implausible_camera`, the rule a calibration's start obeys too)
with a skew well below its focal length, a principal point near the image, a lens
model that is finite and increasing over the image (model.md section 4; an angular lens
judged in the angle from the axis, which may reach 90 degrees and beyond), a covariance
over the model's own parameters with plausible standard deviations and a coverage
near the image, and quality figures of the shape this library writes
(:func:`quality_problem`).

A profile stored before these checks is read by :func:`stored_profile`: what fails
them is served with a warning (a covariance or quality that fails is left out), never
an error.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np

from calib.camera import MAX_IMAGE_SIDE, FloatArray, implausible_camera
from calib.errors import CalibError, InvalidInputError
from calib.jsonread import shown
from calib.jsonsafe import finite_or_none
from calib.maps.region import distorted_corner_radius
from calib.models import LensModel
from calib.profiles.profile import INTRINSIC_NAMES, ParameterCovariance, Profile
from calib.projections import ANGULAR

#: The largest skew |gamma| / alpha (a pixel sheared by 45 degrees: no sensor is).
MAX_SKEW = 1.0

#: How far outside the image a coverage vertex may lie, as a share of the image size.
COVERAGE_MARGIN = 0.25

#: The largest plausible standard deviation of a lens parameter (a dimensionless coefficient).
MAX_LENS_STD = 1e6

#: The largest plausible standard deviation of an intrinsic, in image diagonals.
MAX_INTRINSIC_STD = 10.0

#: How :func:`stored_profile`'s warning of a covariance it left out begins.
COVARIANCE_LEFT_OUT = "its covariance is left out: "

#: The verdict levels the quality gate writes (calib.calibration.verdict).
_LEVELS = ("pass", "warn", "fail")

#: The quality figures the pages and the report show, with what each must be.
_FIGURES = ("rms", "rms_all", "J", "sigma", "variance_inflation", "gaic", "gmdl")


def check_profile(
    profile: Profile, max_pixels: int | None = None, max_side: int = MAX_IMAGE_SIDE
) -> None:
    """Refuse a profile no camera of a line can have.

    Args:
        profile: the profile to check.
        max_pixels: the most pixels its image may have (None: no bound beyond ``max_side``).
        max_side: the longest image side it may have.

    Raises:
        InvalidInputError: naming what is implausible: an image over the bounds, focal
            lengths no camera has, a skew, a principal point beyond one image size of the
            image, a lens model that is not finite and increasing out to at least half
            the distorted radius of the image corners, a covariance that does not fit the
            model or the image, or quality figures of another shape.
    """
    for problem in (
        lens_problem(profile, max_pixels, max_side),
        None if profile.covariance is None else covariance_problem(profile, profile.covariance),
        quality_problem(profile.quality),
    ):
        if problem is not None:
            raise InvalidInputError(problem)


def lens_problem(
    profile: Profile, max_pixels: int | None = None, max_side: int = MAX_IMAGE_SIDE
) -> str | None:
    """Why the camera (size, intrinsics, lens) is implausible, or None (see :func:`check_profile`)."""
    w, h = profile.image_size
    if w > max_side or h > max_side or (max_pixels is not None and w * h > max_pixels):
        limit = f"{max_side} a side" + ("" if max_pixels is None else f", {max_pixels} pixels")
        return f"image_size {w}x{h} is over the limit ({limit})"
    K = profile.intrinsics
    why = implausible_camera(K.alpha, K.beta, (w, h))
    if why is not None:
        return f"the camera is implausible: {why}"
    if abs(K.gamma) > MAX_SKEW * K.alpha:
        return (
            f"the camera's skew gamma = {K.gamma:.4g} px is implausible: at most "
            f"{MAX_SKEW:g} x alpha ({K.alpha:.4g} px); real sensors have about 0"
        )
    if not (-w <= K.u0 <= 2 * w and -h <= K.v0 <= 2 * h):
        return f"principal point ({K.u0:g}, {K.v0:g}) is far outside the {w}x{h} image"
    # the distorted radius of the farthest image corner, and how far the lens reaches
    r_corner = distorted_corner_radius(K, (w, h))
    try:
        with np.errstate(all="ignore"):
            extent, distorted = _valid_field(profile.model, r_corner)
        reach = float(np.max(np.abs(distorted[:, 0]))) if np.isfinite(distorted).all() else 0.0
    except (ArithmeticError, IndexError, ValueError):  # coefficients beyond what it evaluates
        extent, reach = math.nan, 0.0
    if not np.isfinite(extent) or reach < 0.5 * r_corner:
        field = (
            f" up to {math.degrees(extent):.4g} degrees from the axis"
            if profile.model.projection == ANGULAR and np.isfinite(extent)
            else ""
        )
        return (
            f"the {profile.model.id} lens model is not finite and increasing over the image "
            f"(valid{field} to a distorted radius {reach:.3g}, the image corners are at "
            f"{r_corner:.3g} in normalized coordinates); its coefficients are implausible"
        )
    return None


def _valid_field(model: LensModel, r_corner: float) -> tuple[float, FloatArray]:
    """The limit of the model's valid field and distorted points ``(64, 2)`` across it.

    A perspective lens is sampled in r out to its valid radius (at most 3 times the
    corner's distorted radius); an angular one in theta out to its valid angle, which
    may be 90 degrees or more (a ray that far has no perspective point, but an image).
    """
    if model.projection == ANGULAR:
        theta_valid = float(model.valid_angle())
        theta = np.linspace(0.0, theta_valid * (1.0 - 1e-12), 64)
        rays = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)
        return theta_valid, model.distort_rays(rays)[0]
    r_valid = float(model.valid_radius(3 * r_corner))
    radii = np.linspace(0.0, r_valid, 64)
    return r_valid, model.distort(np.stack([radii, np.zeros_like(radii)], axis=-1))


def covariance_problem(profile: Profile, cov: ParameterCovariance) -> str | None:
    """Why ``cov`` does not belong to ``profile``, or None.

    Its parameters are the model's (:meth:`ParameterCovariance.matches`), each standard
    deviation plausible (an intrinsic within :data:`MAX_INTRINSIC_STD` image diagonals, a
    lens parameter within :data:`MAX_LENS_STD`), and its coverage near the image (within
    :data:`COVERAGE_MARGIN` of its size beyond each edge). The structure (symmetric,
    positive semi-definite, a small polygon) :class:`ParameterCovariance` checks itself.
    """
    mismatch = cov.matches(profile.model)
    if mismatch is not None:
        return mismatch
    w, h = profile.image_size
    std = np.sqrt(np.clip(np.diag(cov.matrix), 0.0, None))
    for name, s in zip(cov.parameters, std, strict=True):
        bound = MAX_INTRINSIC_STD * math.hypot(w, h) if name in INTRINSIC_NAMES else MAX_LENS_STD
        if not s <= bound:
            return (
                f"profile covariance gives {name} a standard deviation of {s:.3g}, over the "
                f"plausible {bound:.3g}: the matrix is not this camera's"
            )
    lo = -COVERAGE_MARGIN * np.array([w, h])
    hi = (1 + COVERAGE_MARGIN) * np.array([w, h])
    if not ((cov.coverage >= lo) & (cov.coverage <= hi)).all():
        return (
            f"profile covariance coverage reaches outside the {w}x{h} image (more than "
            f"{COVERAGE_MARGIN:g} of its size beyond an edge)"
        )
    return None


def _number(value: Any) -> bool:
    number = finite_or_none(value)
    return number is not None and abs(number) < 1e300


def quality_problem(quality: Any) -> str | None:
    """Why ``quality`` is not of the shape this library writes, or None.

    An object; its figures (``rms``, ``J``, ``sigma``, ...) finite numbers or null, ``fit``
    a short text, and a ``verdict`` (when there is one) ``{"status": pass|warn|fail,
    "reasons": [{"level": .., "message": text, ...}]}``: what the pages and the report read.
    """
    if not isinstance(quality, dict):
        return f"profile quality must be an object, got {type(quality).__name__}"
    for key in _FIGURES:
        value = quality.get(key)
        if value is not None and not _number(value):
            return f"profile quality {key} must be a finite number or null, got {shown(value)}"
    fit = quality.get("fit")
    if fit is not None and not (isinstance(fit, str) and len(fit) <= 64):
        return f"profile quality fit must be a model key, got {shown(fit)}"
    verdict = quality.get("verdict")
    if verdict is None:
        return None
    reasons = verdict.get("reasons", []) if isinstance(verdict, dict) else None
    if (
        not isinstance(verdict, dict)
        or verdict.get("status") not in _LEVELS
        or not isinstance(reasons, list)
        or len(reasons) > 256
    ):
        return (
            "profile quality verdict must be {status: pass|warn|fail, reasons: [...]}, "
            f"got {shown(verdict)}"
        )
    for r in reasons:
        if (
            not isinstance(r, dict)
            or r.get("level") not in _LEVELS
            or not isinstance(r.get("message"), str)
        ):
            return f"profile quality verdict reasons need a level and a message, got {shown(r)}"
    return None


def stored_profile(document: str | bytes) -> tuple[Profile, tuple[str, ...]]:
    """A stored profile document as it can be served, and the warnings of what fails.

    A document stored before :func:`check_profile` existed (or with other bounds) may
    fail it: its covariance or quality is then left out, and an implausible camera
    served as it is, each with a warning; only a document that is no profile at all
    raises.

    Raises:
        InvalidInputError: not a profile document.
    """
    try:
        data = json.loads(document)  # ours: it was parsed once before it was stored
    except (ValueError, RecursionError) as exc:
        raise InvalidInputError(f"the stored profile is not valid JSON: {shown(exc)}") from exc
    if not isinstance(data, dict):
        raise InvalidInputError("the stored profile is not a JSON object")
    warnings: list[str] = []
    covariance, quality = data.pop("covariance", None), data.pop("quality", None) or {}
    profile = Profile.from_dict(data)
    problem = lens_problem(profile)
    if problem is not None:
        warnings.append(f"served as stored, but {problem}")
    if covariance is not None:
        try:
            cov = ParameterCovariance.from_dict(covariance)
            problem = covariance_problem(profile, cov)
        except CalibError as exc:
            problem = str(exc)
        if problem is None:
            profile = dataclasses.replace(profile, covariance=cov)
        else:
            warnings.append(COVARIANCE_LEFT_OUT + problem)
    problem = quality_problem(quality)
    if problem is None:
        profile = dataclasses.replace(profile, quality=dict(quality))
    else:
        warnings.append(f"its quality figures are left out: {problem}")
    return profile, tuple(warnings)
