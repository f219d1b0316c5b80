"""Benchmarks: ratios against OpenCV or an in-process baseline, in the same run."""
