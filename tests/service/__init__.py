"""Tests of the service (service/): store, jobs, routes, CLI, real server processes."""
