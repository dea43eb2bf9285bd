"""The exact planners.

One UAV's optima by dynamic programming (`planning`, with `plan`, the
entry point for any scenario) and the exact two-UAV team optimum (`team_planning`).
"""
