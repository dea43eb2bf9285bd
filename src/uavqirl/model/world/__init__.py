"""The world's physics, from positions to rates and energy.

The radio channel (`channel`: path loss, line of sight, SNR, rates), fading (`fading`),
shadowing (`shadowing`), the rotary-wing energy model (`energy`), city maps (`maps`: blocked
cells, geometric line of sight, distances) and the city-map generator (`citygen`). Nothing here
knows the MDP.
"""
