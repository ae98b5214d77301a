"""``python -m icf_jax.cli``: the ``icf`` command."""

import sys

from . import main

sys.exit(main())
