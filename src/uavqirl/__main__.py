"""``python -m uavqirl``: the command line (`uavqirl.cli`)."""

from uavqirl.cli import entry

raise SystemExit(entry())
