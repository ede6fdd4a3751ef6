"""buddy_warp.mujoco_c: C MuJoCo's step inside SolverMuJoCo against mujoco_warp's own step of the
same batch, that the replacement is what steps, the guard on Newton's solver, thread-count
independence, per-world resets, divergence, MuJoCo's warnings and the attach contract."""

from __future__ import annotations

import numpy as np
import pytest

from buddy_warp import mujoco_c
from buddy_warp.embodiments import get_embodiment
from buddy_warp.errors import BuddyError
from buddy_warp.world import build_world_batch

DT = 1.0 / 120.0


def batch(agents, worlds: int, physics: str, threads: int | None = None, sign: float = 1.0):
    """A batch whose PD targets are off the neutral pose (every joint moves), one offset per world."""
    b = build_world_batch((get_embodiment(agents[0]), get_embodiment(agents[1])), worlds, "cpu", physics, threads=threads)
    model, solver, s0, s1, control, world = b.model, b.solver, b.state_0, b.state_1, b.control, b.world
    assert b.physics == physics and (b.physics_core is not None) == (physics == "mujoco_c")
    target = control.joint_target_q.numpy().reshape(worlds, -1)
    pattern = 2 * (np.arange(target.shape[1]) % 2) - 1
    target += sign * 0.05 * pattern * (1.0 + 0.5 * np.arange(worlds))[:, None]
    control.joint_target_q.assign(target.reshape(-1))
    return {"model": model, "solver": solver, "s": [s0, s1], "control": control, "world": world}


def run(b, steps: int, dt: float = DT) -> None:
    for _ in range(steps):
        b["solver"].step(b["s"][0], b["s"][1], b["control"], None, dt)
        b["s"].reverse()


def joint_q(b) -> np.ndarray:
    return b["s"][0].joint_q.numpy().reshape(b["world"].num_worlds, -1).copy()


@pytest.mark.parametrize("agents", [("humanoid", "humanoid"), ("go2ar", "humanoid")])
def test_c_step_matches_mujoco_warps_step_of_the_same_batch(agents):
    finals, bodies = {}, {}
    for physics in ("mujoco_warp", "mujoco_c"):
        b = batch(agents, 3, physics)
        run(b, 30)
        finals[physics] = joint_q(b)
        bodies[physics] = b["s"][0].body_q.numpy()
    moved = np.abs(finals["mujoco_c"] - b["model"].joint_q.numpy().reshape(3, -1)).max()
    assert moved > 0.01
    np.testing.assert_allclose(finals["mujoco_c"], finals["mujoco_warp"], atol=1e-4)
    np.testing.assert_allclose(bodies["mujoco_c"], bodies["mujoco_warp"], atol=1e-4)  # forward kinematics on the result


def test_the_step_takes_the_solvers_timestep():
    finals = {}
    for physics in ("mujoco_warp", "mujoco_c"):
        b = batch(("stretch", "humanoid"), 2, physics)
        run(b, 6)
        run(b, 6, DT / 3)  # SolverMuJoCo sets the new dt on its model; the C batch must follow
        finals[physics] = joint_q(b)
    steady = batch(("stretch", "humanoid"), 2, "mujoco_c")
    run(steady, 12)
    assert np.abs(finals["mujoco_c"] - joint_q(steady)).max() > 1e-3  # the smaller steps did change the result
    np.testing.assert_allclose(finals["mujoco_c"], finals["mujoco_warp"], atol=1e-4)


def test_the_attached_core_is_what_steps_not_mujoco_warp(monkeypatch):
    """With mujoco_warp's own step made to fail, a mujoco_c batch still steps (and its core counts
    every advance) while a mujoco_warp batch fails: attach really replaced the advance."""
    import mujoco_warp

    c, warp = batch(("stretch", "stretch"), 2, "mujoco_c"), batch(("stretch", "stretch"), 2, "mujoco_warp")
    core = c["solver"]._mujoco_warp_step.core
    advances = []
    original = core.advance
    monkeypatch.setattr(core, "advance", lambda: (advances.append(1), original())[1])

    def mujoco_warp_step(*args, **kwargs):
        raise AssertionError("mujoco_warp's step ran")

    monkeypatch.setattr(mujoco_warp, "step", mujoco_warp_step)
    before = joint_q(c)
    run(c, 3)
    assert len(advances) == 3
    assert np.abs(joint_q(c) - before).max() > 1e-4  # and the state moved
    with pytest.raises(AssertionError, match="mujoco_warp's step ran"):
        run(warp, 1)


def test_attach_refuses_a_solver_whose_step_no_longer_calls_the_replaced_method():
    import newton

    class Renamed:  # a later Newton whose step advances through another method
        def _mujoco_warp_step(self):
            pass

        def step(self, state_in, state_out, control, contacts, dt):
            self._advance_worlds()

    class Removed:
        def step(self, state_in, state_out, control, contacts, dt):
            self._mujoco_warp_step()

    with pytest.raises(BuddyError, match=f"Renamed of Newton {newton.__version__} step\\(\\) no longer calls _mujoco_warp_step"):
        mujoco_c.attach(Renamed())
    with pytest.raises(BuddyError, match=f"Removed of Newton {newton.__version__} has no method _mujoco_warp_step"):
        mujoco_c.attach(Removed())
    mujoco_c.check_solver_contract(newton.solvers.SolverMuJoCo)  # the pinned Newton passes


def test_the_result_does_not_depend_on_the_threads():
    finals = []
    for threads in (1, 2, 3):
        b = batch(("humanoid", "humanoid"), 5, "mujoco_c", threads)
        assert b["solver"]._mujoco_warp_step.core.threads == threads
        run(b, 12)
        finals.append(joint_q(b))
    np.testing.assert_array_equal(finals[1], finals[0])
    np.testing.assert_array_equal(finals[2], finals[0])


def test_a_reset_world_restarts_like_a_fresh_one():
    import warp as wp

    fresh = batch(("humanoid", "humanoid"), 2, "mujoco_c")
    run(fresh, 8)
    used = batch(("humanoid", "humanoid"), 2, "mujoco_c")
    run(used, 8)
    mask = wp.array([False, True, False], dtype=wp.bool)  # world 1 (and not the global world)
    used["solver"].reset(used["s"][0], world_mask=mask)  # joint_q, joint_qd and the warm start of world 1
    run(used, 8)
    np.testing.assert_array_equal(joint_q(used)[1], joint_q(fresh)[1])
    assert np.abs(joint_q(used)[0] - joint_q(fresh)[0]).max() > 1e-3  # world 0 went on


@pytest.mark.filterwarnings("ignore::buddy_warp.mujoco_c.MujocoWarning")
def test_a_diverged_world_comes_back_as_nan_and_the_others_are_untouched():
    clean = batch(("humanoid", "humanoid"), 3, "mujoco_c")
    run(clean, 4)
    b = batch(("humanoid", "humanoid"), 3, "mujoco_c")
    run(b, 3)
    q = b["s"][0].joint_q.numpy().reshape(3, -1)
    q[1, 9] = np.nan  # C MuJoCo would silently reset this world to the model's qpos0
    b["s"][0].joint_q.assign(q.reshape(-1))
    run(b, 1)
    core = b["solver"]._mujoco_warp_step.core
    assert core.counts()["diverged_worlds"] == 1 and core.diverged[1]
    after = joint_q(b)
    assert np.isnan(after[1]).any()
    np.testing.assert_array_equal(after[[0, 2]], joint_q(clean)[[0, 2]])


def test_mujoco_warnings_are_reported_and_no_log_file_is_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    b = batch(("humanoid", "humanoid"), 2, "mujoco_c")
    q = b["s"][0].joint_q.numpy().reshape(2, -1)
    q[0, 9] = np.nan  # C MuJoCo warns of a bad qpos
    b["s"][0].joint_q.assign(q.reshape(-1))
    with pytest.warns(mujoco_c.MujocoWarning, match="MuJoCo: Nan, Inf or huge value in QPOS"):
        run(b, 1)
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT


def test_counts_are_the_contacts_and_rows_of_each_world():
    import mujoco

    b = batch(("stretch", "stretch"), 2, "mujoco_c")
    run(b, 4)
    core = b["solver"]._mujoco_warp_step.core
    # an independent count: the solver's model at world 0's state (standing: the contacts of its last step)
    data = mujoco.MjData(core.model)
    mujoco.mj_setState(core.model, data, core.state[0], core.spec)
    mujoco.mj_forward(core.model, data)
    assert core.ncon[0] == data.ncon > 0 and core.nefc[0] == data.nefc > 0
    counts = core.counts()
    assert counts["contacts"] == int(core.ncon.sum()) and counts["rows"] == int(core.nefc.max())
    assert counts["full_worlds"] == 0 and counts["diverged_worlds"] == 0


def test_attach_contract():
    import newton

    b = batch(("stretch", "stretch"), 2, "mujoco_c")
    solver = b["solver"]
    with pytest.raises(BuddyError, match="already"):
        mujoco_c.attach(solver)
    with pytest.raises(BuddyError, match="template model"):
        solver.notify_model_changed(newton.ModelFlags.BODY_INERTIAL_PROPERTIES)
    solver._mujoco_warp_step.core.close()
    assert "_mujoco_warp_step" not in solver.__dict__  # back to mujoco_warp's own step
    assert "notify_model_changed" not in solver.__dict__
    run(b, 2)  # and it still steps
    cpu_solver = newton.solvers.SolverMuJoCo(b["model"], use_mujoco_cpu=True, separate_worlds=True)
    with pytest.raises(BuddyError, match="mujoco_warp backend"):
        mujoco_c.attach(cpu_solver)
    assert mujoco_c.default_threads() >= 1
