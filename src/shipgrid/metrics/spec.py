"""What one metric is and how it is shown: :class:`MetricSpec`, the registry's entries.

:mod:`~shipgrid.metrics.registry` holds one per metric; this module holds what they are.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass, replace
from typing import Any, Literal

Better = Literal["lower", "higher"]
Where = Literal["continuous", "samples"]
Source = Literal["run", "solver", "integrator", "uncertainty", "estimation", "sweep",
                 "compare"]
"""Which way a metric improves, where a voltage figure is taken, where a value comes from."""

WHERE_WORDS: dict[str, str] = {"continuous": "continuous", "samples": "at the samples"}
"""How a voltage figure's ``where`` reads in words."""

_PLACEHOLDER = re.compile(r"<(\w+)>")


@dataclass(frozen=True)
class MetricSpec:
    """What one metric is and how it is shown.

    Attributes
    ----------
    key
        The key in the run's metrics, nested keys joined by ``.`` as in ``results.csv``; a
        pattern names its free part in angle brackets (``sharing_ratio.<pair>``).
    label
        The quantity in words, without its unit; a voltage figure's label says whether it is
        continuous or at the samples. In a pattern, ``{pair}`` (``{unit}``, …) stands for the
        free part.
    unit
        The unit shown beside the value ('' for a count or a ratio).
    better
        ``"lower"`` or ``"higher"``: which way the metric improves (None: neither, e.g. a
        time or a ratio with a target).
    fmt
        Format spec of one value (``".4f"``), as in the summaries and tables.
    where
        For a voltage figure: ``"continuous"`` (the trajectory Vo(t)) or ``"samples"``;
        None otherwise.
    description
        One sentence: how the value is obtained.
    short
        A short name for narrow tables and summary lines (``"Vo min"``); the label if empty.
    missing
        What a missing value (null) means, for the figures' footnotes ('' if it is always
        defined).
    log_scale
        Whether a heatmap may colour it on a logarithmic scale (values spanning decades).
    source
        Where the value comes from: ``"run"`` (every run's metrics), ``"solver"`` (the
        solver record of a controller that has one; null for droop and the PIs),
        ``"integrator"`` (every run's record of how its plant was integrated),
        ``"uncertainty"`` (a run with ``[uncertainty]``), ``"estimation"`` (a run with an
        estimator), ``"sweep"`` or ``"compare"`` (a column the study adds).
    """

    key: str
    label: str
    unit: str = ""
    better: Better | None = None
    fmt: str = ".4g"
    where: Where | None = None
    description: str = ""
    short: str = ""
    missing: str = ""
    log_scale: bool = False
    source: Source = "run"

    @property
    def is_pattern(self) -> bool:
        """Whether the key has a free part (``<pair>``)."""
        return _PLACEHOLDER.search(self.key) is not None

    @property
    def where_words(self) -> str:
        """``"continuous"``, ``"at the samples"`` or ''."""
        return WHERE_WORDS.get(self.where or "", "")

    @property
    def title(self) -> str:
        """The label with its unit: ``minimum bus voltage Vo, continuous (V)``."""
        return f"{self.label} ({self.unit})" if self.unit else self.label

    @property
    def brief(self) -> str:
        """The short name with where it is taken: ``Vo min, continuous``."""
        name = self.short or self.label
        if not self.where or self.where_words in name:
            return name
        return f"{name}, continuous" if self.where == "continuous" else f"{name} at the samples"

    @property
    def brief_title(self) -> str:
        """:attr:`brief` with the unit: ``Vo min, continuous (V)``."""
        return f"{self.brief} ({self.unit})" if self.unit else self.brief

    def format(self, value: Any, missing: str = "–") -> str:
        """``value`` as text by :attr:`fmt`; ``missing`` for None or NaN."""
        if value is None:
            return missing
        if isinstance(value, bool):
            return "yes" if value else "no"
        if isinstance(value, str):
            return value
        if not isinstance(value, int | float):
            try:
                value = float(value)
            except (TypeError, ValueError):
                return str(value)
        if isinstance(value, float):
            if math.isnan(value):
                return missing
            if math.isinf(value):
                return "∞" if value > 0 else "−∞"
            if self.fmt.endswith("d"):
                return format(round(value), self.fmt) if value.is_integer() else f"{value:g}"
        try:
            return format(value, self.fmt)
        except ValueError:  # a number where the spec formats text
            return f"{value:g}"

    def match(self, key: str) -> MetricSpec | None:
        """For a pattern, the spec of the concrete ``key`` it matches (None if none)."""
        if not self.is_pattern:
            return self if key == self.key else None
        found = _regex(self.key).fullmatch(key)
        if found is None:
            return None
        parts = found.groupdict()
        return replace(self, key=key, label=self.label.format(**parts),
                       short=self.short.format(**parts),
                       description=self.description.format(**parts))


@functools.cache
def _regex(pattern: str) -> re.Pattern[str]:
    pieces = _PLACEHOLDER.split(pattern)  # literal, name, literal, name, …
    return re.compile("".join(re.escape(p) if i % 2 == 0 else f"(?P<{p}>[^.]+?)"
                              for i, p in enumerate(pieces)))
