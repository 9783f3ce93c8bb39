"""The closed loop's parts, each named for what it holds (docs/architecture.md).

- :mod:`.plan`: the scenario compiled once for a run (:class:`RunPlan`): the profile with its
  sheds, the sample and breakpoint times, the t = 0 operating point, the topologies the
  events produce;
- :mod:`.faults`: the fault schedule (:class:`FaultSchedule`): which events have reached the
  plant, which the controller has been told of, and when;
- :mod:`.plant`: the plant as a part (:class:`Plant`, :class:`ModelPlant`): one segment under
  held inputs at a time;
- :mod:`.measurement`: what the controller receives of the plant's state
  (:class:`Measurement`);
- :mod:`.recorder`: the trajectory and its figures (:class:`Recorder`), the partial result;
- :mod:`.timing`: the run's wall clock, compilations booked apart.

:func:`shipgrid.simulate.simulate` closes the loop from these parts.
"""
