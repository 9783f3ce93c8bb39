"""Escaping text for HTML, shared by the reports and the plotly figures' labels.

Also the hook by which objects show as HTML in a notebook (:class:`HtmlView`).
"""

import html
from collections.abc import Callable
from typing import Any


def esc(value: Any) -> str:
    """``str(value)`` with ``& < > " '`` escaped for HTML text and attribute values."""
    return html.escape(str(value), quote=True)


_VIEWS: dict[type, Callable[[Any], str]] = {}
"""The notebook HTML of each class, registered by :func:`html_view`."""


def html_view(cls: type) -> Callable[[Callable[[Any], str]], Callable[[Any], str]]:
    """Register the decorated function as the notebook HTML of ``cls`` and its subclasses.

    The views live with the reports (:mod:`shipgrid.report.notebook`), above the classes
    they show, which inherit :class:`HtmlView`.
    """
    def register(view: Callable[[Any], str]) -> Callable[[Any], str]:
        _VIEWS[cls] = view
        return view
    return register


class HtmlView:
    """Mixin: Jupyter shows the object as the HTML registered for its class."""

    def _repr_html_(self) -> str | None:
        """The registered view's HTML (None, and so the plain repr, without one)."""
        for cls in type(self).__mro__:
            view = _VIEWS.get(cls)
            if view is not None:
                return view(self)
        return None
