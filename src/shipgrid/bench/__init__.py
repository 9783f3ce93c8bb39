"""Benchmarks (``shipgrid bench``).

Solve times of every solver path beside do-mpc, scaling with the horizon and the grid size,
and the wall time of ``shipgrid reproduce``.
"""
