"""buddy-warp: learning physical interaction skills from two-person demonstrations.

The library: the SMPL skeleton table, interaction clips, embodiments, the Newton world batch
and the learning modules. Warp kernels live in the top-level ``kernels`` package.
"""

__version__ = "0.1.0"
