"""``python -m mpm_testbed``: the ``mpm`` command line."""

from mpm_testbed.scenarios.cli import main

raise SystemExit(main())
