"""What the entry points print: Warp quiet by default and never on stdout."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = """
import torch
import buddy_warp
from kernels.interaction_graph import full_graph_features
out = full_graph_features(torch.zeros(1, 22, 3), torch.ones(1, 22, 3))
print("result", float(out.sum()))
"""


def run(verbose: bool) -> subprocess.CompletedProcess:
    env = dict(os.environ, BUDDY_WARP_VERBOSE="1" if verbose else "0")
    return subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)


def test_warp_is_quiet_by_default_and_its_messages_never_reach_stdout():
    quiet, verbose = run(False), run(True)
    assert quiet.returncode == 0 and verbose.returncode == 0, quiet.stderr + verbose.stderr
    expected = f"result {22 * 22 * 3 * 1.0 + 22 * 22 * 3 * 0.5}"
    assert quiet.stdout.strip() == expected and verbose.stdout.strip() == expected
    assert "initialized" not in quiet.stderr and "Module" not in quiet.stderr
    assert "Warp 1.19" in verbose.stderr and "Module" in verbose.stderr


def test_a_bad_option_is_one_line_on_stderr_from_a_fresh_process():
    done = subprocess.run(
        [sys.executable, "-m", "train.transfer", "--scene", "no_such_scene"], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.strip().splitlines() == [
        "error: --scene: unknown scene 'no_such_scene'; known: circling, handshake, sparring, dancing, rock_paper_scissors"
    ]
