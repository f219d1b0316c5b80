"""Test support shared by the tests and the benchmarks: one home for every helper.

- :mod:`tests.support.server`: a real ``undistort serve`` on a free loopback port.
- :mod:`tests.support.boards`: synthetic checkerboard photographs through a known lens.
- :mod:`tests.support.procs`: a server's process tree and memory, read from /proc.
- :mod:`tests.support.lenses`: the example lenses (a sample and a mild one per registered model).
- :mod:`tests.support.maps`: the cameras and helpers of the remap-table tests.
- :mod:`tests.support.refinement`: the sparse Jacobian, gradient and polish the refinement
  tests check the product against.
- :mod:`tests.support.service`: settings, waiting for a job (the one ``wait_job``), store
  snapshots and HTTP error checks.
- :mod:`tests.support.jobs`: long calibrations on real servers, their workers, faults.
- :mod:`tests.support.hardening`: raw-socket requests and the hardening tests' servers.
- :mod:`tests.support.postgres`: a private, throwaway PostgreSQL cluster.
- :mod:`tests.support.docs`: the Markdown pages, their code blocks and links.

Test modules import helpers from here, never from each other; ``bench/`` imports
the server harness, the boards and the sample lenses from here too.
"""
