"""Warp kernels of buddy-warp: pure functions of arrays, batched over worlds.

Nothing here imports the rest of the project. Device follows the inputs; CPU by default.
"""
