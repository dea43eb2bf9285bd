"""Reporting: statistics, claim rules, figures, the text map and the report of a results folder.

Reads what the experiments wrote; never runs a learner.
"""
