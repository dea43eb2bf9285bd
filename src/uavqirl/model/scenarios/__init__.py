"""The scenario file.

Reading, checking and writing a scenario (`scenario.Scenario`), its keys
by table (`uav_keys`, `map_keys`, `energy_keys`), the value rules and errors every key shares
(`scenario_format`), the checks of a whole scenario (`checks`), and the built-in presets
(`preset_files`, the TOML files and map images of ``presets/``).
"""
