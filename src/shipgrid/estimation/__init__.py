"""State and disturbance estimation in the measurement step (docs/nmpc.md §12).

- :mod:`.settings`: the ``[estimation]`` table (:class:`EstimationSettings`);
- :mod:`.model`: the estimator's model, the controller's own Radau interval map augmented
  by the load disturbance of every bus, and its detectability test;
- :mod:`.ekf`: the extended Kalman filter (:class:`ExtendedKalmanFilter`), compiled, and its
  innovation test.
"""
