"""The composition of the three packages: the rig, the simulation and the review together.

`sim` is the core; `rig` (the hardware and the virtual rig) and `analysis` (the review
of recordings) each build on it and never on each other; what needs all of them, the
demo (a test on the virtual rig, recorded, then reviewed against the simulation),
lives here, above them (the import contracts in pyproject.toml keep it so).
"""
