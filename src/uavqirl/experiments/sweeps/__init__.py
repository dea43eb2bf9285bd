"""Sweeps: many runs into one results directory.

Sweep files (`sweepfile`), the runner that skips finished runs and batches the rest
(`runner`), the backends that execute batches (`backends`: a local pool, Ray), Ctrl-C around
their delicate steps (`signals`), and the entry points (`sweep`).
"""
