"""The host half of docker/smoke-test.sh, checked without a container.

The smoke test itself needs root and podman and takes minutes (CI runs it beside
`make test`); these catch in seconds what would break it on the host side: the
simulator's API and images the detector accepts.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from calib.targets import ChessboardTarget, decode_image, parse_pattern

SCRIPT = Path(__file__).resolve().parents[2] / "docker" / "smoke_client.py"


@pytest.fixture(scope="module")
def smoke_client() -> ModuleType:
    spec = importlib.util.spec_from_file_location("smoke_client", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_simulated_views_are_detected(smoke_client: ModuleType) -> None:
    pngs = smoke_client.synthetic_pngs(3)
    assert len(pngs) == 3
    pattern = parse_pattern(smoke_client.PATTERN)
    board = ChessboardTarget(pattern, 1.0)
    for name, data in pngs:
        image = decode_image(data, name)
        assert image.shape[::-1] == smoke_client.IMAGE_SIZE
        detection = board.detect(image, name)
        assert detection.corners is not None, f"{name}: {detection}"
        assert len(detection.corners) == pattern[0] * pattern[1]


def test_views_differ_between_counts(smoke_client: ModuleType) -> None:
    # The job interrupted by SIGTERM uses 12 views, the first one 8: different poses,
    # so its corners are not already stored and it cannot finish before the signal.
    eight = smoke_client.simulated_camera(8).rvecs
    twelve = smoke_client.simulated_camera(12).rvecs
    same = sum(any(np.allclose(r, q) for q in eight) for r in twelve)
    assert same <= 1


def test_refuses_anything_but_loopback(
    smoke_client: ModuleType, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(
        sys, "argv", ["smoke_client.py", "calibrate", "http://10.0.0.1:8000", "--token", "t"]
    )
    with pytest.raises(SystemExit, match=r"only talks to 127\.0\.0\.1"):
        smoke_client.main()
