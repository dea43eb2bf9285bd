"""Golden records of the package's seeded results (``records.py``)."""
