"""Environments as values (``base.Env``): the MJX Reacher (``reacher.ENV``)."""
