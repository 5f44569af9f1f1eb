"""Base layer of the simulator: the rig's parameter files and their loaders, topic names and
stamps, memory bounds and output paths.

Builds on `maryland_control` (the declaration engine and the gains schema) and imports nothing
of the simulator above it; every other layer of `maryland_sim` builds on it.
"""
