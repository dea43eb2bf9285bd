"""Experiments: runs, sweep files, the runner and its backends, the durable results store.

Above the model and the agents: a run (`uavqirl.experiments.runs.RunSpec`) is one training of
one learner on one scenario; a sweep file names many; the backends execute them (a local
process pool or Ray) and the store keeps every finished run, atomically, so that a killed
sweep resumes.
"""
