"""Training-only shaping of the interaction reward: a dense term that falls with the graph distances.

The interaction reward multiplies exponentials of the distances, so where the agents are far from the
reference (a new body, early training) it is nearly flat: an action that halves d_l changes r_ic by
about 0.01 per step. The shaping adds a term of ``log_main = w_l d_l + w_ed d_ed + w_cp d_cp``, minus
the log of r_ic's main factor. It is monotone in the same distances, so it points the same way as
r_ic; the logged and evaluated ``r_ic`` stays the env's own.

    shaping = weight * (offset - log_main)                           for log_main <= offset - tail
            = weight * tail^2 / (log_main - offset + 2 tail)         beyond

Near the reference it is linear, its slope the same wherever the pair is. Beyond the knee (``offset -
tail``) it goes on with the value and slope it had there, its slope falling as the inverse square of
the distance past the knee: it stays positive, so it never makes a step's reward negative (a negative
per-step reward would teach a body that can fall to end its episodes), and it never goes flat. A term
floored at 0 did go flat: under the exploration noise a go2ar pair's episodes drift past log_main 40
within 150 steps, where a floored term gave no gradient (docs/results.md, "A shaping that
never goes flat"). Below the knee, near the reference, its values are the floored term's.
"""

from __future__ import annotations

from typing import Any

import torch

#: Where the linear part would reach 0: above the 90th percentile of log_main under each showcase
#: pair's zero action.
OFFSET = 20.0
#: The linear part's value where it ends, and the scale of the tail beyond.
TAIL = 10.0


def shaping_term(log_main: torch.Tensor, offset: float = OFFSET, tail: float = TAIL) -> torch.Tensor:
    """The shaping per unit weight (the module's formula): positive, decreasing, its slope continuous."""
    knee = offset - tail
    far = tail * tail / ((log_main - knee).clamp_min(0.0) + tail)
    return torch.where(log_main <= knee, offset - log_main, far)


class ShapedInteractionReward:
    """Wraps an env with ``InteractionEnv``'s interface; everything but the reward passes through."""

    def __init__(self, env: Any, weight: float = 0.1, offset: float = OFFSET, tail: float = TAIL) -> None:
        self.env = env
        self.weight = weight
        self.offset, self.tail = offset, tail
        w = env.reward_weights
        self.w_l, self.w_ed, self.w_cp = w.w_l, w.w_ed, w.w_cp

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self) -> dict:
        return self.env.reset()

    def step(self, actions: list[torch.Tensor]):
        obs, reward, done, info = self.env.step(actions)
        log_main = self.w_l * info["d_l"] + self.w_ed * info["d_ed"] + self.w_cp * info["d_cp"]
        return obs, reward + self.weight * shaping_term(log_main, self.offset, self.tail), done, info
