"""The paper's phases, each run through the loop and written to its run folder: the skill
library (``library``), transfer by GPI and what it measures (``transfer``, ``measure``), a grid of
configs (``sweep``), the figures' analysis (``figures``) and the whole protocol with its claims
table (``protocol``, ``report``). Imports the loop, storage, learning and the views that draw
a phase's outputs."""
