"""The model: the lowest layer, which imports no other room of the package.

Its rooms, lowest first (a file imports only from its own room's lower files or lower rooms):
`arrays` and `limits` (array types, memory limits); `world` (the physics: channel, fading,
shadowing, energy, maps, the map generator); `scenarios` (the scenario file: keys, checks,
presets); `objectives` (ESUTR, quality); `uav` (one UAV's MDP and Gymnasium env); `teams` (the
joint step and the PettingZoo env); `planners` (the exact optima). Everything above it
(agents, experiments, reporting, studies, the command line) reads the one MDP that
`uavqirl.model.uav.mdp` builds from a `uavqirl.model.scenarios.scenario.Scenario`.
"""
