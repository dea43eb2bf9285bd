"""``python -m uavqirl``: the command line (`uavqirl.cli.app`), as the console script runs it."""

from uavqirl_console import main

raise SystemExit(main())
