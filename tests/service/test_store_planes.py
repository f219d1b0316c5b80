"""The store's measurement planes on SQLite and PostgreSQL: create or replace by name, whole;
every change of the active version (an import, a published calibration, activate, a
rollback) estimates the camera's planes again in its own transaction.

The planes are calib.planes estimates of the boards camera's view 0 (tests.support.boards);
what a re-estimation must give is the library's own refit under the new profile.
"""

from __future__ import annotations

import numpy as np
import pytest

from calib.models import make_model
from calib.planes import Plane, refit_plane
from calib.profiles import Profile
from service.errors import ConflictError, NotFoundError
from service.options import CalibrationOptions
from service.planes import PlaneOptions, estimate
from service.records import Upload
from service.store import Store
from service.store import planes as store_planes
from tests.support import boards
from tests.support.service import snapshot

OPTIONS = PlaneOptions(thickness=2.0, input_kind="points")


def _plane(profile: Profile, view: int = 0) -> Plane:
    v = boards.camera().views(0.2, np.random.default_rng(view))[view]
    return estimate(profile, v.object_points, v.image_points, OPTIONS)


@pytest.fixture
def cam(store: Store) -> str:
    """Camera ``c`` with version 1, the calibrated profile of tests.support.boards."""
    store.create_camera("c")
    store.add_profile_version("c", boards.fitted_profile().to_json(), "import")
    return "c"


def _put(store: Store, camera: str, name: str = "belt", view: int = 0) -> tuple[object, bool]:
    plane = _plane(boards.fitted_profile(), view)
    return store.put_plane(camera, name, plane.to_dict(), OPTIONS.to_dict(), 1)


def test_create_replace_list_delete(store: Store, cam: str) -> None:
    stored, created = store.put_plane(
        cam, "belt", _plane(boards.fitted_profile()).to_dict(), OPTIONS.to_dict(), 1
    )
    assert created and stored.profile_version == 1 and stored.history == [] and not stored.failure
    first = store.get_plane(cam, "belt")
    assert first.document == stored.document and first.options["thickness"] == 2.0
    _, created = _put(store, cam, view=1)
    assert not created and store.get_plane(cam, "belt").sha256 != first.sha256
    assert store.get_plane(cam, "belt").created_at == first.created_at
    _put(store, cam, "alpha")
    assert [p.name for p in store.list_planes(cam)] == ["alpha", "belt"]
    store.delete_plane(cam, "belt")
    assert [p.name for p in store.list_planes(cam)] == ["alpha"]
    with pytest.raises(NotFoundError, match="belt"):
        store.get_plane(cam, "belt")
    with pytest.raises(NotFoundError, match="belt"):
        store.delete_plane(cam, "belt")
    with pytest.raises(NotFoundError, match="nobody"):
        store.list_planes("nobody")


def test_a_plane_of_a_missing_camera_writes_nothing(store: Store) -> None:
    before = snapshot(store)
    with pytest.raises(NotFoundError, match="gone"):
        store.put_plane("gone", "belt", _plane(boards.fitted_profile()).to_dict(), {}, 1)
    assert snapshot(store) == before


def test_planes_per_camera_are_bounded(
    store: Store, cam: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(store_planes, "MAX_PLANES", 2)
    _put(store, cam, "a")
    _put(store, cam, "b")
    before = snapshot(store)
    with pytest.raises(ConflictError, match="2 planes"):
        _put(store, cam, "c")
    assert snapshot(store) == before
    assert not _put(store, cam, "a")[1]  # replacing one is not one more


def test_every_change_of_the_active_version_estimates_the_planes_again(
    store: Store, cam: str
) -> None:
    _put(store, cam)
    v1 = Plane.from_dict(store.get_plane(cam, "belt").document)
    # an import (a new version, made active)
    variant = boards.profile_variant(3)
    store.add_profile_version(cam, variant.to_json(), "import")
    p = store.get_plane(cam, "belt")
    expected = refit_plane(variant, v1)
    assert p.profile_version == 2 and p.failure is None
    np.testing.assert_allclose(Plane.from_dict(p.document).tvec, expected.tvec, rtol=1e-12)
    assert [(h["from_version"], h["version"]) for h in p.history] == [(1, 2)]
    assert p.history[0]["change"]["max_mm"] > 0
    # a rollback (activate): back to the pose of version 1, from the same view
    store.activate(cam, 1)
    p = store.get_plane(cam, "belt")
    assert p.profile_version == 1 and len(p.history) == 2
    np.testing.assert_allclose(Plane.from_dict(p.document).rvec, v1.rvec, atol=1e-9)
    # an import of a known document activates that version: estimated again under it
    store.import_profile_version(cam, variant.to_json())
    assert store.get_plane(cam, "belt").profile_version == 2
    # a published calibration (the job's end, in its own transaction)
    sid = store.register_server()
    job = store.create_job(cam, CalibrationOptions(), "images", [Upload("a.png", b"x")])
    claim = store.claim_next(sid, 60.0)
    assert claim is not None and claim.cid == job.id
    assert store.succeed(claim, {"rms": 0.1}, boards.fitted_profile().to_json()) == 3
    p = store.get_plane(cam, "belt")
    assert p.profile_version == 3 and [h["version"] for h in p.history] == [2, 1, 2, 3]
    # a rejected calibration's version is not active: the plane stays
    job = store.create_job(cam, CalibrationOptions(), "images", [Upload("a.png", b"x")])
    claim = store.claim_next(sid, 60.0)
    assert claim is not None
    assert store.succeed(claim, {}, variant.to_json(), rejected="verdict fail") == 4
    assert store.get_plane(cam, "belt").profile_version == 3


def test_a_version_without_a_pose_keeps_the_plane_and_says_why(store: Store, cam: str) -> None:
    _put(store, cam)
    before = store.get_plane(cam, "belt")
    wrong = Profile(boards.K_TRUE, make_model("r2r4", {"k1": 0.3, "k2": 0.05}), boards.SIZE)
    store.add_profile_version(cam, wrong.to_json(), "import")
    p = store.get_plane(cam, "belt")
    assert p.profile_version == 1 and p.document == before.document
    assert p.failure is not None and p.failure.startswith("profile version 2:")
    assert p.history[-1]["reason"] == "rms_too_high" and "change" not in p.history[-1]
    other = Profile(boards.K_TRUE, boards.LENS_TRUE, (1280, 960))  # another image size
    store.add_profile_version(cam, other.to_json(), "import")
    p = store.get_plane(cam, "belt")
    assert p.profile_version == 1 and "1280x960" in (p.failure or "")
    store.activate(cam, 1)  # back to the version the pose is of: nothing to estimate
    p = store.get_plane(cam, "belt")
    assert p.failure is None and len(p.history) == 2


def test_a_plane_estimated_under_a_version_no_longer_active_follows_the_active(
    store: Store, cam: str
) -> None:
    store.add_profile_version(cam, boards.profile_variant(3).to_json(), "import")  # 2 active
    _put(store, cam)  # estimated under version 1 (while 2 became active)
    p = store.get_plane(cam, "belt")
    assert p.profile_version == 2 and [h["version"] for h in p.history] == [2]


def test_deleting_the_camera_deletes_its_planes(store: Store, cam: str) -> None:
    _put(store, cam)
    store.delete_camera(cam)
    assert snapshot(store)["planes"] == []
