"""Escaping text for HTML, shared by the reports and the plotly figures' labels."""

import html
from typing import Any


def esc(value: Any) -> str:
    """``str(value)`` with ``& < > " '`` escaped for HTML text and attribute values."""
    return html.escape(str(value), quote=True)
