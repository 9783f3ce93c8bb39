"""The plant: the ship's grid, the model's equations, the loads, faults and uncertainty.

Modules: :mod:`grid` (units, the bus, the ``paper`` grids), :mod:`model` (the equations
of docs/model.md), :mod:`profiles` (load signals and tables), :mod:`events` (trips, droop
changes, load sheds) and :mod:`uncertainty` (measurement noise, model mismatch).
"""
