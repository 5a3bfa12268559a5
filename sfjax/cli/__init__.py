"""The command line over the Python API: the parser with every flag and help text (``parser``) and
the commands it dispatches to (``commands``, ``view_commands``). ``python -m sfjax.run`` is its
entry point."""
