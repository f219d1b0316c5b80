"""Persistence: cameras, profile versions, jobs and their inputs, checks, detections, planes.

One class, :class:`Store`, is the one way the service reads and writes its
database; each concern is its own module, and the class joins them:

- :mod:`~service.store.profiles`: cameras, and profile versions numbered per
  camera without gaps or duplicates even when two calibrations finish at once;
- :mod:`~service.store.jobs`: jobs queued with their inputs, read, cancelled, retried;
- :mod:`~service.store.queue`: claims under leases, progress, a job's end, the servers;
- :mod:`~service.store.verifications`: the stored drift checks;
- :mod:`~service.store.detections`: the detection cache;
- :mod:`~service.store.planes`: measurement planes, which follow the active version.

Every public method is one transaction: either all of its writes are visible
or none is, so no half-written profile version can ever be read. The records
it hands out are :mod:`service.records`.
"""

from __future__ import annotations

from service.store.detections import Detections
from service.store.jobs import Jobs
from service.store.planes import Planes
from service.store.profiles import Profiles
from service.store.queue import Queue
from service.store.verifications import Verifications

__all__ = ["Store"]


class Store(Profiles, Jobs, Queue, Verifications, Detections, Planes):
    """The one way the service reads and writes its database."""
