"""What is done with runs: one run, comparisons, the paper's reproduction, sweeps.

Modules: :mod:`run` (one scenario end to end, its status), :mod:`compare` (several
controllers on one scenario), :mod:`reproduce` and :mod:`limits` (the paper's case studies
and the limits case) and the :mod:`sweep` package.
"""
