"""Every registered lens model, walked from the registry (style.md: one parametrised test)."""

from __future__ import annotations

import importlib
import math
import pkgutil
from pathlib import Path

import numpy as np
import pytest

import calib.models
from calib import MODELS, make_model, model_from_dict
from calib.errors import InvalidParameterError, ShapeError, UnknownModelError
from calib.models.base import LensModel, RadialModel
from calib.models.iterative import invert_distortion
from tests.support.lenses import HD, HD_SIZE, SAMPLES, sample_model

MODEL_IDS = sorted(MODELS)


def test_every_registered_model_has_a_sample() -> None:
    assert set(SAMPLES) == set(MODELS)


#: The models docs/conventions.md's table lists, written out here independently of the
#: classes: id -> (module, parameter names of make_model(id) with no options).
CONVENTIONS = {
    "r2r4": ("calib.models.polynomial", ("k1", "k2")),
    "r1r2": ("calib.models.polynomial", ("k1", "k2")),
    "piecewise": ("calib.models.piecewise", ("f1", "d1", "f2")),
    "opencv5": ("calib.models.opencv5", ("k1", "k2", "p1", "p2", "k3")),
    "piecewise-theta": ("calib.models.piecewise_theta", ("f1", "d1", "f2", "f3")),
    "kannala-brandt": ("calib.models.angular", ("k1", "k2", "k3", "k4")),
}


def test_registry_ids_match_classes() -> None:
    # The registry is built from the classes' own ids, so checking MODELS[i].id == i
    # proves nothing: the registry is checked against the list above, and every model
    # class defined in calib.models (two sharing an id would leave one out) against it.
    assert {i: (c.__module__, c.param_names_for()) for i, c in MODELS.items()} == CONVENTIONS
    defined = {
        cls
        for info in pkgutil.iter_modules(calib.models.__path__, "calib.models.")
        for cls in vars(importlib.import_module(info.name)).values()
        if isinstance(cls, type) and issubclass(cls, LensModel) and "id" in vars(cls)
    }
    assert {(cls.id, cls) for cls in defined} == set(MODELS.items())


def test_the_conventions_table_lists_the_same_models() -> None:
    """docs/conventions.md's model table: the ids of CONVENTIONS, and each default parameter list."""
    page = (Path(__file__).parents[3] / "docs" / "conventions.md").read_text()
    table = page.split("## Lens models", 1)[1].split("\n\n", 2)[2].split("\n\n", 1)[0]
    rows = [line.split("|")[1:4] for line in table.splitlines()[2:]]
    ids = [cells[0].strip().strip("`") for cells in rows]
    assert ids == list(CONVENTIONS)
    for model_id, (_, _, params) in zip(ids, rows, strict=True):
        listed = [p.strip() for p in params.strip().strip("`").split(",")]
        defaults = CONVENTIONS[model_id][1]
        # "f1, d1, f2, …, fK": the K-segment models list their first names and the pattern
        named = listed[: listed.index("…")] if "…" in listed else listed
        assert named == list(defaults)[: len(named)], model_id
        assert "…" in listed or named == list(defaults), model_id


def corner_grid(model_id: str, n: int = 161) -> np.ndarray:
    """Undistorted normalized points on a dense grid out to the image corners' radius.

    The grid spans the distorted image (pixels -> normalized through A); its
    undistorted pre-image reaches beyond the corners for a barrel lens, so the
    grid is built from the distorted corners' undistorted radius.
    """
    model = sample_model(model_id)
    w, h = HD_SIZE
    corners = HD.normalized_from_pixels(np.array([[-0.5, -0.5], [w - 0.5, h - 0.5]]))
    und, ok = model.undistort(corners)
    assert ok.all()
    extent = np.abs(und).max(axis=0) * 1.02
    xs = np.linspace(-extent[0], extent[0], n)
    ys = np.linspace(-extent[1], extent[1], n)
    return np.stack(np.meshgrid(xs, ys), axis=-1)


@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_roundtrip_dense_grid(model_id: str) -> None:
    model = sample_model(model_id)
    xy = corner_grid(model_id)
    r = np.hypot(xy[..., 0], xy[..., 1])
    assert (r < model.valid_radius()).all(), "sample lenses must be valid to the corners"
    back, ok = model.undistort(model.distort(xy))
    assert ok.all()
    # 1e-12 normalized is ~1e-9 px at fx = 1000.
    assert np.abs(back - xy).max() <= 1e-12


@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_jacobian_matches_finite_differences(model_id: str) -> None:
    model = sample_model(model_id)
    rng = np.random.default_rng(7)
    xy = rng.uniform(-0.9, 0.9, (50, 2))
    xy[0] = 0.0  # the centre, where f'(r)/r needs its limit
    J, Jp = model.jacobian(xy)
    assert J.shape == (50, 2, 2) and Jp is not None and Jp.shape == (50, 2, len(model.param_names))
    h = 1e-6  # central differences: truncation ~h^2, rounding ~eps/h, both ~1e-10
    for j in range(2):
        d = np.zeros(2)
        d[j] = h
        fd = (model.distort(xy + d) - model.distort(xy - d)) / (2 * h)
        np.testing.assert_allclose(J[..., j], fd, atol=1e-8)
    vec = model.vector
    for p in range(len(vec)):
        d = np.zeros(len(vec))
        d[p] = h
        fd = (model.with_params(vec + d).distort(xy) - model.with_params(vec - d).distort(xy)) / (
            2 * h
        )
        np.testing.assert_allclose(Jp[..., p], fd, atol=1e-8)


@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_params_by_name_roundtrip(model_id: str) -> None:
    model = sample_model(model_id)
    params, _options = SAMPLES[model_id]
    assert model.params == pytest.approx(params, abs=0)
    assert tuple(model.params) == model.param_names
    again = model_from_dict(model.to_dict())
    assert again.params == model.params and again.options == model.options
    assert type(again) is type(model)


@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_initial_params_are_the_identity(model_id: str) -> None:
    options = SAMPLES[model_id][1]
    model = make_model(model_id, None, **options)
    xy = np.random.default_rng(1).uniform(-1, 1, (20, 2))
    if model.projection == "perspective":
        np.testing.assert_allclose(model.distort(xy), xy, atol=1e-15)
    else:  # an angular model starts as the equidistant projection: r_d = theta
        r = np.hypot(xy[:, 0], xy[:, 1])
        np.testing.assert_allclose(model.distort(xy), xy * (np.arctan(r) / r)[:, None], atol=1e-15)


@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_rejects_wrong_number_of_parameters(model_id: str) -> None:
    params, options = SAMPLES[model_id]
    with pytest.raises(InvalidParameterError, match="takes"):
        make_model(model_id, [*params.values(), 0.0], **options)
    with pytest.raises(InvalidParameterError, match="missing"):
        make_model(model_id, dict(list(params.items())[1:]), **options)
    with pytest.raises(InvalidParameterError, match="unexpected"):
        make_model(model_id, {**params, "bogus": 1.0}, **options)


@pytest.mark.parametrize("model_id", MODEL_IDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "x", None])
def test_rejects_non_finite_parameters(model_id: str, bad: object) -> None:
    params, options = SAMPLES[model_id]
    name = next(iter(params))
    with pytest.raises(InvalidParameterError, match=name):
        make_model(model_id, {**params, name: bad}, **options)


@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_rejects_unknown_option(model_id: str) -> None:
    params, options = SAMPLES[model_id]
    with pytest.raises(InvalidParameterError, match="colour"):
        make_model(model_id, params, **options, colour="blue")


@pytest.mark.parametrize("model_id", MODEL_IDS)
@pytest.mark.parametrize("shape", [(3,), (4, 3), (2, 1)])
def test_rejects_wrong_point_shapes(model_id: str, shape: tuple[int, ...]) -> None:
    model = sample_model(model_id)
    with pytest.raises(ShapeError, match=r"\(\.\.\., 2\)"):
        model.distort(np.zeros(shape))
    with pytest.raises(ShapeError):
        model.undistort(np.zeros(shape))


def test_rejects_unknown_model_id() -> None:
    with pytest.raises(UnknownModelError, match="fisheye"):
        make_model("fisheye", {})


@pytest.mark.parametrize("model_id", [m for m in MODEL_IDS if issubclass(MODELS[m], RadialModel)])
def test_valid_radius_is_where_rd_stops_increasing(model_id: str) -> None:
    """Check valid_radius against a dense numerical scan of d(r f)/dr (independent of the root finder)."""
    params, options = SAMPLES[model_id]
    # Exaggerate the lens so that it turns over within r < 3.
    model = make_model(model_id, {k: 3 * v for k, v in params.items()}, **options)
    assert isinstance(model, RadialModel)
    r = np.linspace(0, 3, 300001)
    g = model.radial_function(r) + r * model.radial_derivative(r)
    first = r[np.argmax(g <= 0)] if (g <= 0).any() else 3.0
    assert model.valid_radius(3.0) == pytest.approx(first, abs=2e-5)
    # below the turn-over valid_radius is its cap; past it, the turn-over itself
    for cap in (0.1, 0.5 * first, 2.0 * first):
        assert model.valid_radius(cap) == pytest.approx(min(cap, first), abs=2e-5)


CLOSED_FORM = [m for m in MODEL_IDS if MODELS[m].closed_form_inverse]


def test_some_models_have_a_closed_form_inverse() -> None:
    assert {"piecewise", "r1r2"} <= set(CLOSED_FORM)


@pytest.mark.parametrize("model_id", CLOSED_FORM)
@pytest.mark.parametrize("strength", [1.0, 3.0])
def test_closed_form_inverse_matches_the_generic_solver(model_id: str, strength: float) -> None:
    """Every closed-form inverse against calib.models.iterative.invert_distortion (damped Newton on
    the forward model, an independent computation): the same points, the same validity,
    over the whole distorted image and, with the lens exaggerated, past its fold."""
    params, options = SAMPLES[model_id]
    model = make_model(model_id, {k: strength * v for k, v in params.items()}, **options)
    w, h = HD_SIZE
    rng = np.random.default_rng(11)
    pixels = rng.uniform([-0.5 - w / 2, -0.5 - h / 2], [1.5 * w, 1.5 * h], (4000, 2))
    xy_d = HD.normalized_from_pixels(pixels)
    closed, ok = model.undistort(xy_d)
    generic, converged = invert_distortion(model, xy_d)
    r = np.hypot(generic[..., 0], generic[..., 1])
    inside = converged & (r < model.valid_radius() * (1 - 1e-9))
    assert inside.sum() > 500  # hundreds of points are compared
    # where the solver finds a root inside the valid radius, the closed form finds it too
    assert ok[inside].all()
    # 1e-12 normalized is ~1e-9 px at fx = 1000 (relative beyond r = 1: an angular
    # lens's perspective radius grows without bound towards 90 degrees)
    error = np.abs(closed[inside] - generic[inside]).max(axis=1) / np.maximum(1.0, r[inside])
    assert error.max() <= 1e-12
    # and a point the closed form calls valid is a root of the forward model
    back = model.distort(closed[ok])
    assert np.abs(back - xy_d[ok]).max() <= 1e-12


@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_points_beyond_valid_radius_are_reported_not_folded(model_id: str) -> None:
    params, options = SAMPLES[model_id]
    model = make_model(model_id, {k: 3 * v for k, v in params.items()}, **options)
    r_valid = model.valid_radius()
    assert math.isfinite(r_valid)
    # The largest distorted radius any valid point reaches; go 10% past it.
    edge = model.distort(np.array([[r_valid, 0.0]]))[0, 0]
    xy_d = np.array([[edge * 1.1, 0.0], [0.0, edge * 1.1], [edge * 0.5, 0.0]])
    back, ok = model.undistort(xy_d)
    assert ok.tolist() == [False, False, True]
    assert np.isnan(back[:2]).all()
    assert np.hypot(*back[2]) < r_valid


@pytest.mark.parametrize("model_id", MODEL_IDS)
def test_opencv_coefficients_reproduce_the_model(model_id: str) -> None:
    """Where a model says it is OpenCV's distCoeffs, cv2.projectPoints with them must agree."""
    import cv2

    model = sample_model(model_id)
    coeffs = model.opencv_coefficients()
    assert (coeffs is not None) == MODELS[model_id].opencv_expressible
    if coeffs is None:
        return
    obj = np.concatenate(
        [np.random.default_rng(5).uniform(-1, 1, (50, 2)), np.ones((50, 1))], axis=1
    )
    ref, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), HD.K, coeffs)
    ours = HD.pixels_from_normalized(model.distort(obj[:, :2]))
    assert np.abs(ours - ref.reshape(-1, 2)).max() <= 1e-9
