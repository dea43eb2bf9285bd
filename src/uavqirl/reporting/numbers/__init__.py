"""The numbers a report is made of.

The runner's tables as DataFrames (`frames`, `data`), the statistics (`statistics`), the
convergence figures recomputed from the tables (`convergence`), the per-setting summaries
(`summary`) and what the paper's MDP rewards (`facts`).
"""
