"""Several UAVs.

The joint step and the team model (`team`), and the PettingZoo environment
(`team_env`).
"""
