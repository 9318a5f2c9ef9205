"""Reproductions of the paper's experiments (scripts; not part of the installed package)."""
