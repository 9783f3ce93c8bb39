"""The metrics of one run as an object: :class:`Metrics`, a read-only mapping.

It is what :func:`~shipgrid.metrics.compute_metrics` returns: ``m["voltage_mape_pct"]``,
``m.items()``, ``dict(m)``, ``**m``, JSON (:func:`shipgrid.output.write_json`) and pickling
work as with the dict it replaced, with the keys of docs/outputs.md §2, and the main figures
are typed attributes (``m.voltage_mape_pct``); :meth:`Metrics.value` reads any scalar by its
dotted key, checked against the registry (:mod:`shipgrid.metrics.registry`).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any, Generic, TypeVar, overload

from .registry import find_metric, metric

T = TypeVar("T")

_NO_DEFAULT: Any = object()


class _Key(Generic[T]):
    """A metric read as an attribute: ``m.Vo_min`` is ``m["Vo_min"]``."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, owner: type) -> _Key[T]: ...

    @overload
    def __get__(self, obj: Metrics, owner: type) -> T: ...

    def __get__(self, obj: Metrics | None, owner: type) -> _Key[T] | T:
        if obj is None:
            return self
        value: T = obj[self.name]
        return value


class Metrics(Mapping[str, Any]):
    """Every metric of one run (docs/model.md §10, docs/outputs.md §2), read-only.

    A mapping from the keys of ``summary.json`` to their values (nested tables as dicts,
    the per-event rows and faults as lists). The same keys for every controller: a
    controller without a solver has its solver figures at 0.

    Parameters
    ----------
    data
        The metrics, by key (copied).
    """

    __slots__ = ("_data",)
    _data: dict[str, Any]

    voltage_mape_pct = _Key[float]()
    voltage_mape_continuous_pct = _Key[float]()
    Vo_min = _Key[float]()
    Vo_max = _Key[float]()
    Vo_min_sampled = _Key[float]()
    Vo_max_sampled = _Key[float]()
    recovery_time_mean_s = _Key[float | None]()
    events_not_recovered = _Key[int]()
    power_settling_time_mean_s = _Key[float | None]()
    sc_return_time_mean_s = _Key[float | None]()
    power_balance_max_W = _Key[float]()
    operating_cost = _Key[float]()
    solver_failures = _Key[int]()
    max_slack_V = _Key[float]()
    max_slack_A = _Key[float]()
    sharing_ratio = _Key[dict[str, float]]()
    solve_time_ms = _Key[dict[str, float]]()
    events = _Key[list[dict[str, Any]]]()
    faults = _Key[list[dict[str, Any]]]()

    def __init__(self, data: Mapping[str, Any] | None = None) -> None:
        object.__setattr__(self, "_data", dict(data or {}))

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __repr__(self) -> str:
        return f"Metrics({self._data!r})"

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"Metrics is read-only (setting {name!r}); use with_items()")

    def __reduce__(self) -> tuple[Any, ...]:
        return (Metrics, (self._data,))

    def with_items(self, **items: Any) -> Metrics:
        """A copy with ``items`` added (or replaced), new keys after the others."""
        return Metrics({**self._data, **items})

    def flat(self) -> dict[str, Any]:
        """The scalar metrics, nested tables flattened (:func:`flatten_metrics`)."""
        return flatten_metrics(self)

    def value(self, key: str, default: Any = _NO_DEFAULT) -> Any:
        """One scalar by its dotted key (``"solve_time_ms.median"``).

        Raises
        ------
        UnknownMetricError
            For a key the registry does not know (a typo), naming the nearest one.
        KeyError
            For a registered key this run does not have (e.g. the ramp limit of a unit
            without one), unless ``default`` is given.
        """
        metric(key)
        node: Any = self._data
        head, _, rest = key.partition(".")
        while True:
            if not isinstance(node, Mapping) or head not in node:
                if default is not _NO_DEFAULT:
                    return default
                raise KeyError(f"metric {key!r} is not in this run's metrics")
            node = node[head]
            if not rest:
                return node
            head, _, rest = rest.partition(".")


def flatten_metrics(metrics: Mapping[str, Any] | None, prefix: str = "") -> dict[str, Any]:
    """The scalar metrics of a run, nested tables flattened as ``<key>.<subkey>``.

    For example ``solve_time_ms.median``. Lists (the per-event rows, the sharing windows,
    the faults) are left out: they stay in ``summary.json``; so is a table that is null
    (the solver record of droop, the envelope of a run that failed), whose keys are those of
    its entries, not its own.
    """
    out: dict[str, Any] = {}
    for k, v in (metrics or {}).items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_metrics(v, f"{name}."))
        elif v is None and find_metric(name) is None:
            continue  # a null table: no column of its own
        elif not isinstance(v, list | tuple):
            out[name] = v
    return out
