"""The command lines behind ``train.py`` and ``eval.py``: bad input exits with code 2 and one
line naming the problem, before anything is compiled.

* ``common`` — what every command line shares: parser, physics options, run configs, resume
  checks, A2 checkpoints;
* ``uof`` — ``train.py uof`` / ``train.py hac`` (thesis ch. 5);
* ``gam`` — ``train.py gam``, the GAM pipeline's stages (thesis ch. 6).
"""
