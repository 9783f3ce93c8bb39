"""Names, scales and curves the figures share, matplotlib's and plotly's alike.

No plotting library is imported here, so that the HTML pages and their plotly figures load
without matplotlib.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

import numpy as np

from ..arrays import FloatArray
from ..markup import esc

if TYPE_CHECKING:
    from ..plant.profiles import LoadProfile

MW = 1e-6

PAPER_CASES = {"nmpc-central": "CS-I", "nmpc-local": "CS-II"}
"""The paper's names of its case studies, by the controller each runs: the one table of them,
for every label that shows them (the controllers themselves are named by their kind)."""

CENTRAL_CASE, LOCAL_CASE = PAPER_CASES["nmpc-central"], PAPER_CASES["nmpc-local"]
"""The paper's names of the case studies of ``nmpc-central`` (CS-I) and ``nmpc-local``
(CS-II)."""


def case_label(name: str) -> str:
    """The paper's name of the case study controller ``name`` runs (the name itself if none)."""
    return PAPER_CASES.get(name, name)


CONTROLLER_LABELS = {"primary": "primary (droop)",
                     "nmpc-central": f"δV$^c$-NMPC ({CENTRAL_CASE})",
                     "nmpc-local": f"δV$^l$-ENMPC ({LOCAL_CASE})",
                     "linear-mpc": "linear MPC",
                     "linear-mpc-nominal": "linear MPC (nominal point)",
                     "pi-central": "secondary PI (central)",
                     "pi-local": "secondary PI (per unit)"}
"""Legend labels of the controllers, in matplotlib's mathtext (:func:`controller_label`)."""


def controller_label(name: str, html: bool = False) -> str:
    """The label of controller ``name`` (the name itself if it has none).

    ``html=True`` gives the form of the HTML pages and plotly figures: escaped, with the
    mathtext superscripts ``$^c$`` as ``<sup>c</sup>``.
    """
    text = CONTROLLER_LABELS.get(name, name)
    if not html:
        return text
    return re.sub(r"\$\^(\w+)\$", r"<sup>\1</sup>", esc(text))


ESTIMATION_TITLE = ("Estimator, at the samples: every bus's load as the plant drew it and as "
                    "estimated (MW), and the error of the estimated bus voltage (V)")
"""The title of the report's figure of a run's estimates
(:func:`~shipgrid.plots.interactive.estimation_figure`)."""


OVERLAY_STEMS = ("compare_voltage", "compare_dv", "compare_powers")
"""File stems of :func:`~shipgrid.plots.compare.overlay_figures`, in its order."""


def profile_curve(profile: LoadProfile, t_final: float) -> tuple[FloatArray, FloatArray]:
    """The load profile as its figures draw it: times (s) and [P_CPL, P_PPL] (MW).

    4001 points over [0, t_final] and both sides of every breakpoint, so that each step is
    drawn at its time.
    """
    edges = np.array([0.0, *profile.breakpoints(0, t_final), t_final])
    t = np.unique(np.concatenate([np.linspace(0, t_final, 4001), edges, edges - 1e-9]))
    t = t[(t >= 0) & (t <= t_final)]
    return t, profile.loads(t) * MW
