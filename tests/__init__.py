"""The test suite: tests/calib and tests/service mirror the packages; tests/support holds the helpers."""
