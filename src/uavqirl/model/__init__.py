"""The model: scenario files, the channel, the MDP, the Gymnasium environment, the exact planner.

The lowest layer: it imports no other room of the package. Everything above it (agents,
experiments, reporting, studies, the command line) reads the one MDP that `uavqirl.model.uav.mdp`
builds from a `uavqirl.model.scenarios.scenario.Scenario`.
"""
