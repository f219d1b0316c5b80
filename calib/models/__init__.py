"""The lens-model registry.

``MODELS`` maps a model id to its class; it is the only place that lists the
models. Adding a model is a class and an entry here.
"""

from __future__ import annotations

from typing import Any

from calib.errors import UnknownModelError
from calib.jsonread import shown
from calib.models.angular import AngularModel, KannalaBrandt
from calib.models.base import LensModel, ParamsLike, RadialModel
from calib.models.opencv5 import OpenCV5
from calib.models.piecewise import Piecewise
from calib.models.piecewise_theta import PiecewiseTheta
from calib.models.polynomial import R1R2, R2R4

MODELS: dict[str, type[LensModel]] = {
    cls.id: cls for cls in (R2R4, R1R2, Piecewise, OpenCV5, PiecewiseTheta, KannalaBrandt)
}


def model_class(model_id: str) -> type[LensModel]:
    """The class registered under ``model_id``.

    Raises:
        UnknownModelError: naming the id and the known ones.
    """
    try:
        return MODELS[model_id]
    except (KeyError, TypeError):
        raise UnknownModelError(
            f"unknown lens model {shown(model_id)}; known models: {sorted(MODELS)}"
        ) from None


def make_model(model_id: str, params: ParamsLike | None = None, **options: Any) -> LensModel:
    """Construct a lens model: the one way to build one.

    Args:
        model_id: a key of :data:`MODELS` (``r2r4``, ``r1r2``, ``piecewise``, ``opencv5``,
            and the angular ``piecewise-theta`` and ``kannala-brandt``).
        params: parameters by name (or a sequence in ``param_names`` order);
            None gives the model's initial (undistorted) parameters.
        **options: model options, e.g. ``r2`` and ``segments`` for ``piecewise``.

    Raises:
        UnknownModelError: unknown id.
        InvalidParameterError: missing, unexpected or non-finite parameters/options.

    Example:
        >>> m = make_model("piecewise", {"f1": 0.98, "d1": -0.05, "f2": 0.93}, r2=0.8)
        >>> round(float(m.radial_function(0.8)), 12)
        0.93
    """
    return model_class(model_id)(params, **options)


def model_from_dict(data: dict[str, Any]) -> LensModel:
    """Inverse of :meth:`LensModel.to_dict`."""
    return make_model(data["model"], data["params"], **data.get("options", {}))


__all__ = [
    "MODELS",
    "AngularModel",
    "LensModel",
    "RadialModel",
    "make_model",
    "model_class",
    "model_from_dict",
]
