"""What every system uses (thesis 4.2–4.3): the pieces below A2, UOF and GAM.

* ``replay`` — episode ring buffer, trajectory rows, hindsight relabelling (4.2.1);
* ``nets`` — flax networks; ``normalizer`` — running-statistics input normalisation (4.3.1);
* ``explore`` — ε / σ schedules and adaptive exploration (4.2.4);
* ``runfiles`` — run directories' files: atomic writes, JSON, ``config.json``, the run digest;
* ``metrics`` — ``metrics.jsonl``, one row per epoch; ``checkpoint`` — the run's whole state in
  one file; ``plots`` — learning-curve figures;
* ``memory`` — bytes of the real state pytrees (Table 5.3);
* ``render`` — greedy episodes of an MJX task drawn to a GIF.
"""
