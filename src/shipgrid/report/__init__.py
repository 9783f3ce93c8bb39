"""The self-contained HTML reports of a run, a reproduction and a sweep."""
