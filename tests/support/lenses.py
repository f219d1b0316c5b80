"""Sample lenses for the tests: one moderate, valid parameter set per registered model.

Every model in the registry must have an entry here (test_models checks it), so
adding a model without adding it to the tests fails loudly.
"""

from __future__ import annotations

from typing import Any

from calib import Intrinsics
from calib.models import LensModel, make_model

# (params, options): each a realistic barrel lens on a 1920x1080, fx = 1000 camera.
SAMPLES: dict[str, tuple[dict[str, float], dict[str, Any]]] = {
    "r2r4": ({"k1": -0.30, "k2": 0.10}, {}),
    "r1r2": ({"k1": -0.05, "k2": -0.04}, {}),
    "piecewise": ({"f1": 0.95, "d1": -0.10, "f2": 0.82}, {"r2": 1.4}),
    "opencv5": ({"k1": -0.20, "k2": 0.05, "p1": 1e-3, "p2": -5e-4, "k3": -0.002}, {}),
}

HD = Intrinsics(alpha=1000.0, gamma=0.0, beta=1000.0, u0=959.5, v0=539.5)
HD_SIZE = (1920, 1080)


def sample_model(model_id: str) -> LensModel:
    params, options = SAMPLES[model_id]
    return make_model(model_id, params, **options)
