"""Data in: readers of recordings on disk and the synthetic trial generator."""
