"""The experiments of each chapter: run grids, tidy result frames, tables and verdicts.

One module per chapter (``ch03``, ``ch04``, ``ch05``), with its run functions
(``chNN_runs``, apart so that a table's edit does not change a run's cache key) and its
figures (``chNN_figures``) beside it; a chapter notebook is prose plus calls into these. Chapter 2's demos live in
:mod:`thesislib.background` (``experiments`` and ``figures``).
"""
