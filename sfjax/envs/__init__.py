"""Environments: the MJX Reacher."""
