"""buddy-warp: learning physical interaction skills from two-person demonstrations.

The library: the SMPL skeleton table, interaction clips, embodiments, the Newton world batch
and the learning modules. Warp kernels live in the top-level ``kernels`` package.

Importing it makes Warp quiet before Warp starts (its banner and module-load lines shown only with
``BUDDY_WARP_VERBOSE=1`` or an entry point's ``--verbose``) and sends what Warp logs to stderr:
``buddy_warp.console``.
"""

import os

from buddy_warp.console import configure_output

__version__ = "0.1.0"

configure_output(verbose=os.environ.get("BUDDY_WARP_VERBOSE", "") not in ("", "0"))
