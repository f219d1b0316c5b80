"""A few seconds of bench/load.py's mixed load against ``undistort serve --workers 2``.

The full run is ``make load`` (``python -m bench.load``); this short one checks
what must hold whatever the machine: no request fails, the background
calibration succeeds, and every HTTP worker's peak memory stays under the bound
bench/load.py states: the service's import footprint measured in the same run,
plus the maps cache and table pool limits, plus a margin for first-use code and
requests in flight.
"""

from __future__ import annotations

from bench.load import CLIENTS, KINDS, run_load


def test_short_mixed_load_has_no_errors_and_bounded_memory() -> None:
    # Counts, not time: every client sends one round of the mix however busy the machine
    # (a thread started after the 3 s would otherwise send nothing), and the background
    # calibration is waited for until it ends (bench/load.py's 300 s deadline).
    result = run_load(seconds=3.0, at_least=len(KINDS))
    assert result.errors == []
    assert set(result.latencies) == set(KINDS)  # every kind of request was sent
    assert result.requests >= CLIENTS * len(KINDS)
    assert result.calibrations >= 1
    assert len(result.worker_peaks) == 2 and all(p > 0 for p in result.worker_peaks)
    assert result.baseline_bytes > 0
    assert result.memory_ok, (result.worker_peaks, result.memory_bound)
