"""Reporting: figures, the Markdown report, exports and provenance.

The report reads the study's tables and draws; it computes nothing of its own.
"""
