"""Tuning: the learners' hyperparameters searched with Optuna (one study per learner), reported."""
