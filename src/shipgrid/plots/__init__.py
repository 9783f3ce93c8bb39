"""Figures of runs, drawn as :class:`matplotlib.figure.Figure` objects (no pyplot state)."""
