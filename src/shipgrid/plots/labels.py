"""Names and scales the figures share, matplotlib's and plotly's alike.

No plotting library is imported here, so that the HTML pages and their plotly figures load
without matplotlib.
"""

from __future__ import annotations

import re

from ..markup import esc

MW = 1e-6

CONTROLLER_LABELS = {"primary": "primary (droop)", "nmpc-central": "δV$^c$-NMPC (CS-I)",
                     "nmpc-local": "δV$^l$-ENMPC (CS-II)", "linear-mpc": "linear MPC",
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


OVERLAY_STEMS = ("compare_voltage", "compare_dv", "compare_powers")
"""File stems of :func:`~shipgrid.plots.compare.overlay_figures`, in its order."""
