"""Benchmarks: run time against error, speed and memory figures (``make bench``).

Each module here defines ``main(quick: bool = False) -> None`` that prints its figures.
"""
