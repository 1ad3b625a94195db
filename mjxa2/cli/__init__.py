"""The command lines behind ``train.py`` and ``eval.py``: bad input exits with code 2 and one
line naming the problem, before anything is compiled.

* ``runner`` — what every training command shares: the run directory, ``config.json`` and the
  resume checks, the epoch loop (progress bar, metrics rows, stop at an epoch's end on a time
  limit or a signal, checkpoints);
* ``flags`` — command-line options made from a config dataclass's fields;
* ``common`` — the ``train.py`` dispatch (``a2 | uof | hac | gam``), shared option groups and
  checks, physics options, A2 checkpoints;
* ``a2`` — ``train.py [a2]`` (thesis ch. 4); ``uof`` — ``train.py uof`` / ``train.py hac``
  (ch. 5); ``gam`` — ``train.py gam``, the GAM pipeline's stages (ch. 6);
* ``eval`` — ``eval.py``: tables, figures, zero-shot tests, videos, the memory table.
"""
