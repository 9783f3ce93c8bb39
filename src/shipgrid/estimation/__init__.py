"""State and disturbance estimation in the measurement step (docs/nmpc.md §12).

- :mod:`.settings`: the ``[estimation]`` table (:class:`EstimationSettings`);
- :mod:`.model`: the estimator's model, the controller's own Radau interval map augmented
  by the load disturbance of every bus, and its detectability test;
- :mod:`.base`: what every estimator records and hands on, and the innovation test;
- :mod:`.ekf`: the extended Kalman filter (:class:`ExtendedKalmanFilter`), compiled;
- :mod:`.mhe`: the moving-horizon estimator (:class:`MovingHorizonEstimator`), its arrival
  cost the EKF's, by a Gauss–Newton step each sample (its Riccati recursion; an active-set
  QP where a bound is active).
"""
