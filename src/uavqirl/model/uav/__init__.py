"""One UAV.

Its MDP over cells and actions (`mdp`: the one step rule, the formulations, the
model's arrays) and its Gymnasium environment (`env`, ``uavqirl/UAVUplink-v0``).
"""
