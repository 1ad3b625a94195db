"""Train: ``python train.py [a2] [options]`` (A2), ``python train.py uof [options]`` (UOF),
``python train.py hac [options]`` (the HAC baseline) or ``python train.py gam [options]``
(the GAM pipeline); ``--help`` after the experiment lists its options
(:mod:`mjxa2.cli.a2`, :mod:`mjxa2.cli.uof`, :mod:`mjxa2.cli.gam`)."""

import sys

from mjxa2.cli.common import EXPERIMENTS, main  # noqa: F401
from mjxa2.cli.a2 import (DEFAULT_JOB_TIME_LIMIT, build_parser, make_env,  # noqa: F401
                          time_limit, validate)

if __name__ == "__main__":
    sys.exit(main())
