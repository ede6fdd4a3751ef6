"""Training-only shaping of the interaction reward: a dense term linear in the graph distances.

The interaction reward multiplies exponentials of the distances, so where the agents are far from the
reference (a new body, early training) it is nearly flat: an action that halves d_l changes r_ic by
about 0.01 per step. The shaping adds ``weight * (offset - log_main)`` with ``log_main = w_l d_l +
w_ed d_ed + w_cp d_cp``, minus the log of r_ic's main factor, whose slope does not vanish far from
the reference. It is monotone in the same distances,
so it points the same way as r_ic; the logged and evaluated ``r_ic`` stays the env's own.

The term is offset and floored, ``weight * max(0, offset - log_main)``, so it never makes a step's
reward negative: a negative per-step reward would teach a body that can fall to end its episodes.
Where the floor holds, the term is flat again, so the offset (``OFFSET``) lies above what every
showcase pair scores standing still: a go2ar's arm vertices stand far higher over its L than a
person's do, so its pair starts far from the reference (docs/results.md).
"""

from __future__ import annotations

from typing import Any

import torch

#: The shaping's offset: above the 90th percentile of log_main under each showcase pair's zero action.
OFFSET = 20.0


class ShapedInteractionReward:
    """Wraps an env with ``InteractionEnv``'s interface; everything but the reward passes through."""

    def __init__(self, env: Any, weight: float = 0.1, offset: float = OFFSET) -> None:
        self.env = env
        self.weight = weight
        self.offset = offset
        w = env.reward_weights
        self.w_l, self.w_ed, self.w_cp = w.w_l, w.w_ed, w.w_cp

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self) -> dict:
        return self.env.reset()

    def step(self, actions: list[torch.Tensor]):
        obs, reward, done, info = self.env.step(actions)
        log_main = self.w_l * info["d_l"] + self.w_ed * info["d_ed"] + self.w_cp * info["d_cp"]
        return obs, reward + self.weight * (self.offset - log_main).clamp_min(0.0), done, info
