"""The experiments of each chapter: run grids, tidy result frames, tables and verdicts.

One module per chapter (``ch03`` ...), with its figures beside it (``ch03_figures``); a
chapter notebook is prose plus calls into these. Chapter 2's demos live in
:mod:`thesislib.background` (``experiments`` and ``figures``).
"""
