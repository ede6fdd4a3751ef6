"""A legged body's gait generator: a trot its policy modulates, in the env's action space.

A body that declares a gait (``Embodiment.gait``: groups of feet that step together, in turn) gets
four more action columns after its joints: a swing ``s``, a turn ``w``, a lateral swing ``u`` and a
knee lift ``l``. Each step the env adds to the joint actions, before clipping them to [-1, 1] and
scaling them to targets, the trot of those amplitudes at the body's stride frequency
(``Embodiment.gait_frequency``): group k of G at phase ``phi_k = 2 pi (f t + k / G)``, t the
episode's time, each foot's hip pitch (the joint of its knee's parent link) swinging by
``(s + side w) sin(phi_k)`` (side: +1 for a foot left of the root in the neutral pose, -1 right of
it), its hip abduction (the joint of the hip pitch's parent link) by ``u sin(phi_k)``, and its knee
(the joint of the foot's link) bending by ``l max(0, cos(phi_k))``, in action units.

The amplitudes are read at the start of each stride and held through it: a policy's exploration
noise, drawn anew every step, then moves a whole stride and so the root (noise averaged over a
stride's steps, 20 at 3 Hz, would barely move it), and the hip swings, at zero at a stride's start,
change without a jump. The zero action from an episode's start is the neutral pose held, as for a body
without a gait; the body's observation gains the stride's phase (cos, sin).

Why: the open-loop trot of ``bench.gait`` walks the go2ar at up to 1 m/s without a fall, yet its
commands pretraining, searching the joints' space from the neutral pose, moved it at 0.15 m/s after
64 CPU minutes. With the trot's amplitudes as actions, walking where it is commanded is a matter of
four amplitudes' signs and sizes, each nearly one motion of the root (``bench.gait --generator``):
for the go2ar at 3 Hz, ``s`` walks it forward (+0.98 m/s at s = l = 1; back with the lift's sign
reversed), ``w`` turns it (+-1.0 rad/s at 0.5, lift 1), ``u`` steps it sideways (+-0.6 m/s at
0.5). Four shared amplitudes rather than one per foot, so that exploring them moves the root along
its command's axes, not into a turn by uneven legs; and the joint actions stay for the rest
(balance, the arm, the corrections of the stride). It is the policies-modulating-trajectory-generators
architecture of legged locomotion, with the simplest generator the declared gait gives.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from buddy_warp.embodiments import Embodiment
from buddy_warp.embodiments.embodiment import GAIT_COLUMNS
from buddy_warp.errors import BuddyError

#: width of the stride phase in a body's observation (cos, sin)
PHASE_DIM = 2


def gait_joints(embodiment: Embodiment) -> tuple[list[int], list[int], list[int], list[float], list[float]]:
    """Per foot of the body's gait, in the gait's order: the action column of its hip pitch (the
    joint of its knee's parent link), of its hip abduction (the joint of the hip pitch's parent link),
    of its knee (the joint of its foot's link), its phase offset in cycles (k / G for group k of G)
    and its side (+1 left of the root in the neutral pose, -1 right)."""
    if not embodiment.gait:
        raise BuddyError(f"{embodiment.name}: declares no gait")
    model = embodiment._compiled
    names = [j.name for j in embodiment.actuated_joints]
    hips, abductions, knees, offsets, sides = [], [], [], [], []
    for k, group in enumerate(embodiment.gait):
        for foot in group:
            knee = model.body(embodiment.vertex(foot).body).id
            hip = int(model.body_parentid[knee])
            for body_id, columns in ((knee, knees), (hip, hips), (int(model.body_parentid[hip]), abductions)):
                joint = model.joint(int(model.body_jntadr[body_id])).name
                if joint not in names:
                    raise BuddyError(f"{embodiment.name}: gait foot {foot!r} moves through {joint!r}, which is not actuated")
                columns.append(names.index(joint))
            offsets.append(k / len(embodiment.gait))
            sides.append(1.0 if embodiment.neutral.vertex_positions[foot][1] > 0 else -1.0)
    return hips, abductions, knees, offsets, sides


class GaitGenerator:
    """The trot of one body's declared gait (see the module docstring) in ``num_worlds`` worlds on
    ``device``: ``dims`` action columns (``GAIT_COLUMNS``) -> offsets of its ``joint_dim`` joint
    actions; ``held`` [num_worlds, dims]: the amplitudes of each world's current stride."""

    def __init__(self, embodiment: Embodiment, policy_dt: float, num_worlds: int = 1, device: str = "cpu") -> None:
        hips, abductions, knees, offsets, sides = gait_joints(embodiment)
        frequency = float(embodiment.gait_frequency)
        if not (math.isfinite(frequency) and frequency > 0):
            raise BuddyError(f"{embodiment.name}: gait_frequency must be a positive number of Hz, got {frequency!r}")
        self.feet = len(hips)
        self.dims = len(GAIT_COLUMNS)
        self.joint_dim = embodiment.action_dim
        self.cycles_per_step = frequency * policy_dt
        self._hips = torch.tensor(hips, dtype=torch.long, device=device)
        self._abductions = torch.tensor(abductions, dtype=torch.long, device=device)
        self._knees = torch.tensor(knees, dtype=torch.long, device=device)
        self._offsets = torch.tensor(offsets, dtype=torch.float32, device=device)
        self._sides = torch.tensor(sides, dtype=torch.float32, device=device)
        self.held = torch.zeros(num_worlds, self.dims, device=device)

    def pattern(self, modulation: torch.Tensor, cycles: torch.Tensor) -> torch.Tensor:
        """Joint action offsets [W, joint_dim] of ``modulation`` [W, dims] (``GAIT_COLUMNS``) at
        ``cycles`` [W] strides since the episode began."""
        dtype = modulation.dtype
        phase = 2.0 * math.pi * (cycles.to(dtype)[:, None] + self._offsets.to(dtype))  # [W, F]
        sin = torch.sin(phase)
        swing, turn, lateral, lift = modulation.unbind(1)
        out = torch.zeros(modulation.shape[0], self.joint_dim, dtype=dtype, device=modulation.device)
        out.index_copy_(1, self._hips, (swing[:, None] + turn[:, None] * self._sides.to(dtype)) * sin)
        out.index_copy_(1, self._abductions, lateral[:, None] * sin)
        out.index_copy_(1, self._knees, lift[:, None] * torch.cos(phase).clamp_min(0.0))
        return out

    def cycles(self, steps: torch.Tensor) -> torch.Tensor:
        """Strides [W] after ``steps`` [W] policy steps of an episode."""
        return steps.to(torch.float32) * self.cycles_per_step

    def stride_starts(self, steps: torch.Tensor) -> torch.Tensor:
        """[W] bool: policy step ``steps`` [W] of an episode begins a stride (its first step included)."""
        # step 0 is one too: the step before it lies in stride -1
        return torch.floor(self.cycles(steps) + 1e-4) > torch.floor(self.cycles(steps - 1) + 1e-4)

    def joint_actions(self, actions: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        """The body's joint actions [W, joint_dim] of its env actions ``actions`` [W, joint_dim + dims]
        (each clipped to [-1, 1]) at policy step ``steps`` [W] of their episodes, unclipped: the joint
        columns plus the trot of the amplitudes held since the stride began (taken from ``actions``
        where this step begins one). Call it once per step."""
        actions = actions.clamp(-1.0, 1.0)
        starts = self.stride_starts(steps)[:, None]
        self.held.copy_(torch.where(starts, actions[:, self.joint_dim :], self.held))
        return actions[:, : self.joint_dim] + self.pattern(self.held, self.cycles(steps))

    def phase(self, steps: torch.Tensor) -> torch.Tensor:
        """The stride's phase [W, 2] (cos, sin of 2 pi f t) at policy step ``steps`` [W]."""
        angle = 2.0 * math.pi * self.cycles(steps)
        return torch.stack((torch.cos(angle), torch.sin(angle)), dim=1)


def trot_actions(embodiment: Embodiment, time_s: float, frequency: float, swing: float, lift: float) -> np.ndarray:
    """An open-loop trot of a body that declares a gait as joint actions [action_dim] at ``time_s``:
    the generator's pattern (module docstring) at ``frequency`` with the swing ``swing``, no turn nor
    lateral swing, and the lift ``lift``, every other joint at its neutral target. It shows what a
    body's joint actions allow without learning: a gait reached by no policy yet is one of
    exploration, not of the body's reach."""
    generator = GaitGenerator(embodiment, policy_dt=1.0)
    modulation = torch.tensor([[swing, 0.0, 0.0, lift]], dtype=torch.float64)
    cycles = torch.tensor([frequency * time_s], dtype=torch.float64)
    return generator.pattern(modulation, cycles)[0].numpy()
