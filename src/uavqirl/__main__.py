"""``python -m uavqirl``: the command line (`uavqirl.cli`)."""

from uavqirl.cli import main

raise SystemExit(main())
