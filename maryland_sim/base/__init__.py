"""Base layer: the configuration schema and loaders, topic names and stamps, the kernel cache.

Imports nothing of the rig above it; every other layer (and maryland_control) builds on it.
"""
