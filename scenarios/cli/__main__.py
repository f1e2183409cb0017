"""``python -m mpm_testbed.scenarios.cli``: the ``mpm`` command line."""

from . import main

raise SystemExit(main())
