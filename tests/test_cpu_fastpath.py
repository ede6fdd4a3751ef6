"""buddy_warp.cpu_fastpath: the sparse Newton-direction and inertia factorizations against float64
NumPy on random tree-structured matrices, against mujoco_warp's own kernels on the humanoid pair,
and whole trajectories against the stock solver."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from buddy_warp import cpu_fastpath
from buddy_warp.cpu_fastpath import dof_tree


def random_forest(rng: np.random.Generator, sizes: tuple[int, ...]) -> np.ndarray:
    """Parents of a forest of random trees in depth-first order (each new dof hangs off a random
    dof of the current root-to-leaf path, so subtrees stay contiguous)."""
    parent = []
    for size in sizes:
        base = len(parent)
        path = [base]
        parent.append(-1)
        for k in range(base + 1, base + size):
            path = path[: rng.integers(1, len(path) + 1)]
            parent.append(path[-1])
            path.append(k)
    return np.asarray(parent)


def tree_spd(rng: np.random.Generator, parent: np.ndarray) -> np.ndarray:
    """A random SPD matrix whose pattern is the tree's (entry (i, j) nonzero only for ancestors)."""
    nv = len(parent)
    L = np.eye(nv)
    for k in range(nv):
        p = parent[k]
        while p >= 0:
            L[k, p] = rng.normal(0.0, 0.5)
            p = parent[p]
    D = np.diag(rng.uniform(0.5, 2.0, nv))
    return L.T @ D @ L


def ancestors(parent: np.ndarray, k: int) -> list[int]:
    out, p = [], parent[k]
    while p >= 0:
        out.append(int(p))
        p = parent[p]
    return out


def test_dof_tree_lists_ancestors_nearest_first_and_subtree_ranges():
    #   0 - 1 - 2      5 - 6
    #        \- 3 - 4
    parent = np.array([-1, 0, 1, 1, 3, -1, 5])
    adr, num, anc, end = dof_tree(parent)
    assert [list(anc[adr[k] : adr[k] + num[k]]) for k in range(7)] == [[], [0], [1, 0], [1, 0], [3, 1, 0], [], [5]]
    assert list(end) == [5, 5, 3, 5, 5, 7, 7]
    rng = np.random.default_rng(0)
    for _ in range(5):
        parent = random_forest(rng, (9, 14))
        adr, num, anc, end = dof_tree(parent)
        for i in range(len(parent)):
            descendants = [j for j in range(len(parent)) if i in ancestors(parent, j)]
            assert descendants == list(range(i + 1, end[i]))
            assert list(anc[adr[i] : adr[i] + num[i]]) == ancestors(parent, i)


def test_dof_tree_refuses_orders_it_cannot_use():
    with pytest.raises(ValueError, match="precede"):
        dof_tree(np.array([1, -1]))
    with pytest.raises(ValueError, match="not its descendant"):  # 2 sits inside 0's range, under 1
        dof_tree(np.array([-1, -1, 1, 0]))


class SearchBatch:
    """Inputs of ``_newton_search`` for W worlds of one dof forest, padded like mujoco_warp's."""

    def __init__(self, parent: np.ndarray, H: np.ndarray, grad: np.ndarray, pad: int = 3) -> None:
        W, nv = grad.shape
        self.nv, self.W = nv, W
        h = np.full((W, nv + pad, nv + pad), np.nan, np.float32)  # only the upper triangle is read
        for w in range(W):
            h[w][np.triu_indices(nv + pad)] = 0.0
            h[w, :nv, :nv] = np.where(np.triu(np.ones((nv, nv), bool)), H[w], np.nan)
        self.h = wp.array(h, dtype=float)
        self.grad = wp.array(np.pad(grad, ((0, 0), (0, pad))).astype(np.float32), dtype=float)
        self.tree = [wp.array(a, dtype=int) for a in dof_tree(parent)]
        self.done = wp.zeros(W, dtype=bool)
        self.quad_changed = wp.ones(W, dtype=int)
        self.state_changed = wp.ones(W, dtype=int)
        self.factor = wp.zeros((W, nv + pad, nv + pad), dtype=float)
        self.nz = wp.zeros((W, nv), dtype=int)
        self.tree_factored = wp.full(W, -1, dtype=int)
        self.search = wp.zeros((W, nv), dtype=float)
        self.search_dot = wp.zeros(W, dtype=float)
        self.decrement = wp.zeros(W, dtype=float)

    def launch(self, refactor_always: int = 1, skip_noflip: int = 0) -> None:
        wp.launch(
            cpu_fastpath._newton_search,
            dim=self.W,
            inputs=[self.nv, refactor_always, skip_noflip, *self.tree, self.done, self.grad, self.h]
            + [self.quad_changed, self.state_changed, self.factor, self.nz, self.tree_factored],
            outputs=[self.search, self.search_dot, self.decrement],
            device="cpu",
        )


def check_search(batch: SearchBatch, H: np.ndarray, grad: np.ndarray, worlds=None) -> None:
    for w in worlds if worlds is not None else range(batch.W):
        x = np.linalg.solve(H[w], grad[w])
        scale = np.abs(x).max()
        np.testing.assert_allclose(batch.search.numpy()[w], -x, atol=2e-4 * scale)
        np.testing.assert_allclose(batch.search_dot.numpy()[w], x @ x, rtol=1e-3)
        np.testing.assert_allclose(batch.decrement.numpy()[w], grad[w] @ x, rtol=1e-3, atol=1e-6 * abs(grad[w]) @ abs(x))


def test_newton_search_matches_float64_on_tree_and_coupled_matrices():
    rng = np.random.default_rng(1)
    parent = random_forest(rng, (11, 13))  # two agents
    nv, W = len(parent), 6
    H = np.stack([tree_spd(rng, parent) for _ in range(W)])
    # worlds 3..5: a constraint row spanning both trees and two branches (a contact between the
    # agents), which puts nonzeros outside the tree pattern and makes fill-in
    for w in range(3, W):
        for _ in range(w - 2):
            row = np.zeros(nv)
            for leaf in rng.choice(nv, size=2, replace=False):
                row[[leaf, *ancestors(parent, leaf)]] = rng.normal(size=1 + len(ancestors(parent, leaf)))
            H[w] += rng.uniform(0.5, 3.0) * np.outer(row, row)
    assert all(np.any(np.triu(H[w])[~tree_mask(parent)] != 0) for w in range(3, W))
    grad = rng.normal(size=(W, nv))
    batch = SearchBatch(parent, H, grad)
    batch.launch()
    assert list(batch.tree_factored.numpy()) == [1, 1, 1, 0, 0, 0]
    check_search(batch, H, grad)


def tree_mask(parent: np.ndarray) -> np.ndarray:
    nv = len(parent)
    mask = np.eye(nv, dtype=bool)
    for j in range(nv):
        for i in ancestors(parent, j):
            mask[i, j] = mask[j, i] = True
    return mask


def test_newton_search_reuses_the_factor_and_honours_skips():
    rng = np.random.default_rng(2)
    parent = random_forest(rng, (8, 10))
    nv, W = len(parent), 4
    H = np.stack([tree_spd(rng, parent) for _ in range(W)])
    H[1] += 2.0 * np.outer(np.r_[np.ones(3), np.zeros(nv - 6), np.ones(3)], np.r_[np.ones(3), np.zeros(nv - 6), np.ones(3)])
    batch = SearchBatch(parent, H, rng.normal(size=(W, nv)))
    batch.launch()
    # a new gradient and a different H: worlds whose quadratic set did not change reuse the factor
    grad2 = rng.normal(size=(W, nv))
    H2 = np.stack([tree_spd(rng, parent) for _ in range(W)])
    fresh = SearchBatch(parent, H2, grad2)
    batch.h, batch.grad = fresh.h, fresh.grad
    batch.quad_changed = wp.array([0, 0, 1, 1], dtype=int)
    batch.launch(refactor_always=0)
    check_search(batch, H, grad2, worlds=[0, 1])
    check_search(batch, H2, grad2, worlds=[2, 3])
    # unchanged constraint states (skip_noflip) and finished worlds keep their previous direction
    before = batch.search.numpy().copy()
    batch.state_changed = wp.array([0, 1, 1, 1], dtype=int)
    batch.done = wp.array([False, False, False, True], dtype=bool)
    batch.grad = SearchBatch(parent, H2, rng.normal(size=(W, nv))).grad
    batch.launch(refactor_always=0, skip_noflip=1)
    after = batch.search.numpy()
    np.testing.assert_array_equal(after[[0, 3]], before[[0, 3]])
    assert not np.allclose(after[1], before[1])


@pytest.fixture(scope="module")
def humanoid_pair():
    """A 2-world humanoid pair batch stepped a few times (compiles the stock and the fast kernels)."""
    from bench.sim import _newton_batch

    with cpu_fastpath.stock():
        model, solver, s0, s1, control, _ = _newton_batch(("humanoid", "humanoid"), 2, fastpath=False)
        for _ in range(6):
            solver.step(s0, s1, control, None, 1.0 / 120.0)
            s0, s1 = s1, s0
    return solver


def test_inertia_ldl_matches_mujoco_warps_level_by_level_factorization(humanoid_pair):
    from mujoco_warp._src import smooth

    m, d = humanoid_pair.mjw_model, humanoid_pair.mjw_data
    assert len(m.qLD_updates) > 10  # a deep tree: many levels, each one launch in the stock kernel
    with cpu_fastpath.stock():
        L0, D0 = wp.empty_like(d.qLD), wp.empty_like(d.qLDiagInv)
        smooth._factor_i_sparse(m, d, d.M, L0, D0)
    L1, D1 = wp.empty_like(d.qLD), wp.empty_like(d.qLDiagInv)
    cpu_fastpath._factor_i_sparse(m, d, d.M, L1, D1)
    np.testing.assert_allclose(L1.numpy(), L0.numpy(), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(D1.numpy(), D0.numpy(), rtol=1e-5)
    # and it is a factorization of M: rebuild M from L^T D L in float64
    M = d.M.numpy()[0].astype(np.float64)
    rowadr, rownnz, colind = m.M_rowadr.numpy(), m.M_rownnz.numpy(), m.M_colind.numpy()
    dense_M = np.zeros((m.nv, m.nv))
    dense_L = np.eye(m.nv)
    L = L1.numpy()[0]
    for i in range(m.nv):
        for a in range(rownnz[i]):
            j = colind[rowadr[i] + a]
            dense_M[i, j] = dense_M[j, i] = M[rowadr[i] + a]
            if j != i:
                dense_L[i, j] = L[rowadr[i] + a]
    rebuilt = dense_L.T @ np.diag(1.0 / D1.numpy()[0]) @ dense_L
    np.testing.assert_allclose(rebuilt, dense_M, atol=1e-5 * np.abs(dense_M).max())


@pytest.mark.parametrize("agents", [("humanoid", "humanoid"), ("go2ar", "humanoid")])
def test_fast_path_steps_a_pair_like_the_stock_solver(humanoid_pair, agents):
    from bench.sim import _newton_batch

    finals = []
    for fastpath in (False, True):
        model, solver, s0, s1, control, _ = _newton_batch(agents, 2, fastpath=fastpath)
        assert solver.mjw_model.nv > 32  # the size at which the Newton-direction kernel takes over
        target = control.joint_target_q.numpy()
        target += 0.05 * (2 * (np.arange(target.size) % 2) - 1)  # a non-trivial target: every joint moves
        control.joint_target_q.assign(target)
        for _ in range(30):
            solver.step(s0, s1, control, None, 1.0 / 120.0)
            s0, s1 = s1, s0
        finals.append(s0.joint_q.numpy().copy())
    assert cpu_fastpath.installed()
    moved = np.abs(finals[0] - model.joint_q.numpy()).max()
    assert moved > 0.01
    np.testing.assert_allclose(finals[1], finals[0], atol=1e-4)


def test_install_refuses_a_mujoco_warp_it_was_not_written_for(monkeypatch):
    from mujoco_warp._src import solver

    cpu_fastpath.uninstall()
    monkeypatch.setattr(solver, "_BLOCK_CHOLESKY_DIM", 64)
    assert not cpu_fastpath.install()
    assert not cpu_fastpath.installed()
    monkeypatch.undo()
    assert cpu_fastpath.install() and solver._cholesky_factorize_solve is cpu_fastpath._cholesky_factorize_solve
    with cpu_fastpath.stock():
        assert solver._cholesky_factorize_solve is not cpu_fastpath._cholesky_factorize_solve
    assert cpu_fastpath.installed()


def test_two_batches_stepped_in_two_threads_match_stepping_them_one_after_the_other(humanoid_pair):
    import threading

    from bench.sim import _newton_batch

    def make(sign: float):
        _, solver, s0, s1, control, _ = _newton_batch(("humanoid", "humanoid"), 2, fastpath=True)
        target = control.joint_target_q.numpy()
        target += sign * 0.05 * (2 * (np.arange(target.size) % 2) - 1)
        control.joint_target_q.assign(target)
        return [solver, s0, s1, control]

    def run(batch, steps: int = 24) -> np.ndarray:
        solver, s0, s1, control = batch
        for _ in range(steps):
            solver.step(s0, s1, control, None, 1.0 / 120.0)
            s0, s1 = s1, s0
        return s0.joint_q.numpy().copy()

    sequential = [run(make(sign)) for sign in (1.0, -1.0)]
    batches = [make(sign) for sign in (1.0, -1.0)]
    run(batches[0], 2), run(batches[1], 2)  # compiled and warm before the threads start
    batches = [make(sign) for sign in (1.0, -1.0)]
    results: list = [None, None]
    threads = [threading.Thread(target=lambda i=i: results.__setitem__(i, run(batches[i]))) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not np.allclose(sequential[0], sequential[1])
    for got, want in zip(results, sequential):
        np.testing.assert_allclose(got, want, atol=1e-5)
