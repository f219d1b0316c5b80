"""Sample lenses for the tests and the benchmarks: the one home of example lenses.

:data:`SAMPLES` holds one moderate, valid parameter set per registered model, :data:`MILD`
one mild one (the map tests' reference against OpenCV).
Every model in the registry must have an entry here (test_models checks it), so
adding a model without adding it to the tests fails loudly.
:func:`reference_lenses` gives the sample ``r2r4`` lens (OpenCV's ``(k1, k2, 0, 0, 0)``)
and every purely radial model fitted to it, the lenses bench_points and bench_maps
compare with OpenCV.
"""

from __future__ import annotations

import functools
import re
from typing import Any

import cv2
import numpy as np

from calib import Intrinsics, undistort_points_to_rays
from calib.calibration.calibrate import calibrate
from calib.calibration.results import CalibrationResult, ModelComparison
from calib.models import MODELS, LensModel, RadialModel, make_model
from calib.profiles import Profile
from calib.simulate import VirtualCamera, virtual_camera, wide_angle_camera
from calib.targets.views import View

# (params, options): each a realistic barrel lens on a 1920x1080, fx = 1000 camera.
SAMPLES: dict[str, tuple[dict[str, float], dict[str, Any]]] = {
    "r2r4": ({"k1": -0.30, "k2": 0.10}, {}),
    "r1r2": ({"k1": -0.05, "k2": -0.04}, {}),
    "piecewise": ({"f1": 0.95, "d1": -0.10, "f2": 0.82}, {"r2": 1.4}),
    "opencv5": ({"k1": -0.20, "k2": 0.05, "p1": 1e-3, "p2": -5e-4, "k3": -0.002}, {}),
    "piecewise-theta": ({"f1": 0.985, "d1": -0.03, "f2": 0.95, "f3": 0.90}, {"theta2": 1.0}),
    "kannala-brandt": ({"k1": -0.03, "k2": 0.004, "k3": -0.001, "k4": 0.0001}, {}),
}

#: One mild lens per registered model (about 10 % barrel at the corner of the
#: 640x480, fx = 520 camera of the map tests), where OpenCV's own tables are the reference.
MILD: dict[str, tuple[dict[str, float], dict[str, Any]]] = {
    "r2r4": ({"k1": -0.2, "k2": 0.05}, {}),
    "r1r2": ({"k1": -0.05, "k2": -0.1}, {}),
    "piecewise": ({"f1": 0.97, "d1": -0.09, "f2": 0.89}, {"r2": 0.8}),
    "opencv5": ({"k1": -0.2, "k2": 0.05, "p1": 1e-3, "p2": -6e-4, "k3": 0.01}, {}),
    # h(theta) = tan(theta)/theta (1 - 0.1 (theta/0.7)^2) at the knots: perspective with
    # 10 % barrel at the corner (an angular lens with h = 1 is already 34 % barrel there)
    "piecewise-theta": ({"f1": 1.0072, "d1": 0.0638, "f2": 1.0315, "f3": 1.0829}, {"theta2": 0.7}),
    "kannala-brandt": ({"k1": -0.02, "k2": 0.003, "k3": 0.0, "k4": 0.0}, {}),
}

#: The diagonal fields (degrees) of the simulator's wide-angle cameras the tests use.
WIDE_FIELDS = (140.0, 160.0)
#: Their corner noise (px per coordinate): issue 24's virtual fisheye.
WIDE_NOISE_PX = 0.1

HD = Intrinsics(alpha=1000.0, gamma=0.0, beta=1000.0, u0=959.5, v0=539.5)
HD_SIZE = (1920, 1080)


def sample_model(model_id: str) -> LensModel:
    params, options = SAMPLES[model_id]
    return make_model(model_id, params, **options)


def mild_model(model_id: str) -> LensModel:
    """The :data:`MILD` lens of ``model_id``."""
    params, options = MILD[model_id]
    return make_model(model_id, params, **options)


def similar(model_id: str, reference: RadialModel, r_max: float, **options: object) -> RadialModel:
    """The lens of ``model_id`` whose f(r) best matches ``reference`` on [0, r_max] (least squares).

    Models with a knot radius option ``r2`` get ``r2 = r_max``. f is affine in
    the parameters of every radial model, so one linear solve is exact.
    """
    if "r2" in MODELS[model_id].option_names:
        options = {"r2": r_max, **options}
    template = make_model(model_id, None, **options)
    assert isinstance(template, RadialModel)
    r = np.linspace(0, r_max, 400)
    f_ref = reference.radial_function(r)
    base = template.radial_function(r)  # f at the initial parameters
    J = template.radial_param_jacobian(r)
    delta, *_ = np.linalg.lstsq(J, f_ref - base, rcond=None)
    model = template.with_params(template.vector + delta)
    assert isinstance(model, RadialModel)
    return model


def reference_lenses() -> tuple[RadialModel, dict[str, RadialModel]]:
    """The sample r2r4 lens and every purely radial model of the registry fitted to it
    up to the corner of the :data:`HD` camera.

    Keys are model ids, plus ``piecewise-4`` (four segments) for the cost of more knots.
    """
    r2r4 = sample_model("r2r4")
    assert isinstance(r2r4, RadialModel)
    corner = HD.normalized_from_pixels(np.array([[0.0, 0.0]]))
    und, ok = r2r4.undistort(corner)
    assert ok.all()
    r_corner = float(np.hypot(*und[0]))
    lenses: dict[str, RadialModel] = {}
    for model_id, cls in MODELS.items():
        if issubclass(cls, RadialModel) and cls.purely_radial:
            lenses[model_id] = similar(model_id, r2r4, r_corner)
    lenses["piecewise-4"] = similar("piecewise", r2r4, r_corner, segments=4)
    return r2r4, lenses


def simulated_calibration(
    camera: int, noise_px: float, seed: int, model: str
) -> CalibrationResult | ModelComparison:
    """``calibrate`` of the simulator's ``virtual_camera(camera)`` with corner noise
    ``noise_px`` (seeded): the fit a test checks against the known truth."""
    cam = virtual_camera(camera)
    return calibrate(cam.views(noise_px, np.random.default_rng(seed)), cam.image_size, model)


@functools.lru_cache(maxsize=1)
def covered_profile() -> Profile:
    """The r2r4 profile of ``simulated_calibration(1, 0.3, 2)`` (224x256): it carries the
    coverage hull of its corners and the field angles, and its image corners lie outside."""
    result = simulated_calibration(1, 0.3, 2, "r2r4")
    assert isinstance(result, CalibrationResult)
    return result.to_profile()


def inside_hull(profile: Profile, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(inside, clear)``: cv2.pointPolygonTest of pixels ``(N, 2)`` of the profile's size
    against its stored coverage polygon (an independent point-in-polygon test), and which
    pixels are more than 1e-6 px from its edges (where the two tests must agree)."""
    assert profile.covariance is not None
    hull = profile.covariance.coverage.astype(np.float32).reshape(-1, 1, 2)
    d = np.array([cv2.pointPolygonTest(hull, (float(u), float(v)), True) for u, v in pixels])
    return d >= 0, np.abs(d) > 1e-6


def field_angles(profile: Profile) -> tuple[float, float]:
    """The farthest coverage-hull vertex's and the farthest image corner's angle from the axis
    (degrees), from the lens's rays: an independent measure of the field sentence's two."""
    assert profile.covariance is not None
    w, h = profile.image_size
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    out = []
    for pixels in (profile.covariance.coverage, corners):
        rays = undistort_points_to_rays(pixels, profile.intrinsics, profile.model)
        out.append(float(np.degrees(np.arccos(rays[:, 2])).max()))
    return out[0], out[1]


def sentence_angles(sentence: str) -> tuple[float, float]:
    """The two angles (degrees) a field sentence states."""
    reached, corners = (float(x) for x in re.findall(r"([0-9.]+) deg", sentence))
    return reached, corners


def wide_views(
    field_deg: float, seed: int, noise_px: float = WIDE_NOISE_PX
) -> tuple[VirtualCamera, list[View]]:
    """The simulator's wide-angle camera (``wide_angle_camera(field_deg)``, an OpenCV fisheye
    truth) and its corners with Gaussian noise ``noise_px`` (seeded)."""
    cam = wide_angle_camera(field_deg)
    return cam, cam.views(noise_px, np.random.default_rng(seed))


def fitted_piecewise_theta(
    reference: LensModel, theta_max: float, segments: int = 3
) -> tuple[LensModel, float]:
    """piecewise-theta fitted to an angular lens's h on [0, theta_max], and its largest deviation.

    h is affine in the parameters, so the fit is one linear least-squares solve
    on 2001 angles; the deviation is the largest |r_d| difference (normalized
    units) on a 20001-angle grid of the same range. The lenses the angular map
    and point tests and bench_wide compare with OpenCV's fisheye model.
    """
    start = make_model("piecewise-theta", theta2=theta_max, segments=segments)
    theta = np.linspace(0.0, theta_max, 2001)
    J = start.angle_param_jacobian(theta)  # type: ignore[attr-defined]
    offset = start.angle_function(theta) - J @ start.vector  # type: ignore[attr-defined]
    h_ref = reference.angle_function(theta)  # type: ignore[attr-defined]
    params, *_ = np.linalg.lstsq(J, h_ref - offset, rcond=None)
    fitted = start.with_params(np.asarray(params, dtype=np.float64))
    dense = np.linspace(0.0, theta_max, 20001)
    deviation = np.abs(
        fitted.distorted_radius(dense) - reference.distorted_radius(dense)  # type: ignore[attr-defined]
    )
    return fitted, float(deviation.max())
