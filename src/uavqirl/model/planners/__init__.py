"""The exact planners.

One UAV's optima by dynamic programming (`planning`, with `plan`, the
entry point for any scenario), the exact two-UAV team optimum (`team_planning`) and, for a
team of any size, a joint flight by best response (`best_response`, its kernels in
`response_kernels`): a lower bound on the team optimum.
"""
