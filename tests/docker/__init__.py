"""Tests of the container build: the Dockerfile (hadolint) and the smoke test's client."""
