"""Environments as values (``base.Env``): the Reacher (``reacher.ENV``), its arm in closed form (``arm``)."""
