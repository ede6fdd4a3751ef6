"""The Newton model of a world batch: N worlds, each one pair of agents (any two embodiments) on a
shared ground plane, the index layout that the environment reads its state through, and the batch
with its solver (``build_world_batch``: the one place a batch and its physics are put together).

Each world is built once as a pair (agent 0 then agent 1, each added with its embodiment's
``add_to_builder``) and replicated; Newton's world grouping keeps worlds from colliding with each
other while the two agents of one world do collide. Bodies, joint coordinates and dofs are laid out
world after world, so a per-world view is a reshape: ``body_q`` [W * bodies_per_world] ->
[W, bodies_per_world, 7], ``joint_q`` -> [W, coords_per_world], ``joint_qd`` -> [W, dofs_per_world].
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import newton
import warp as wp

from buddy_warp import mujoco_c
from buddy_warp.embodiments import ROOT_COORDS, ROOT_DOFS, Embodiment, register_geom_priority
from buddy_warp.errors import BuddyError

#: Template spacing of agent 1 from agent 0 (m), so the built default pose does not overlap; every
#: episode places the agents itself.
TEMPLATE_SPACING = 2.0

#: SolverMuJoCo settings of a pair world beyond its buffer sizes (``pair_solver_options``); none:
#: the solver stays at MuJoCo's defaults (Newton solver, pyramidal cone, implicitfast), which the
#: PD drives need (their damping needs the implicit integration); ``bench.sim`` compares others.
DEFAULT_SOLVER_OPTIONS: dict = {}


def pair_solver_options(embodiments, overrides: dict | None = None) -> dict:
    """SolverMuJoCo arguments of a pair world: per-world buffers of the two agents' summed
    ``contact_capacity`` (``nconmax``; mujoco_warp pools it over all worlds) and
    ``constraint_capacity`` (``njmax``), then ``DEFAULT_SOLVER_OPTIONS``, then ``overrides``.
    The buffers are sized to the bodies, not generously: oversized buffers cost time on the CPU."""
    options = {
        "nconmax": sum(e.contact_capacity for e in embodiments),
        "njmax": sum(e.constraint_capacity for e in embodiments),
        **DEFAULT_SOLVER_OPTIONS,
    }
    return {**options, **(overrides or {})}


def check_solver_options(options: dict, where: str) -> None:
    """BuddyError naming ``where`` unless ``options`` is a dict of SolverMuJoCo keyword arguments."""
    if not isinstance(options, dict):
        raise BuddyError(f"{where}: must be an object of SolverMuJoCo options, got {options!r}")
    known = set(inspect.signature(newton.solvers.SolverMuJoCo.__init__).parameters) - {"self", "model"}
    unknown = sorted(str(k) for k in set(options) - known)
    if unknown:
        raise BuddyError(f"{where}: unknown SolverMuJoCo option(s) {unknown}; known: {sorted(known)}")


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



@dataclass
class WorldBatch:
    """A world batch ready to step: the model and its layout, SolverMuJoCo on ``physics``, and the
    states and control it was built with. ``physics_core`` is the C MuJoCo core (``mujoco_c``) or
    None (mujoco_warp's kernels). ``state_0`` holds the neutral pose of every world; whoever steps
    the batch alternates ``state_0`` and ``state_1`` itself."""

    world: PairWorld
    model: newton.Model
    solver: newton.solvers.SolverMuJoCo
    state_0: newton.State
    state_1: newton.State
    control: newton.Control
    physics: str
    physics_core: mujoco_c.MujocoCCore | None


def build_world_batch(
    embodiments: tuple[Embodiment, Embodiment],
    num_worlds: int,
    device: str,
    physics: str = "auto",
    solver_options: dict | None = None,
    threads: int | None = None,
) -> WorldBatch:
    """``num_worlds`` worlds of the pair at the neutral pose with their solver: SolverMuJoCo with
    ``pair_solver_options(embodiments, solver_options)``, advanced by ``physics`` ("auto": mujoco_c
    on a CPU, mujoco_warp on a GPU; ``mujoco_c.resolve_physics``); mujoco_c runs on ``threads``
    threads (default: this process's share of the cores). C MuJoCo's warnings go to Python's
    ``warnings`` (``mujoco_c.report_mujoco_warnings``), not into the working folder."""
    physics = mujoco_c.resolve_physics(physics, device)
    if solver_options is not None:
        check_solver_options(solver_options, "solver_options")
    mujoco_c.report_mujoco_warnings()
    world = build_pair_world(embodiments, num_worlds, device)
    model = world.model
    state_0, state_1, control = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, state_0)
    solver = newton.solvers.SolverMuJoCo(model, **pair_solver_options(embodiments, solver_options))
    core = mujoco_c.attach(solver, threads) if physics == "mujoco_c" else None
    return WorldBatch(world, model, solver, state_0, state_1, control, physics, core)
