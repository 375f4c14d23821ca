"""Benchmarks of mavline: the detector against a straight paper baseline, the camera's render cost, Zenoh transport,
the closed loop and a fleet (``mavline bench``; results and how to read them in BENCHMARKS.md)."""
