"""``python -m netm_jax.cli``: the ``netm-jax`` command line (as ``python -m netm_jax``)."""

import sys

from netm_jax.cli import main

sys.exit(main())
