"""``python -m netm_jax``: the ``netm-jax`` command line."""

import sys

from netm_jax.cli import main

sys.exit(main())
