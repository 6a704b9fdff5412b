import sys

from hasd_jax.cli import main

sys.exit(main())
