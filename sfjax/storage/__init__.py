"""What a run keeps, whole: run folders (one writer, atomic writes, digested JSON: ``rundir``),
stored libraries and transfers (``stored``), the training state's checkpoints (``checkpoints``),
metrics and their files (``metrics``), the live curves as a run trains (``live_curves``), and the signals that let a chunk finish and be saved
(``signals``). Imports only ``sfjax.config``, ``sfjax.tasks`` and ``sfjax.envs``."""
