"""Figure 1 of the report: the lens itself, f(r) of a perspective profile or h(theta) of an angular one.

``radial``: every fit's f(r) over [0, the farthest corner's undistorted radius], with
the knots, r2, the data reach and the valid radius marked, and each fit's radial
displacement from the reference in pixels. ``angular`` (a wide-angle profile, whose
f(r) is infinite at 90 degrees): the same in the angle from the axis, h(theta) =
r_d / theta over [0, the farthest corner's angle], with the knots, theta2, the
data's largest angle and the valid angle. Drawn by :func:`lens_figure` inside
:func:`calib.report.figures.draw_figures`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from calib.camera import FloatArray
from calib.models import AngularModel, LensModel, RadialModel
from calib.report.axes import new_figure, png_bytes
from calib.report.context import Context
from calib.report.document import Figure

#: Samples of f(r) between 0 and the corner radius.
RADIAL_SAMPLES = 600


def lens_figure(ctx: Context) -> Figure:
    """Figure 1: h(theta) for an angular profile, f(r) otherwise."""
    return _angular_figure(ctx) if ctx.angular else _radial_figure(ctx)


def radial_function(model: LensModel, r: FloatArray) -> FloatArray:
    """The f(r) of a model at radii ``r`` (n,).

    Its radial part for radial models, otherwise ``|distort(r, 0)| / r`` on the
    x axis.
    """
    if isinstance(model, RadialModel):
        return np.asarray(model.radial_function(r), dtype=np.float64)
    xy = np.stack([r, np.zeros_like(r)], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.linalg.norm(model.distort(xy), axis=-1) / r
    return np.where(r > 0, f, 1.0)


def angle_function(model: LensModel, theta: FloatArray) -> FloatArray:
    """The h(theta) = r_d / theta of a model at angles ``theta`` (n,) from the axis (radians).

    Its own for angular models; for any other the distorted radius of the ray at
    ``theta`` (on the x axis) over ``theta``, NaN beyond the model's valid field
    (a perspective lens has none at 90 degrees).
    """
    if isinstance(model, AngularModel):
        return np.asarray(model.angle_function(theta), dtype=np.float64)
    rays = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)
    xy_d, ok = model.distort_rays(rays)
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.linalg.norm(xy_d, axis=-1) / theta
    return np.where(theta > 0, np.where(ok, h, np.nan), 1.0)


def _angular_figure(ctx: Context) -> Figure:
    """Figure 1 of a wide-angle profile: h(theta) per model and the displacement in pixels."""
    assert ctx.theta_corner is not None
    fig, ax, dax, compare = _lens_panels(
        ctx,
        np.linspace(0.0, ctx.theta_corner, RADIAL_SAMPLES),
        angle_function,
        angular_markers(ctx),
        ctx.theta_points,
        "angle from the optical axis θ (degrees)",
        shown=np.degrees,
    )
    deg = math.degrees(ctx.theta_corner)
    ref_name, ref_K, _ = ctx.reference
    ax.set_ylabel("h(θ) = r_d / θ")
    ax.set_title("h(θ) per model")
    ax.legend(fontsize=8, loc="lower left")
    caption = (
        f"h(θ) over [0, {deg:.1f}°], the angle from the optical axis of the farthest image "
        "corner's ray: an angular lens images a ray θ off axis at the distorted radius "
        "r_d = θ·h(θ) (h = 1: the equidistant projection). Grey: beyond the calibration's "
        "largest angle, where the model extrapolates. "
    )
    if compare:
        dax.set_ylabel(f"radial displacement minus {ref_name}'s (px)")
        dax.set_title(f"difference from {ref_name}, in pixels (α·θ·Δh)")
        caption += (
            f"Right: each model's distorted radius minus that of {ref_name}, in pixels "
            f"(α = {ref_K.alpha:.1f} px); a perspective model ends before 90°."
        )
    else:
        dax.set_ylabel("departure from equidistant (px)")
        dax.set_title("how far the lens departs from r_d = θ, in pixels (α·θ·(h − 1))")
        caption += f"Right: that departure in pixels (α = {ref_K.alpha:.1f} px)."
    return Figure("angular", "1. Angular distortion h(θ)", caption, png_bytes(fig))


def angular_markers(ctx: Context) -> list[tuple[float, str, str, str]]:
    """``(theta, label, colour, line style)`` of the knots, theta2, data reach and valid angle."""
    model = ctx.primary.model
    out: list[tuple[float, str, str, str]] = []
    knots = model.knots if isinstance(model, AngularModel) else np.empty(0)
    for i, k in enumerate(knots, start=1):
        out.append((float(k), f"θ{i}", "#555555", ":"))
    theta2 = model.options.get("theta2")
    if theta2 is not None:
        n = len(knots) + 1
        out.append((float(theta2), f"θ{n} = θ2" if n > 2 else "θ2", "#555555", "--"))
    if ctx.theta_points is not None and (
        theta2 is None or abs(ctx.theta_points - float(theta2)) > 1e-9
    ):
        out.append((ctx.theta_points, "largest data angle", "#555555", "--"))
    valid = float(model.valid_angle())
    if ctx.theta_corner is not None and (valid < ctx.theta_corner or not ctx.corners_in_field):
        out.append((valid, "valid angle", "#B00020", "-"))
    return out


def _lens_panels(
    ctx: Context,
    x: FloatArray,
    function: Any,
    markers: list[tuple[float, str, str, str]],
    reach: float | None,
    xlabel: str,
    shown: Any = None,
) -> tuple[Any, Any, Any, bool]:
    """The two panels of figure 1: each fit's ``function(model, x)`` and its displacement.

    The displacement is ``alpha x`` times the difference from the reference's
    function (from 1 with nothing to compare), in pixels. ``markers`` are vertical lines at values of ``x``, ``reach`` the data's extent
    (shaded beyond); ``shown`` maps ``x`` to the axis unit (e.g. degrees).
    """
    fig, (ax, dax) = new_figure(4.6, ncols=2, width_ratios=(1.25, 1.0))
    _, ref_K, ref_model = ctx.reference
    if shown is None:
        shown = _same
    axis = shown(x)
    # with nothing to compare, the right panel is the lens's own displacement (ref = 1)
    compare = ctx.truth is not None or len(ctx.fits) > 1
    c_ref = function(ref_model, x) if compare else np.ones_like(x)
    if ctx.truth is not None:
        ax.plot(axis, c_ref, color="black", lw=2.4, alpha=0.35, label="truth")
    for fit in ctx.fits:
        c = function(fit.model, x)
        primary = fit is ctx.primary
        style: dict[str, Any] = {"color": fit.colour, "lw": 1.8 if primary else 1.1}
        label = fit.name + (" (profile)" if primary and len(ctx.fits) > 1 else "")
        ax.plot(axis, c, label=label, **style)
        dax.plot(axis, ref_K.alpha * x * (c - c_ref), label=fit.name, **style)
    for a in (ax, dax):
        for value, _, colour, ls in markers:
            a.axvline(shown(value), color=colour, ls=ls, lw=0.9)
        if reach is not None and reach < x[-1]:
            a.axvspan(shown(reach), axis[-1], color="#999999", alpha=0.12, lw=0)
        a.set_xlim(0.0, axis[-1])
        a.set_xlabel(xlabel)
        a.grid(alpha=0.3)
    for value, text, colour, _ in markers:
        ax.annotate(
            text,
            (shown(value), 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(2, -2),
            textcoords="offset points",
            va="top",
            fontsize=8,
            color=colour,
            rotation=90,
        )
    return fig, ax, dax, compare


def _same(value: Any) -> Any:
    return value


def _radial_figure(ctx: Context) -> Figure:
    fig, ax, dax, compare = _lens_panels(
        ctx,
        np.linspace(0.0, ctx.r_corner, RADIAL_SAMPLES),
        radial_function,
        _radial_markers(ctx),
        ctx.r_points,
        "undistorted radius r (normalized)",
    )
    ref_name, ref_K, _ = ctx.reference
    ax.set_ylabel("f(r) = r_d / r")
    ax.set_title("f(r) per model")
    ax.legend(fontsize=8, loc="lower left")
    caption = (
        f"f(r) over [0, {ctx.r_corner:.4g}], the undistorted radius of the farthest image corner. "
        "Grey: beyond the farthest calibration point, where the model extrapolates. "
    )
    if compare:
        dax.set_ylabel(f"radial displacement minus {ref_name}'s (px)")
        dax.set_title(f"difference from {ref_name}, in pixels (α·r·Δf)")
        caption += (
            f"Right: each model's radial displacement minus that of {ref_name}, in pixels "
            f"(α = {ref_K.alpha:.1f} px)."
        )
    else:
        dax.set_ylabel("radial displacement (px)")
        dax.set_title("how far the lens moves a point, in pixels (α·r·(f − 1))")
        caption += (
            f"Right: the distortion in pixels (α = {ref_K.alpha:.1f} px); negative is barrel."
        )
    return Figure("radial", "1. Radial distortion f(r)", caption, png_bytes(fig))


def _radial_markers(ctx: Context) -> list[tuple[float, str, str, str]]:
    """``(r, label, colour, line style)`` of the profile's knots, r2, data reach, valid radius."""
    model = ctx.primary.model
    out: list[tuple[float, str, str, str]] = []
    if isinstance(model, RadialModel):
        for i, k in enumerate(model.knots, start=1):
            out.append((float(k), f"r{i}", "#555555", ":"))
    r2 = model.options.get("r2")
    if r2 is not None:
        n = len(model.knots) + 1 if isinstance(model, RadialModel) else 2
        out.append((float(r2), "r2" if n == 2 else f"r{n} = r2", "#555555", "--"))
    if ctx.r_points is not None and (r2 is None or abs(ctx.r_points - float(r2)) > 1e-9):
        out.append((ctx.r_points, "farthest point", "#555555", "--"))
    valid = float(model.valid_radius(ctx.r_corner))
    if valid < ctx.r_corner:
        out.append((valid, "valid radius", "#B00020", "-"))
    return out
