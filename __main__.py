"""``python -m mpm_testbed``: the ``mpm`` command line."""

import sys

try:
    from mpm_testbed.scenarios.cli import main
except KeyboardInterrupt:  # Ctrl-C while the command line loads: one line, as in main()
    print("mpm: interrupted", file=sys.stderr)
    raise SystemExit(130) from None

raise SystemExit(main())
