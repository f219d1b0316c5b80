"""The report's words: the summary rows, the warnings and the tables (as data, not HTML)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from calib.calibration.verdict import Verdict
from calib.jsonsafe import finite_or_none
from calib.models import LensModel
from calib.report.context import Context, number_dict
from calib.report.document import Cell, Row, Table


def summary(ctx: Context) -> list[tuple[str, str]]:
    """The report's summary as ``(label, text)`` rows: model, size, intrinsics, parameters, fit."""
    p, q = ctx.profile, ctx.profile.quality
    K = p.intrinsics
    rows = [
        ("model", _model_text(ctx.primary.name, p.model)),
        ("image size", f"{p.width} x {p.height}"),
        (
            "intrinsics",
            f"α {K.alpha:.3f}, β {K.beta:.3f}, γ {K.gamma:.4f}, u0 {K.u0:.3f}, v0 {K.v0:.3f}",
        ),
        ("parameters", ", ".join(f"{n} {v:.6g}" for n, v in p.model.params.items())),
    ]
    res = ctx.primary.result
    rms = res.rms if res is not None else finite_or_none(q.get("rms"))
    if rms is not None:
        n = res.N if res is not None else q.get("N")
        views = len(res.views) if res is not None else len(number_dict(q.get("per_view_rms")))
        rows.append(("RMS", f"{rms:.4f} px over {n} points (inliers) in {views} views"))
    rms_all = res.rms_all if res is not None else finite_or_none(q.get("rms_all"))
    n_out = res.n_outliers if res is not None else q.get("n_outliers")
    if rms_all is not None and n_out is not None:
        rows.append(
            (
                "outliers",
                f"{n_out} corners rejected (red crosses in 3a); RMS over all corners "
                f"{rms_all:.4f} px",
            )
        )
    if ctx.angular:
        rows.extend(_field_rows(ctx))
    else:
        valid = float(p.model.valid_radius(ctx.r_corner))
        rows.append(
            (
                "valid radius",
                "to the image corners"
                if valid >= ctx.r_corner
                else f"{valid:.4g} (corners at {ctx.r_corner:.4g})",
            )
        )
        if ctx.r_points is not None:
            rows.append(
                ("data reach", f"{100 * ctx.r_points / ctx.r_corner:.0f}% of the corner radius")
            )
    if res is not None:
        c = res.convergence
        rows.append(
            (
                "optimiser",
                f"{'converged' if c.success else 'NOT converged'}: {stop_reason(c.status)} "
                f"({c.nfev} evaluations, {c.seconds:.2f} s)",
            )
        )
    return rows


def _field_rows(ctx: Context) -> list[tuple[str, str]]:
    """The projection and the field in degrees of an angular (wide-angle) profile."""
    assert ctx.theta_corner is not None
    corner = math.degrees(ctx.theta_corner)
    valid = math.degrees(ctx.profile.model.valid_angle())
    rows = [
        (
            "projection",
            "angular: a ray θ from the optical axis is imaged at the distorted radius "
            "r_d = θ·h(θ) (rays at 90° and beyond included)",
        ),
        (
            "field",
            f"the farthest image corner's ray is {corner:.1f}° from the axis"
            if ctx.corners_in_field
            else f"the image corners have no valid ray: the field ends at {valid:.1f}°",
        ),
        (
            "valid angle",
            f"{valid:.1f}°, beyond the image corners"
            if ctx.corners_in_field and valid >= ctx.theta_corner
            else f"{valid:.1f}°, inside the image",
        ),
    ]
    if ctx.theta_points is not None:
        rows.append(
            (
                "data reach",
                f"{math.degrees(ctx.theta_points):.1f}° from the axis "
                f"({100 * ctx.theta_points / ctx.theta_corner:.0f}% of the corners' angle)",
            )
        )
    return rows


#: Why the refinement stopped, in words, by scipy.optimize.least_squares' status code (the
#: solver's own message names tolerances and conditions, not what they mean for the fit).
STOP_REASONS = {
    -1: "the solver was given improper input",
    0: "stopped at the cap on evaluations before settling",
    1: "the gradient vanished (gtol): at an optimum",
    2: "the cost stopped decreasing (ftol): at an optimum",
    3: "the parameters stopped moving (xtol): at an optimum",
    4: "the cost and the parameters both settled (ftol, xtol): at an optimum",
}


def stop_reason(status: int) -> str:
    """Why the refinement stopped, in words (:data:`STOP_REASONS`)."""
    return STOP_REASONS.get(status, f"solver status {status}")


def _model_text(name: str, model: LensModel) -> str:
    """``"piecewise-3 (piecewise: segments 3, r2 0.5237)"``."""
    options = ", ".join(
        f"{k} {v:.6g}" if isinstance(v, float) else f"{k} {v}" for k, v in model.options.items()
    )
    detail = f"{model.id}: {options}" if options else model.id
    return name if detail == name else f"{name} ({detail})"


def verdict(ctx: Context) -> Verdict | None:
    """The quality gate's verdict on the profile's fit.

    The result's, else the one the profile's quality records.
    """
    res = ctx.primary.result
    if res is not None and res.verdict is not None:
        return res.verdict
    stored = ctx.profile.quality.get("verdict")
    if isinstance(stored, dict):
        try:
            return Verdict.from_dict(stored)
        except (KeyError, TypeError, ValueError):
            return None
    return None


def warnings(ctx: Context) -> list[str]:
    """The report's warnings, one sentence each (e.g. a valid radius inside the image)."""
    out = []
    model = ctx.primary.model
    valid = float(model.valid_radius(ctx.r_corner))
    if ctx.angular:
        out.extend(_field_warnings(ctx))
    elif valid < ctx.r_corner:
        out.append(
            f"r·f(r) stops increasing at r = {valid:.4g}, inside the image (corner radius "
            f"{ctx.r_corner:.4g}): pixels beyond it have no valid undistortion."
        )
    res = ctx.primary.result
    if res is None and any(f.result is not None for f in ctx.fits):
        out.append(
            "The result given holds no fit equal to the profile (model, parameters, intrinsics): "
            "it is drawn beside the profile, but the residuals shown cannot be the profile's."
        )
    if res is not None and not res.convergence.success:
        out.append(f"The optimiser did not converge: {stop_reason(res.convergence.status)}.")
    if not ctx.angular and ctx.r_points is not None and ctx.r_points < 0.7 * ctx.r_corner:
        out.append(
            f"The calibration points reach only {100 * ctx.r_points / ctx.r_corner:.0f}% of the "
            "corner radius: the outer image is extrapolated. Add views with the board near the "
            "corners."
        )
    if res is not None and len(res.views) > 1:
        rms = np.array([v.rms for v in res.views])
        worst = int(np.argmax(rms))
        if rms[worst] > 3.0 * float(np.median(rms)):
            out.append(
                f"View {res.views[worst].name} has an RMS of {rms[worst]:.3g} px, over three "
                "times the median: check its detection."
            )
    return out


def _field_warnings(ctx: Context) -> list[str]:
    """The warnings of an angular profile's field: a valid angle inside it, little reach."""
    assert ctx.theta_corner is not None
    out = []
    valid = float(ctx.primary.model.valid_angle())
    corner = math.degrees(ctx.theta_corner)
    if valid < ctx.theta_corner or not ctx.corners_in_field:
        corners = f"corners at {corner:.1f}°" if ctx.corners_in_field else "before the corners"
        out.append(
            f"θ·h(θ) stops increasing at θ = {math.degrees(valid):.1f}°, inside the image "
            f"({corners}): pixels beyond it have no valid ray."
        )
    if ctx.theta_points is not None and ctx.theta_points < 0.7 * ctx.theta_corner:
        out.append(
            f"The calibration points reach only {math.degrees(ctx.theta_points):.1f}° from the "
            f"axis, the image corners {corner:.1f}°: the outer field is extrapolated. Add "
            "views with the board near the corners."
        )
    return out


def tables(ctx: Context) -> list[Table]:
    """The model-selection table, and the standard deviations where they are known."""
    out = [_selection_table(ctx)]
    std = _std_table(ctx)
    if std is not None:
        out.append(std)
    return out


def _selection_table(ctx: Context) -> Table:
    sel = ctx.comparison.selection if ctx.comparison is not None else {}
    head = ("fit", "p", "N", "J (px²)", "RMS (px)", "GAIC", "GMDL", "chosen by")
    rows = []
    for fit in ctx.fits:
        res = fit.result
        q = ctx.profile.quality if res is None else {}
        chosen = [k.upper() for k in ("gaic", "gmdl") if sel.get(k) == fit.name]
        if sel.get("auto") == fit.name:
            chosen.append("auto")
        if fit is ctx.primary:
            chosen.append("profile")
        if res is not None and not res.usable:
            chosen.append(f"NOT USABLE: {res.unusable_reason}")
        elif res is not None and res.verdict is not None and res.verdict.status != "pass":
            chosen.append(f"gate: {res.verdict.status}")
        texts = [
            str(res.p if res is not None else len(fit.model.param_names)),
            str(res.N if res is not None else q.get("N", "–")),
            _cell(res.J if res is not None else q.get("J"), ".4f"),
            _cell(res.rms if res is not None else q.get("rms"), ".5f"),
            _cell(res.gaic if res is not None else q.get("gaic"), ".4f"),
            _cell(res.gmdl if res is not None else q.get("gmdl"), ".4f"),
            ", ".join(chosen),
        ]
        best = fit.name in (sel.get("gaic"), sel.get("auto"))
        cells = (Cell(fit.name, fit.colour), *(Cell(x) for x in texts))
        unusable = res is not None and not res.usable
        rows.append(Row(cells, "unusable" if unusable else "winner" if best else ""))
    failed = ctx.comparison.failed if ctx.comparison is not None else {}
    for key, reason in failed.items():
        rows.append(Row((Cell(key), Cell(f"failed: {reason}")), "failed"))
    if sel:
        note = (
            f"Noise ε² = {float(sel['eps2']):.5g} px² estimated from {sel['reference']}; "
            f"L = {float(sel['L']):.0f} px. Smaller GAIC and GMDL are better; 'auto' is the "
            "GAIC winner among usable models with a closed-form inverse that the quality gate "
            "does not fail. A fit that folds inside its own points stays in the table, with "
            "its J, marked not usable. Every fit is on the same inliers (the outliers of r2r4)."
        )
    else:
        note = (
            "One model was fitted: GAIC and GMDL compare models, so they need a calibration "
            "with model=all or auto."
        )
    return Table("Model selection", head, tuple(rows), note)


def _std_table(ctx: Context) -> Table | None:
    """One row per fit: every intrinsic and distortion parameter as ``value ± std``."""
    fits = [(f, f.result.std) for f in ctx.fits if f.result is not None]
    if not fits:
        profile_std = number_dict(ctx.profile.quality.get("std"))
        if not profile_std:
            return None
        fits = [(ctx.primary, profile_std)]
    intrinsic_names = tuple(ctx.primary.intrinsics.to_dict())
    rows = []
    for fit, std in fits:
        intr = fit.intrinsics.to_dict()
        dist = [f"{n} {_with_std(v, std.get(n))}" for n, v in fit.model.params.items()]
        r2 = fit.model.options.get("r2")
        if r2 is not None:
            dist.append(f"r2 {float(r2):.6g} (from the points)")
        theta2 = fit.model.options.get("theta2")
        if theta2 is not None:
            dist.append(f"theta2 {math.degrees(float(theta2)):.2f}° (from the points)")
        cells = (
            Cell(fit.name, fit.colour),
            *(Cell(_with_std(intr[n], std.get(n))) for n in intrinsic_names),
            Cell("\n".join(dist)),
        )
        rows.append(Row(cells))
    return Table(
        "Parameters and standard deviations",
        ("fit", *intrinsic_names, "distortion"),
        tuple(rows),
        "Standard deviations from σ²(JᵀJ)⁻¹ at the optimum, σ² the residual variance per "
        "coordinate.",
        css_class="std",
    )


def _with_std(value: float, std: float | None) -> str:
    """``value ± std`` with the value rounded one digit past the std's second significant one."""
    if std is None or not (math.isfinite(std) and std > 0):
        return f"{value:.6g}"
    decimals = max(0, 2 - math.floor(math.log10(std)))
    return f"{value:.{decimals}f} ± {std:.2g}"


def _cell(value: Any, fmt: str) -> str:
    x = finite_or_none(value)
    return "–" if x is None else format(x, fmt)
