"""The plant as a Functional Mock-up Unit (FMI 2 co-simulation), both ways (docs/fmi.md).

- :mod:`~shipgrid.fmi.export` writes a scenario's plant as a self-contained FMU: the
  equations of :meth:`~shipgrid.plant.model.GridModel.plant_rhs` and their Jacobian as
  CasADi-generated C (:mod:`~shipgrid.fmi.equations`), integrated inside by a Rosenbrock
  method with error control (``csource/fmu2.c``), behind the FMI 2 API.
- :mod:`~shipgrid.fmi.plant` closes shipgrid's loop around an FMU (``FmuPlant``, by the
  plant protocol of :mod:`shipgrid.loop.plant`), the exported one or one's own detailed model.
- :mod:`~shipgrid.fmi.variables` names the variables both sides share.
"""
