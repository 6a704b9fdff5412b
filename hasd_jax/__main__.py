from hasd_jax.cli import _exit, main

_exit(main())
