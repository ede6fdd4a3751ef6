"""C MuJoCo as the physics core of Newton's SolverMuJoCo, over every world of a batch, in threads.

Newton's SolverMuJoCo converts a Newton model into one MuJoCo model per world and, each step, moves
the Newton state and control into MuJoCo's data (``_apply_mjc_control``, ``_update_mjc_data``),
advances it (``_mujoco_warp_step``), and moves the result back (``_update_newton_state``: joint
coordinates, then forward kinematics into ``state.body_q``). Its own C MuJoCo mode
(``use_mujoco_cpu=True``) simulates only the template world. ``attach`` keeps the solver and all
its conversions and replaces only the advance: each world's MuJoCo state is read from the solver's
``mjw_data`` (a zero-copy view on the CPU), stepped by ``mj_step`` on the solver's own compiled
``mj_model``, and written back. The stepping is MuJoCo's own batch (``mujoco.batch.Batch``): a C++
loop over the worlds on a pool of native threads, each with one ``MjData`` into which a world's
whole integration state is loaded before its step (``mjSTATE_INTEGRATION``: everything ``mj_step``
depends on, warm start included), so the memory does not grow with the batch, and the result is
bit-identical at any thread count.

Why: on a CPU, Warp runs each kernel on one thread and mujoco_warp's step is many small launches
shaped for a GPU, while C MuJoCo steps a world in one call and the batch spreads the worlds over
every core (``bench.sim`` measures both). The solver's contract is unchanged: the same state,
control and reset, the same model (the solver's ``mj_model`` is the one ``mjw_model`` was put
from), each world stepped exactly as MuJoCo steps it. It is a CPU backend: ``attach`` refuses a
CUDA solver.

    solver = newton.solvers.SolverMuJoCo(model, ...)
    core = mujoco_c.attach(solver)           # from now on solver.step advances in C MuJoCo
    core.counts()                             # contacts and constraint rows of the last step

``attach`` replaces a private method, so it first checks that the installed Newton's
``SolverMuJoCo.step`` still advances through it (``check_solver_contract``) and refuses otherwise,
naming the Newton version. MuJoCo's warnings (a bad state, a full arena) would go to
``MUJOCO_LOG.TXT`` in the working folder and to stdout; ``report_mujoco_warnings`` (called by
``buddy_warp.world.build_world_batch``) routes them to Python's ``warnings`` instead.
"""

from __future__ import annotations

import inspect
import os
import threading
import warnings

import numpy as np

from buddy_warp.errors import BuddyError

#: the physics a world batch can run on: "mujoco_c" (this module), "mujoco_warp" (its Warp kernels),
#: "auto" (mujoco_c on a CPU, mujoco_warp on a GPU)
PHYSICS = ("auto", "mujoco_c", "mujoco_warp")


def resolve_physics(physics: str, device: str) -> str:
    """``physics`` for a batch on ``device`` ("auto" resolved); a BuddyError if unknown or impossible."""
    if physics not in PHYSICS:
        raise BuddyError(f"physics {physics!r}: expected one of {', '.join(PHYSICS)}")
    on_cpu = not str(device).startswith("cuda")
    if physics == "auto":
        return "mujoco_c" if on_cpu else "mujoco_warp"
    if physics == "mujoco_c" and not on_cpu:
        raise BuddyError(f"physics mujoco_c runs on the CPU, not on {device}; use mujoco_warp")
    return physics


#: mjtState components of ``mjSTATE_INTEGRATION`` -> the mujoco_warp Data field holding them
_FIELDS = {
    "TIME": "time",
    "QPOS": "qpos",
    "QVEL": "qvel",
    "ACT": "act",
    "HISTORY": "history",
    "WARMSTART": "qacc_warmstart",
    "CTRL": "ctrl",
    "QFRC_APPLIED": "qfrc_applied",
    "XFRC_APPLIED": "xfrc_applied",
    "EQ_ACTIVE": "eq_active",
    "MOCAP_POS": "mocap_pos",
    "MOCAP_QUAT": "mocap_quat",
    "USERDATA": "userdata",
    "PLUGIN": "plugin_state",
}
#: the components ``mj_step`` changes: written back after each step
_OUTPUTS = ("TIME", "QPOS", "QVEL", "ACT", "HISTORY", "WARMSTART", "PLUGIN")
#: mjtWarnings of a bad position, velocity or acceleration (MuJoCo then resets the world), and of
#: the arena running out of room for contacts or constraint rows
_BAD_STATE = ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC")
_ARENA_FULL = ("mjWARN_CONTACTFULL", "mjWARN_CNSTRFULL")


def default_threads() -> int:
    """This process's share of the cores it may run on (split between the processes of a torchrun
    launch on one host)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    return max(1, cores // max(1, int(os.environ.get("LOCAL_WORLD_SIZE", "1"))))


#: the SolverMuJoCo method ``attach`` replaces: its mujoco_warp advance of every world
REPLACED_METHOD = "_mujoco_warp_step"


class MujocoWarning(RuntimeWarning):
    """A warning of C MuJoCo (e.g. a non-finite state, a full arena), reported through ``warnings``."""


def _report_warning(message: str) -> None:
    warnings.warn(f"MuJoCo: {message.strip()}", MujocoWarning)


def report_mujoco_warnings() -> None:
    """Route C MuJoCo's warnings of this process to Python's ``warnings`` (category
    ``MujocoWarning``) in place of its default handler, which appends them to ``MUJOCO_LOG.TXT`` in
    the current folder and prints them. A handler someone else installed is kept."""
    import mujoco

    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_report_warning)


def check_solver_contract(solver_class: type) -> None:
    """BuddyError unless ``solver_class.step`` still advances its worlds through the method that
    ``attach`` replaces (a Newton release that renamed or inlined it would silently bypass C MuJoCo)."""
    import newton

    step = getattr(solver_class, "step", None)
    code = getattr(inspect.unwrap(step), "__code__", None) if callable(step) else None
    if not callable(getattr(solver_class, REPLACED_METHOD, None)):
        problem = f"has no method {REPLACED_METHOD}"
    elif code is None or REPLACED_METHOD not in code.co_names:  # the names step() looks up
        problem = f"step() no longer calls {REPLACED_METHOD}"
    else:
        return
    raise BuddyError(
        f"mujoco_c: {solver_class.__name__} of Newton {newton.__version__} {problem}; this buddy_warp "
        "replaces that method, so it needs the Newton release it pins (or use physics mujoco_warp)"
    )


class MujocoCCore:
    """The C MuJoCo advance of one SolverMuJoCo (see the module's text); made by ``attach``."""

    def __init__(self, solver, threads: int | None = None) -> None:
        import mujoco
        from mujoco import batch as mujoco_batch

        check_solver_contract(type(solver))
        if getattr(solver, "use_mujoco_cpu", False) or getattr(solver, "mjw_data", None) is None:
            raise BuddyError("mujoco_c.attach needs a SolverMuJoCo on its mujoco_warp backend (use_mujoco_cpu=False)")
        if solver.mjw_data.qpos.device.is_cuda:
            raise BuddyError("mujoco_c.attach runs on the CPU; this solver is on " + str(solver.mjw_data.qpos.device))
        if getattr(solver, "_use_speculative_contacts", False):
            raise BuddyError("mujoco_c.attach does not support use_speculative_contacts")
        if isinstance(getattr(solver, REPLACED_METHOD, None), _Advance):
            raise BuddyError("this solver already has a C MuJoCo core attached")
        self._mujoco_batch = mujoco_batch
        self.solver = solver
        self.model = solver.mj_model
        data = solver.mjw_data
        self.num_worlds = int(data.nworld)
        self.threads = max(1, min(int(threads or default_threads()), self.num_worlds))

        # one world's mjSTATE_INTEGRATION vector: its components in bit order, each a slice
        self.spec = int(mujoco.mjtState.mjSTATE_INTEGRATION)
        self.state_size = mujoco.mj_stateSize(self.model, self.spec)
        self._inputs: list[tuple[slice, np.ndarray]] = []  # (slice of the state, [W, size] view of mjw_data)
        self._outputs: list[tuple[slice, np.ndarray]] = []
        offset = 0
        for name in _FIELDS:
            size = mujoco.mj_stateSize(self.model, int(getattr(mujoco.mjtState, "mjSTATE_" + name)))
            if size == 0:
                continue
            field = getattr(data, _FIELDS[name], None)
            if field is None:
                raise BuddyError(f"mujoco_c: the model has MuJoCo state {name} ({size} values) that mujoco_warp's Data does not hold")
            view = field.numpy().reshape(self.num_worlds, -1)  # zero-copy on the CPU
            if view.shape[1] != size:
                raise BuddyError(f"mujoco_c: MuJoCo state {name} has {size} values a world, mujoco_warp's {_FIELDS[name]} {view.shape[1]}")
            part = (slice(offset, offset + size), view)
            self._inputs.append(part)
            if name == "QPOS":
                self._qpos = part[0]
            if name in _OUTPUTS:
                self._outputs.append(part)
            offset += size
        if offset != self.state_size:
            raise BuddyError(f"mujoco_c: mjSTATE_INTEGRATION has {self.state_size} values, its components {offset}")

        self._batch = mujoco_batch.Batch(self.model, self.num_worlds, self.threads)  # a copy of the model
        if self._batch.nstate != self.state_size:
            raise BuddyError(f"mujoco_c: MuJoCo's batch holds {self._batch.nstate} state values a world, mjSTATE_INTEGRATION {self.state_size}")
        self.state = self._batch.state  # [W, state_size], live: each world's row, loaded before its step and saved after it
        self.ncon = self._batch.bind("ncon")  # contacts of each world's last step (read-only, live)
        self.nefc = self._batch.bind("nefc")  # constraint rows of each world's last step
        self._timestep = np.full(self.num_worlds, self.model.opt.timestep)  # the batch's, per world
        # each world's warning counters [W, mjNWARNING, (lastinfo, number)], live and writable; those
        # of interest are zeroed before every step (a bad state makes MuJoCo reset the world, its
        # counters included, so only a count from zero is reliable)
        self._warnings = self._batch.warning
        self._bad = [int(getattr(mujoco.mjtWarning, k)) for k in _BAD_STATE]
        self._arena = [int(getattr(mujoco.mjtWarning, k)) for k in _ARENA_FULL]
        self._watched = self._bad + self._arena
        #: worlds whose state went bad in the last step: C MuJoCo resets such a world to the model's
        #: qpos0 and warns; here its joint coordinates become NaN instead, as on mujoco_warp, so the
        #: caller sees the divergence (InteractionEnv resets the world)
        self.diverged = np.zeros(self.num_worlds, bool)
        self.full = np.zeros(self.num_worlds, bool)  # worlds whose step ran out of MuJoCo's arena
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ stepping

    def _sync_timestep(self) -> None:
        """The solver's timestep (SolverMuJoCo sets it on ``mjw_model`` from ``step``'s dt), per world."""
        timestep = np.broadcast_to(self.solver.mjw_model.opt.timestep.numpy(), (self.num_worlds,))
        if not np.array_equal(timestep, self._timestep):
            self._batch.expand("opt.timestep")[:] = timestep
            self._timestep = timestep.copy()

    def advance(self) -> None:
        """One step of every world, from and back into the solver's ``mjw_data``."""
        with self._lock:  # the state rows are this core's alone
            self._sync_timestep()
            state, warnings = self.state, self._warnings
            for part, view in self._inputs:
                state[:, part] = view
            warnings[:, self._watched, 1] = 0
            try:
                self._batch.step()
            except self._mujoco_batch.SimulationError as e:
                raise BuddyError(f"mujoco_c: {e}") from None
            np.any(warnings[:, self._bad, 1], axis=1, out=self.diverged)
            np.any(warnings[:, self._arena, 1], axis=1, out=self.full)
            if self.diverged.any():
                state[self.diverged, self._qpos] = np.nan
            for part, view in self._outputs:
                view[...] = state[:, part]

    def counts(self) -> dict:
        """Contacts (all worlds) and constraint rows (the fullest world) of the last step, and the
        worlds whose step ran out of MuJoCo's arena (C MuJoCo sizes contacts and rows per step
        within it; the arena of the model's ``memory`` setting) or diverged."""
        return {
            "contacts": int(self.ncon.sum()),
            "rows": int(self.nefc.max()),
            "full_worlds": int(self.full.sum()),
            "diverged_worlds": int(self.diverged.sum()),
        }

    def close(self) -> None:
        """Give the solver its mujoco_warp advance back (the batch and its threads go with this core)."""
        if isinstance(self.solver.__dict__.get(REPLACED_METHOD), _Advance):
            del self.solver.__dict__[REPLACED_METHOD]
            self.solver.__dict__.pop("notify_model_changed", None)


class _Advance:
    """The callable that stands in for the solver's ``REPLACED_METHOD``."""

    def __init__(self, core: MujocoCCore) -> None:
        self.core = core

    def __call__(self) -> None:
        self.core.advance()


def _model_changes_refused(flags) -> None:
    raise BuddyError(
        "mujoco_c steps every world with the solver's one compiled template model, so it cannot take "
        "model changes (notify_model_changed); use physics mujoco_warp for per-world model properties"
    )


def attach(solver, threads: int | None = None) -> MujocoCCore:
    """Make ``solver`` (a SolverMuJoCo on the CPU) advance its worlds in C MuJoCo on ``threads``
    threads (default: this process's cores). Returns the core (``counts()``, ``close()``). Model
    changes after this (``notify_model_changed``) are refused: every world steps the template model.
    A BuddyError if the installed Newton's solver no longer steps through ``REPLACED_METHOD``."""
    core = MujocoCCore(solver, threads)
    setattr(solver, REPLACED_METHOD, _Advance(core))  # instance attributes: the class keeps its methods
    solver.notify_model_changed = _model_changes_refused
    return core


