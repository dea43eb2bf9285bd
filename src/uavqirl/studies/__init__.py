"""Studies: the paper's reproduction and the robustness study.

Each runs experiments and writes their reports; the command line calls them.
"""
