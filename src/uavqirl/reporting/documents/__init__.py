"""The reports.

One reproduction's (`report`, its Results part `results`, its comparisons of hyperparameter
sets `tunings` and of worlds `worlds`) and a team reproduction's (`team_report`).
"""
