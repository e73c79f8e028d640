"""``python -m nurbs_env.benchmarks [NAME [options]]``: see :mod:`nurbs_env.benchmarks`."""

import sys

from . import main

sys.exit(main())
