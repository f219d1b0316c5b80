"""The seed's experiment (model.md section 7): noise draws on a virtual camera, every model fitted.

:func:`run_trials` calibrates a :class:`~calib.simulate.VirtualCamera` on ``trials``
independent noise draws with ``model="all"`` and tabulates, per fit, the mean and
standard deviation of the fitted parameters, the RMS, the f(r) error against the
truth and the straight-lines figures (:mod:`calib.simulate`), with how often GAIC
and GMDL chose each fit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from calib.calibration.calibrate import calibrate
from calib.calibration.results import ModelComparison
from calib.errors import InvalidParameterError
from calib.models.keys import ALL_FITS
from calib.progress import Progress
from calib.simulate import VirtualCamera, largest_radius, radial_error, straight_lines


@dataclass(frozen=True)
class TrialStats:
    """Mean and standard deviation over trials of one fit's figures."""

    mean: dict[str, float]
    std: dict[str, float]

    def to_dict(self) -> dict[str, Any]:
        return {"mean": dict(self.mean), "std": dict(self.std)}


@dataclass(frozen=True)
class SimulationReport:
    """The table of :func:`run_trials`: per fit key, statistics over the trials.

    Figures per fit: the intrinsics and distortion parameters, ``rms``,
    ``f_error`` (largest |f_fit - f_true| over [0, r2]), the straight-lines
    ``max_deviation_px`` and ``max_bow_px``, and how often GAIC and GMDL chose it.
    """

    camera: str
    trials: int
    noise: float
    truth: dict[str, Any]
    stats: dict[str, TrialStats]
    gaic_wins: dict[str, int] = field(default_factory=dict)
    gmdl_wins: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "camera": self.camera,
            "trials": self.trials,
            "noise": self.noise,
            "truth": self.truth,
            "fits": {k: s.to_dict() for k, s in self.stats.items()},
            "gaic_wins": dict(self.gaic_wins),
            "gmdl_wins": dict(self.gmdl_wins),
        }

    def table(self) -> str:
        """A Markdown table: one row per fit, mean ± std of every figure."""
        rows = [
            "| fit | RMS (px) | f(r) error | line dev. (px) | line bow (px) | GAIC/GMDL wins "
            "| parameters |",
            "|---|---|---|---|---|---|---|",
        ]
        for key, s in self.stats.items():
            params = ", ".join(
                f"{n} {s.mean[n]:.5g} ± {s.std[n]:.2g}"
                for n in s.mean
                if n not in ("rms", "f_error", "max_deviation_px", "max_bow_px")
            )
            rows.append(
                f"| {key} | {s.mean['rms']:.4f} ± {s.std['rms']:.4f} "
                f"| {s.mean['f_error']:.2e} ± {s.std['f_error']:.1e} "
                f"| {s.mean['max_deviation_px']:.3f} "
                f"| {s.mean['max_bow_px']:.3f} "
                f"| {self.gaic_wins.get(key, 0)}/{self.gmdl_wins.get(key, 0)} | {params} |"
            )
        return "\n".join(rows)


def run_trials(
    camera: VirtualCamera,
    trials: int = 8,
    seed: int = 0,
    noise: float | None = None,
    fits: Sequence[str] | None = None,
    progress: Progress | None = None,
) -> SimulationReport:
    """The seed's experiment: ``trials`` noise draws, every model fitted on each.

    Args:
        camera: the virtual camera (e.g. :func:`virtual_camera`).
        trials: number of independent noise draws.
        seed: seed of the random generator (the table is reproducible).
        noise: pixel noise std; default the camera's own.
        fits: fit keys to tabulate; default all of ``model="all"``.
        progress: called with ``("trial i/n", fraction done)``.

    Returns:
        A :class:`SimulationReport`.
    """
    if trials < 1:
        raise InvalidParameterError(f"trials must be >= 1, got {trials}")
    sigma = camera.noise if noise is None else float(noise)
    keys = list(fits) if fits is not None else list(ALL_FITS)
    rng = np.random.default_rng(seed)
    samples: dict[str, list[dict[str, float]]] = {k: [] for k in keys}
    gaic_wins: dict[str, int] = {}
    gmdl_wins: dict[str, int] = {}
    r_true = largest_radius(camera)
    for trial in range(trials):
        if progress:
            progress(f"trial {trial + 1}/{trials}", trial / trials)
        comparison = calibrate(camera.views(sigma, rng), camera.image_size, "all")
        assert isinstance(comparison, ModelComparison)
        sel = comparison.selection
        gaic_wins[sel["gaic"]] = gaic_wins.get(sel["gaic"], 0) + 1
        gmdl_wins[sel["gmdl"]] = gmdl_wins.get(sel["gmdl"], 0) + 1
        for key in keys:
            fit = comparison.fits.get(key)
            if fit is None:
                continue
            row = {**fit.intrinsics.to_dict(), **fit.model.params, "rms": fit.rms}
            row["f_error"] = radial_error(fit.model, camera.model, r_true)
            row.update(straight_lines(camera, fit.intrinsics, fit.model))
            samples[key].append(row)
    if progress:
        progress("trials", 1.0)
    stats = {
        k: TrialStats(
            {n: float(np.mean([s[n] for s in rows])) for n in rows[0]},
            {
                n: float(np.std([s[n] for s in rows], ddof=1)) if len(rows) > 1 else 0.0
                for n in rows[0]
            },
        )
        for k, rows in samples.items()
        if rows
    }
    truth = {"intrinsics": camera.intrinsics.to_dict(), **camera.model.to_dict()}
    return SimulationReport(camera.name, trials, sigma, truth, stats, gaic_wins, gmdl_wins)
