"""Model selection by the geometric AIC and MDL (seed eqs. 9-11, model.md section 6).

    GAIC(S) = J(S) + 2 (d N + p) eps^2
    GMDL(S) = J(S) - (d N + p) eps^2 ln((eps / L)^2)
    eps^2   = J(S0) / (d_c N - p0)

with the conventions that reproduce the seed's published values: N the number
of feature points over all views, d = d_c = 1, p the number of distortion
parameters of the model, S0 = ``r2r4`` with p0 = 2, L the image width in
pixels, natural logarithm. Smaller is better for both.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from calib.errors import InvalidParameterError

#: The reference model S0 whose residual estimates the noise level.
REFERENCE_MODEL = "r2r4"
#: Codimension d of the data (and d_c of the noise estimate), per model.md 6.
CODIMENSION = 1


class Fit(Protocol):
    """What selection needs from a fit: residual J, point count N, distortion dof p."""

    @property
    def J(self) -> float: ...

    @property
    def N(self) -> int: ...

    @property
    def p(self) -> int: ...


def noise_variance(J_ref: float, N: int, p_ref: int = 2, d: int = CODIMENSION) -> float:
    """``eps^2 = J(S0) / (d N - p0)`` (seed eq. 11).

    Raises:
        InvalidParameterError: ``d N <= p0`` or a negative residual.
    """
    dof = d * N - p_ref
    if dof <= 0:
        raise InvalidParameterError(f"noise estimate needs d*N > p0, got N={N}, p0={p_ref}")
    if not (math.isfinite(J_ref) and J_ref >= 0):
        raise InvalidParameterError(f"reference residual must be finite and >= 0, got {J_ref}")
    return J_ref / dof


def gaic(J: float, N: int, p: int, eps2: float, d: int = CODIMENSION) -> float:
    """Geometric AIC ``J + 2 (d N + p) eps^2`` (seed eq. 9)."""
    return J + 2.0 * (d * N + p) * eps2


def gmdl(J: float, N: int, p: int, eps2: float, L: float, d: int = CODIMENSION) -> float:
    """Geometric MDL ``J - (d N + p) eps^2 ln(eps^2 / L^2)`` (seed eq. 10).

    Raises:
        InvalidParameterError: ``L <= 0`` or ``eps2 <= 0`` (the logarithm is undefined).
    """
    if not (L > 0 and eps2 > 0):
        raise InvalidParameterError(f"GMDL needs eps^2 > 0 and L > 0, got eps^2={eps2}, L={L}")
    return J - (d * N + p) * eps2 * math.log(eps2 / (L * L))


@dataclass(frozen=True)
class Selection:
    """Scores of a set of fits and the winner of each criterion."""

    gaic: dict[str, float]
    gmdl: dict[str, float]
    eps2: float
    reference: str
    L: float

    @property
    def gaic_winner(self) -> str:
        return min(self.gaic, key=self.gaic.__getitem__)

    @property
    def gmdl_winner(self) -> str:
        return min(self.gmdl, key=self.gmdl.__getitem__)

    def winner_among(self, keys: set[str] | list[str]) -> str:
        """The GAIC winner restricted to ``keys``."""
        candidates = [k for k in self.gaic if k in set(keys)]
        if not candidates:
            raise InvalidParameterError(f"no fit among {sorted(keys)} to choose from")
        return min(candidates, key=self.gaic.__getitem__)

    def to_dict(self) -> dict[str, Any]:
        return {
            "gaic": self.gaic_winner,
            "gmdl": self.gmdl_winner,
            "eps2": self.eps2,
            "reference": self.reference,
            "L": self.L,
            "scores": {k: {"gaic": self.gaic[k], "gmdl": self.gmdl[k]} for k in self.gaic},
        }


def select(fits: Mapping[str, Fit], L: float, reference: str = REFERENCE_MODEL) -> Selection:
    """Score every fit by GAIC and GMDL with the noise level from ``reference``.

    Args:
        fits: fits by key; all on the same correspondences (same N).
        L: reference length, the image width in pixels.
        reference: key of the reference model S0 in ``fits``.

    Returns:
        A :class:`Selection`.

    Raises:
        InvalidParameterError: ``reference`` missing, or fits on different N.

    Example:
        >>> from types import SimpleNamespace as F
        >>> s = select({"r2r4": F(J=100.0, N=102, p=2), "piecewise": F(J=90.0, N=102, p=3)}, 640)
        >>> s.eps2, s.gaic_winner
        (1.0, 'piecewise')
    """
    if reference not in fits:
        raise InvalidParameterError(
            f"reference model {reference!r} not among the fits {sorted(fits)}"
        )
    ref = fits[reference]
    counts = {k: f.N for k, f in fits.items()}
    if len(set(counts.values())) != 1:
        raise InvalidParameterError(f"fits must share the same points, got N per fit {counts}")
    eps2 = noise_variance(ref.J, ref.N, ref.p)
    return Selection(
        gaic={k: gaic(f.J, f.N, f.p, eps2) for k, f in fits.items()},
        gmdl={k: gmdl(f.J, f.N, f.p, eps2, L) for k, f in fits.items()},
        eps2=eps2,
        reference=reference,
        L=float(L),
    )
