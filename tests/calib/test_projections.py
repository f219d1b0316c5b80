"""The compiled trigonometry of the angular projection against numpy's libm (calib.projections.angular).

tan_quadrant and angle_from_axis replace numba's library calls inside point
loops (so they vectorise); numpy's tan and arctan2 are the reference, on dense
grids including the octant boundaries and the ends of their ranges.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from calib.projections.angular import angle_from_axis, tan_quadrant


@nb.njit(cache=True)
def _tan_all(theta: np.ndarray) -> np.ndarray:
    out = np.empty_like(theta)
    for i in range(theta.size):
        out[i] = tan_quadrant(theta[i])
    return out


@nb.njit(cache=True)
def _angle_all(lateral: np.ndarray, z: np.ndarray) -> np.ndarray:
    out = np.empty_like(lateral)
    for i in range(lateral.size):
        out[i] = angle_from_axis(lateral[i], z[i])
    return out


def test_tan_quadrant_matches_numpy_to_two_ulp() -> None:
    theta = np.concatenate(
        [np.linspace(0.0, math.pi / 2, 1_000_001)[:-1], [1e-300, math.pi / 4, 1.5707963]]
    )
    ours, ref = _tan_all(theta), np.tan(theta)
    rel = np.abs(ours - ref) / np.maximum(np.abs(ref), 1e-300)
    assert rel.max() <= 2 * np.finfo(float).eps
    assert ours[0] == 0.0


def test_angle_from_axis_matches_arctan2_over_the_sphere() -> None:
    rng = np.random.default_rng(5)
    theta = np.concatenate(
        [rng.uniform(0.0, math.pi, 500_000), [0.0, math.pi / 4, math.pi / 2, math.pi]]
    )
    length = rng.uniform(1e-3, 1e3, theta.size)
    lateral, z = np.abs(np.sin(theta)) * length, np.cos(theta) * length
    lateral[-1] = 0.0  # straight backwards
    ours = _angle_all(lateral, z)
    np.testing.assert_allclose(ours, np.arctan2(lateral, z), rtol=0, atol=4.5e-16)
    assert _angle_all(np.zeros(1), np.zeros(1))[0] == 0.0
