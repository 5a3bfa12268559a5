"""The compiled loop: one agent's phase as pure pieces (``phase``), many groups of agents stepping
in lockstep in one program (``compiled``, ``rollout``), and the Python driver that calls
its chunks, checkpoints and reports between them (``driver``, ``progress``, ``device``; every key
from ``seeding``). Imports ``learning``, ``storage``, ``tasks``, ``envs`` and ``config``, never a
phase or a view."""
