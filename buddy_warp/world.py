"""The Newton model of a world batch: N worlds, each one pair of agents (any two embodiments) on a
shared ground plane, and the index layout that the environment reads its state through.

Each world is built once as a pair (agent 0 then agent 1, each added with its embodiment's
``add_to_builder``) and replicated; Newton's world grouping keeps worlds from colliding with each
other while the two agents of one world do collide. Bodies, joint coordinates and dofs are laid out
world after world, so a per-world view is a reshape: ``body_q`` [W * bodies_per_world] ->
[W, bodies_per_world, 7], ``joint_q`` -> [W, coords_per_world], ``joint_qd`` -> [W, dofs_per_world].
"""

from __future__ import annotations

from dataclasses import dataclass

import newton
import numpy as np
import warp as wp

from buddy_warp.embodiments import ROOT_COORDS, ROOT_DOFS, Embodiment, register_geom_priority
from buddy_warp.errors import BuddyError

#: Template spacing of agent 1 from agent 0 (m), so the built default pose does not overlap; every
#: episode places the agents itself.
TEMPLATE_SPACING = 2.0

#: SolverMuJoCo settings of a pair world beyond its buffer sizes (``pair_solver_options``); none:
#: the solver stays at MuJoCo's defaults (Newton solver, pyramidal cone, implicitfast, 100 iterations,
#: tolerance 1e-8), measured on the 2-core CPU with the humanoid pair at 64 worlds, interleaved with
#: C MuJoCo under the same settings: the Newton solver converges in ~1 iteration a step, so capping
#: ``iterations``/``ls_iterations`` or loosening ``tolerance`` saves nothing; CG takes 8-17 iterations
#: and is slower; the elliptic cone is ~25% slower; ``euler`` goes NaN (the PD damping needs the
#: implicit integration); a dense Jacobian is refused for nv > 60. What dominated was not an option:
#: the dense Cholesky of the world's constraint Hessian and the level-by-level inertia factorization,
#: both replaced on the CPU by ``buddy_warp.cpu_fastpath``.
DEFAULT_SOLVER_OPTIONS: dict = {}


def pair_solver_options(embodiments, overrides: dict | None = None) -> dict:
    """SolverMuJoCo arguments of a pair world: per-world buffers of the two agents' summed
    ``contact_capacity`` (``nconmax``; mujoco_warp pools it over all worlds) and
    ``constraint_capacity`` (``njmax``), then ``DEFAULT_SOLVER_OPTIONS``, then ``overrides``.
    Oversized buffers cost time on the CPU (a Stretch pair at 512 worlds steps 22% faster with
    32 / 128 than with the 128 / 400 it had before)."""
    options = {
        "nconmax": sum(e.contact_capacity for e in embodiments),
        "njmax": sum(e.constraint_capacity for e in embodiments),
        **DEFAULT_SOLVER_OPTIONS,
    }
    return {**options, **(overrides or {})}


@dataclass(frozen=True)
class AgentSlot:
    """Where one agent lives inside a world (indices local to the world).

    Coordinates ``coord_offset .. coord_offset + 7`` are the free root (position, quaternion xyzw),
    then one per actuated joint; dofs ``dof_offset .. + 6`` the root velocity (linear, angular), then
    one per actuated joint, in the embodiment's order (``Embodiment.actuated_joints``).
    """

    embodiment: Embodiment
    body_offset: int
    body_count: int
    coord_offset: int
    dof_offset: int
    root_body: int  # world-local body index of the root body

    @property
    def action_dim(self) -> int:
        return self.embodiment.action_dim

    @property
    def coord_count(self) -> int:
        return self.embodiment.coord_count

    @property
    def dof_count(self) -> int:
        return self.embodiment.dof_count

    @property
    def joint_coords(self) -> slice:
        """World-local coordinates of the actuated joints: [action_dim]."""
        return slice(self.coord_offset + ROOT_COORDS, self.coord_offset + self.coord_count)

    @property
    def joint_dofs(self) -> slice:
        """World-local dofs of the actuated joints: [action_dim]."""
        return slice(self.dof_offset + ROOT_DOFS, self.dof_offset + self.dof_count)


@dataclass
class PairWorld:
    """A finalized Newton model of ``num_worlds`` worlds of two agents, with its layout."""

    model: newton.Model
    agents: tuple[AgentSlot, AgentSlot]
    num_worlds: int
    bodies_per_world: int
    coords_per_world: int
    dofs_per_world: int


def build_pair_builder(embodiments: tuple[Embodiment, Embodiment]) -> tuple[newton.ModelBuilder, tuple[AgentSlot, AgentSlot]]:
    """One world's builder: agent 0 at the origin, agent 1 ``TEMPLATE_SPACING`` ahead of it."""
    pair = newton.ModelBuilder()
    slots = []
    for a, emb in enumerate(embodiments):
        layout = emb.add_to_builder(pair, wp.transform((TEMPLATE_SPACING * a, 0.0, 0.0), wp.quat_identity()))
        slots.append(
            AgentSlot(
                embodiment=emb,
                body_offset=layout.body_start,
                body_count=layout.body_count,
                coord_offset=layout.coord_start,
                dof_offset=layout.dof_start,
                root_body=layout.body_start + emb.body_index(emb.root_body),
            )
        )
    return pair, (slots[0], slots[1])


def build_pair_world(embodiments: tuple[Embodiment, Embodiment], num_worlds: int, device: str) -> PairWorld:
    """Build and finalize ``num_worlds`` worlds of the two embodiments on one ground plane."""
    if num_worlds < 1:
        raise BuddyError(f"num_worlds must be at least 1, got {num_worlds}")
    pair, slots = build_pair_builder(embodiments)
    scene = newton.ModelBuilder()
    register_geom_priority(scene)
    scene.rigid_gap = 0.0  # as the agents' shapes (Embodiment.add_to_builder): no inactive contact band
    scene.add_ground_plane()
    scene.replicate(pair, copy_count=num_worlds)
    model = scene.finalize(device=device)
    return PairWorld(
        model=model,
        agents=slots,
        num_worlds=num_worlds,
        bodies_per_world=pair.body_count,
        coords_per_world=pair.joint_coord_count,
        dofs_per_world=pair.joint_dof_count,
    )

