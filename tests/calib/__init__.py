"""Tests of the library (calib/), one module per library module."""
