"""The figures.

Maps over the reward field (`fieldmaps`, `citymaps`, `policymap`, `maps`), curves over training
(`curves`), the paper's Fig. 3 (`plots`), sensitivity heat-maps (`sensitivity`), a team's
flight (`team_figures`) and the terminal's text maps (`textmap`).
"""
