"""The test suite (``make test``; ``make test-fast`` leaves out the tests marked slow)."""
