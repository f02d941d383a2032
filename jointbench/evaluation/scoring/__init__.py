"""Scoring: time alignment, per-frame error metrics, and statistics over them.

Pure functions of arrays and tables; nothing here reads files or renders.
"""
