"""The paper's claims and their verdicts.

The rules that decide each claim (`claims`) and the verdicts as records and report sections
(`verdicts`).
"""
