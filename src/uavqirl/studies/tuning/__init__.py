"""`uavqirl tune`: hyperparameter search on Optuna, one study per learner, equal budgets.

- `uavqirl.studies.tuning.space`: the search space, read from each learner's hyperparameter
  table (`uavqirl.agents.Search`), as Optuna distributions.
- `uavqirl.studies.tuning.objective`: the objective, the tie rule and the held-back rule, the
  one definition `benchmarks/tuning.py` uses too.
- `uavqirl.studies.tuning.studies`: storages, studies, their definitions, samplers, pruners.
- `uavqirl.studies.tuning.trials`: one trial: its runs trained side by side, checkpoint group by
  checkpoint group, for the pruner.
- `uavqirl.studies.tuning.engine`: what a tune runs (`TuneConfig`) and each learner's study:
  resume, workers, progress.
- `uavqirl.studies.tuning.results`: the winners, the defaults, the held-back check, the file.
- `uavqirl.studies.tuning.tune`: `tune`, the whole run (the command's).
- `uavqirl.studies.tuning.report` (figures in `uavqirl.studies.tuning.report_figures`):
  ``--report DIR``: figures and report.md.
"""
