"""Evaluate runs: ``python eval.py RUN [RUN ...] [options]`` (see ``python eval.py --help``,
:mod:`mjxa2.cli.eval`)."""

import sys

from mjxa2.cli.eval import authors_final, load_uof_run, main, run_env  # noqa: F401

if __name__ == "__main__":
    sys.exit(main())
