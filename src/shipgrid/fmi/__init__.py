"""The plant as a Functional Mock-up Unit (FMI 2 and 3 co-simulation), both ways (docs/fmi.md).

- :mod:`~shipgrid.fmi.export` writes a scenario's plant as a self-contained FMU: the
  equations of :meth:`~shipgrid.plant.model.GridModel.plant_rhs` and their Jacobian as
  CasADi-generated C (:mod:`~shipgrid.fmi.equations`), integrated inside by a Rosenbrock
  method with error control (``csource/core.c``), behind the FMI 2 API (``csource/fmu2.c``)
  or the FMI 3 API (``csource/fmu3.c``).
- :mod:`~shipgrid.fmi.plant` closes shipgrid's loop around an FMU (``FmuPlant``, by the
  plant protocol of :mod:`shipgrid.loop.plant`), the exported one or one's own detailed model.
- :mod:`~shipgrid.fmi.variables` names the variables both sides share.
"""
