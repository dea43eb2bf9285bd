"""The ``uavqirl`` command line (`uavqirl.cli.app.main`); the top layer."""
