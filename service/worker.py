"""The worker process side of jobs: what runs one claimed job to its end.

A job worker process (:func:`worker_main`, started by :class:`service.jobs.JobRunner`)
takes claims from its server over a pipe, one at a time. It reads the inputs back
from the database, detects the target (stored per image and target, so a refit
or a retry does not detect again), calibrates or verifies, and writes progress
and the result through its own :class:`~service.store.Store`, each write
conditional on its :class:`~service.records.Claim`; the new profile version and
the job's success are one transaction. A worker whose server is gone (killed)
ends itself: its job is taken over when its lease runs out.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial
from multiprocessing.connection import Connection
from typing import Any, TypedDict, Unpack

from sqlalchemy.exc import SQLAlchemyError

from calib.calibration import QualityPolicy, calibrate
from calib.calibration.results import outcome
from calib.checks.verify import verify, verify_detections
from calib.errors import CalibError
from calib.jsonsafe import json_safe
from calib.profiles.plausible import stored_profile
from calib.targets import Detection, Target, decode_image, views_from_detections
from calib.targets.pointsfile import parse_points
from calib.targets.views import detect_each
from service.errors import NotFoundError
from service.options import CalibrationOptions, VerificationOptions
from service.records import (
    CALIBRATION,
    FAILED,
    POINTS,
    REJECTED,
    SUCCEEDED,
    VERIFICATION,
    Claim,
    InputKind,
    StoredInput,
)
from service.store import Store

log = logging.getLogger(__name__)

#: Share of the progress fraction spent detecting corners (the rest is fitting).
DETECT_SHARE = 0.3
#: The same for a verification, whose fit (the poses only) is quick.
VERIFY_DETECT_SHARE = 0.9
#: Seconds between progress writes of the fitting stage.
PROGRESS_INTERVAL = 0.25


def set_decoder_limit(max_pixels: int) -> None:
    """Tell OpenCV's image decoders the largest image they may allocate."""
    os.environ["OPENCV_IO_MAX_IMAGE_PIXELS"] = str(int(max_pixels))


#: The server process that started this worker (None outside a worker).
_server_pid: int | None = None
#: Set by an HTTP worker of `undistort serve --workers N` for its job workers: the
#: supervisor's pid. A job worker also ends when the supervisor is gone, without
#: waiting for its HTTP worker to notice (up to a poll interval later).
SUPERVISOR_ENV = "UNDISTORT_SUPERVISOR_PID"
#: prctl(2)'s option that names the signal a process gets when its parent ends (Linux).
PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """End this process as soon as ``parent`` (the process that started it) ends.

    On Linux the kernel SIGKILLs it when the parent dies (``PR_SET_PDEATHSIG``):
    at once, whatever this process is doing. Watching the parent from a thread
    (:func:`exit_with_parent`, the fallback elsewhere) is not enough on its own:
    that thread needs the GIL and runs nothing while the main thread is inside a
    long C call that holds it, or while the process is stopped, so a killed
    server's worker went on computing for tens of seconds. The parent death
    signal is sent when the parent's *thread* that started this process ends, so
    a server starts its workers from a thread that lives as long as it does.
    A parent that died before the signal was armed is seen at once too.
    """
    if not _arm_parent_death_signal():
        threading.Thread(target=exit_with_parent, args=(parent,), daemon=True).start()
    _exit_if_orphaned(parent)


def _arm_parent_death_signal() -> bool:
    """Ask the kernel for SIGKILL when the parent ends; False where it cannot (not Linux)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return bool(libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0)
    except (OSError, AttributeError):
        return False


def exit_with_parent(parent: int, interval: float = 1.0) -> None:
    """Poll (in a daemon thread) and end this process once ``parent`` is gone."""
    while True:
        time.sleep(interval)
        _exit_if_orphaned(parent)


def _parent_of(pid: int) -> int | None:
    """The parent pid of ``pid`` from /proc (None where it cannot be read)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            stat = fh.read()
    except OSError:
        return None
    return int(stat.rsplit(")", 1)[1].split()[1])  # the name (field 2) may hold spaces


def supervisor_gone() -> bool:
    """In an HTTP worker of `serve --workers N`: whether its supervisor was killed."""
    supervisor = int(os.environ.get(SUPERVISOR_ENV) or 0)
    return bool(supervisor) and os.getppid() != supervisor


def _exit_if_orphaned(parent: int | None) -> None:
    """End this worker now if its server is gone (killed): its job is taken over anyway.

    "Gone" is seen as re-parenting (a killed process may linger as a zombie):
    this process's parent changed, or, under a supervisor, the parent's parent did.
    """
    if parent is None:
        return
    if os.getppid() != parent:
        os._exit(3)
    supervisor = int(os.environ.get(SUPERVISOR_ENV) or 0)
    if supervisor and parent != supervisor and _parent_of(parent) not in (None, supervisor):
        os._exit(3)


def worker_main(conn: Connection, url: str, max_pixels: int, server: int) -> None:
    """A job worker process of server process ``server``: run the claims it sends, one
    at a time, until None; it dies with the server (:func:`die_with_parent`)."""
    global _server_pid
    _server_pid = server
    die_with_parent(server)
    set_decoder_limit(max_pixels)
    store = Store(url)
    while True:
        try:
            claim = conn.recv()
        except (EOFError, OSError):
            return
        if claim is None:
            return
        conn.send(run_job(store, claim))


def run_job(store: Store, claim: Claim) -> str:
    """Run one claimed job of any kind to the end; returns its final status.

    Library errors (bad images, no board found, a fit that failed) make the
    job fail with their message; the store keeps the inputs for a retry.
    """
    try:
        return RUNNERS[claim.kind](store, claim)
    except NotFoundError:
        return "dropped"  # deleted with its camera meanwhile
    except CalibError as exc:
        store.fail(claim, str(exc))
        return FAILED
    except Exception as exc:  # a bug: keep the worker alive and say what happened
        log.exception("%s %s crashed", claim.kind, claim.cid)
        store.fail(claim, f"internal error: {type(exc).__name__}: {exc}")
        return FAILED


def run_calibration(store: Store, claim: Claim) -> str:
    """Run one claimed calibration to the end (errors raised: :func:`run_job` records
    them); returns its final status."""
    job = store.get_job(claim.cid)
    options = CalibrationOptions.from_dict(job.options)
    inputs = store.load_inputs(claim.cid)
    views, image_size, detections = _views(store, claim, options, job.input_kind, inputs)
    result = _fit(store, claim, views, image_size, options)
    chosen = outcome(result)
    document = chosen.fit.to_profile().to_json()
    summary = json_safe(result.to_dict())
    if detections is not None:
        summary["detections"] = detections
    summary["verdict"] = chosen.verdict_record()
    # The quality gate: a failed fit is stored for inspection, never activated.
    rejected = f"quality gate: {chosen.verdict.summary()}" if chosen.rejected else None
    _exit_if_orphaned(_server_pid)  # a killed server's job must not succeed after it
    version = store.succeed(claim, summary, document, rejected=rejected)
    if version is None:
        return "dropped"
    return REJECTED if rejected else SUCCEEDED


def run_verification(store: Store, claim: Claim) -> str:
    """Run one claimed verification to the end; returns its final status.

    The same computation as ``POST /verify`` answers at once (:func:`calib.checks.verify.verify`
    on the same detection), against the profile version named when it was queued.
    The check and the job's end are one transaction (:meth:`Store.succeed_verification`);
    a library error (no board found, a pose that cannot be fitted) is raised, and
    :func:`run_job` fails the job with its message: no check is stored.
    """
    job = store.get_job(claim.cid, kind=VERIFICATION)
    options = VerificationOptions.from_dict(job.options)
    record = store.get_profile(job.camera_id, options.profile_version)
    profile, _ = stored_profile(record.document)
    inputs = store.load_inputs(claim.cid)
    threshold, alpha = options.max_rms_px, options.alpha
    if job.input_kind == POINTS:
        _report(store, claim, "reading points", done=0, total=0, fraction=0.0)
        points = parse_points(inputs[0].data or b"", inputs[0].name)
        _report(store, claim, "fitting poses", fraction=0.5)
        result = verify(profile, list(points.views), points.image_size, threshold, alpha)
    else:
        target = options.board()
        detections, _ = _detections(store, claim, target, inputs, VERIFY_DETECT_SHARE)
        _report(store, claim, "fitting poses", fraction=VERIFY_DETECT_SHARE)
        result = verify_detections(profile, detections, target, threshold, alpha)
    _exit_if_orphaned(_server_pid)  # a killed server's job must not succeed after it
    if not store.succeed_verification(claim, json_safe(result.to_dict())):
        return "dropped"
    return SUCCEEDED


#: What a worker runs for a claim of each job kind.
RUNNERS: dict[str, Callable[[Store, Claim], str]] = {
    CALIBRATION: run_calibration,
    VERIFICATION: run_verification,
}


class _Progress(TypedDict, total=False):
    """How far a job is (:meth:`Store.set_progress`; what is left out stays as it was)."""

    done: int
    total: int
    fraction: float


def _report(store: Store, claim: Claim, stage: str, **progress: Unpack[_Progress]) -> None:
    """Write progress, best effort: a database outage must not end a running job."""
    try:
        store.set_progress(claim, stage, **progress)
    except SQLAlchemyError as exc:
        log.warning("calibration %s: progress not recorded: %s", claim.cid, type(exc).__name__)


def _views(
    store: Store,
    claim: Claim,
    options: CalibrationOptions,
    kind: InputKind,
    inputs: list[StoredInput],
) -> tuple[list[Any], tuple[int, int], list[dict[str, Any]] | None]:
    if kind == POINTS:
        _report(store, claim, "reading points", done=0, total=0, fraction=0.0)
        points = parse_points(inputs[0].data or b"", inputs[0].name)
        return list(points.views), points.image_size, None

    target = options.board()
    detections, digests = _detections(store, claim, target, inputs, DETECT_SHARE)
    views, size = views_from_detections(detections, target)
    summary = [
        {
            "name": d.name,
            "ok": bool(d.ok),
            "points": None if d.corners is None else len(d.corners),
            "reason": d.reason,
        }
        for d in detections
    ]
    # Each view carries its image's digest: the quality gate names copies of one image.
    found = [digest for digest, d in zip(digests, detections, strict=True) if d.corners is not None]
    views = [replace(v, sha256=digest) for v, digest in zip(views, found, strict=True)]
    return views, size, summary


def _detections(
    store: Store, claim: Claim, target: Target, inputs: list[StoredInput], share: float
) -> tuple[list[Detection], list[str]]:
    """The target found in each stored image, reusing stored detections, and each
    image's digest (:func:`calib.targets.images.image_digest`); the progress fraction
    goes from 0 to ``share`` over the images."""
    key = target.description
    total = len(inputs)
    _report(store, claim, "detecting corners", done=0, total=total, fraction=0.0)
    detections: list[Detection | None] = [None] * total
    digests: list[str | None] = [None] * total
    todo: list[tuple[int, StoredInput]] = []
    for i, item in enumerate(inputs):
        # A detection belongs to the image's content and the target; its name is
        # this upload's (the same bytes may have been uploaded under another name,
        # for another camera). The stored record keeps the pixels' digest beside it.
        cached = store.get_detection(item.sha256, key)
        digest = None if cached is None else cached.get(DIGEST_KEY)
        if cached is not None and isinstance(digest, str):
            detections[i] = Detection.from_dict(cached, name=item.name)
            digests[i] = digest
        else:
            todo.append((i, item))
    done = total - len(todo)
    # The others on every core, a few decoded at a time; the store is written from here.
    sources = [(item.name, partial(decode_image, item.data or b"", item.name)) for _, item in todo]
    for j, det, digest in detect_each(sources, target):
        i, item = todo[j]
        cached = store.get_detection(item.sha256, key)
        if cached is not None:  # stored before its digest was: keep what was found then
            det = Detection.from_dict(cached, name=item.name)
        else:
            record = {**det.to_dict(name=False), DIGEST_KEY: digest}
            store.put_detection(item.sha256, key, json_safe(record))
        detections[i], digests[i] = det, digest
        done += 1
        _report(
            store, claim, "detecting corners", done=done, total=total, fraction=share * done / total
        )
    return [d for d in detections if d is not None], [d for d in digests if d is not None]


#: The key of an image's digest in its stored detection record (for a record stored
#: before it existed the image is decoded again for its digest alone).
DIGEST_KEY = "image_digest"


def _fit(
    store: Store,
    claim: Claim,
    views: list[Any],
    image_size: tuple[int, int],
    options: CalibrationOptions,
) -> Any:
    start = DETECT_SHARE if options.target else 0.0
    last = [0.0]

    def progress(stage: str, fraction: float) -> None:
        now = time.monotonic()
        if now - last[0] >= PROGRESS_INTERVAL:
            last[0] = now
            f = start + (1.0 - start) * min(max(float(fraction), 0.0), 1.0)
            _report(store, claim, stage[:32], fraction=f)

    _report(store, claim, "fitting", fraction=start)
    return calibrate(
        views,
        image_size,
        options.model,
        segments=options.segments,
        progress=progress,
        fix=options.fix,
        outlier_rejection=options.outlier_rejection,
        max_nfev=options.max_nfev,
        quality=QualityPolicy().with_overrides(options.quality),
    )
