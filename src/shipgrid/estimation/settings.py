"""The ``[estimation]`` table: which estimator sits in the measurement step, and its tuning."""

from __future__ import annotations

from dataclasses import dataclass

from ..schema import check_fields, choice, quantity

ESTIMATORS = ("none", "ekf", "mhe")
"""What ``estimation.estimator`` accepts."""
FORECASTS = ("estimated", "schedule")
"""What ``estimation.forecast`` accepts."""


@dataclass(frozen=True, kw_only=True)
class EstimationSettings:
    """The estimator between the measurement and the controller (docs/nmpc.md §12).

    Parameters
    ----------
    estimator
        ``"none"``: the controller receives the measured full state; ``"ekf"``: an extended
        Kalman filter on the controller's own model, its state augmented by the load power
        of every bus and a bias of every other measured signal, random walks (offset-free
        MPC), hands the controller x̂ and the forecast; ``"mhe"``: a moving-horizon
        estimator on the same model over ``horizon`` samples, its bus voltages positive and
        states of charge in [0, 1], its arrival cost that EKF's (the EKF's estimate until
        the window is full).
    forecast
        What the forecast knows with an estimator: ``"estimated"``, the schedule plus the
        estimated load deviation d̂ of every bus held over the horizon; ``"schedule"``, the
        schedule alone.
    std_V, std_A
        The measurement noise the filter assumes on voltages (V) and currents (A): its
        R = diag(std²) of the measured signals (a state of charge: ``std_soc``).
    std_soc
        The same for a measured state of charge (fraction).
    q_V, q_A
        Standard deviation of the process noise per sample on the voltage (V) and current
        (A) states: what the filter allows the model to be wrong by over one t_s.
    q_load
        Standard deviation per sample of the random walk of every bus's load disturbance
        (W): how fast the filter lets the estimated load deviation move.
    q_bias_V, q_bias_A
        Standard deviation per sample of the random walk of the bias of every measured
        voltage other than a bus's (V) and of every measured current (A): how fast the filter
        lets a measurement's mismatch with the model move (a state of charge's: 1e-6).
    horizon
        Samples in the moving-horizon estimator's window (``"mhe"``), N_e.
    window
        Measurements in the innovation test's window (one a sample; with a
        ``measurement.delay`` of d, none at t_1 … t_d, which deliver y_0 again).
    alpha
        The innovation test's false-alarm probability: the run is degraded when the
        normalised innovation squared summed over ``window`` measurements exceeds the
        (1 − alpha) quantile of χ² with ``window`` · n_y degrees of freedom.
    """

    estimator: str = choice("none", values=ESTIMATORS)
    forecast: str = choice("estimated", values=FORECASTS)
    std_V: float = quantity(1.0, unit="V", minimum=0.0, strict=True)
    std_A: float = quantity(1.0, unit="A", minimum=0.0, strict=True)
    std_soc: float = quantity(1e-4, minimum=0.0, strict=True, maximum=1.0)
    q_V: float = quantity(0.1, unit="V", minimum=0.0)
    q_A: float = quantity(10.0, unit="A", minimum=0.0)
    q_load: float = quantity(2e5, unit="W", minimum=0.0, strict=True)
    q_bias_V: float = quantity(0.1, unit="V", minimum=0.0, strict=True)
    q_bias_A: float = quantity(10.0, unit="A", minimum=0.0, strict=True)
    horizon: int = quantity(10, unit="samples", minimum=1, maximum=200, integer=True)
    window: int = quantity(20, unit="samples", minimum=1, maximum=10_000, integer=True)
    alpha: float = quantity(1e-3, minimum=0.0, strict=True, maximum=0.5)

    def __post_init__(self) -> None:
        check_fields(self, lambda name: f"estimation.{name}")

    @property
    def active(self) -> bool:
        """Whether an estimator sits in the measurement step."""
        return self.estimator != "none"
