"""Sparse factorizations for SolverMuJoCo (mujoco_warp) on the CPU.

mujoco_warp is shaped for the GPU. On a CPU two of its steps cost far more than the work they do:

- The Newton solver factorizes the world's Hessian ``H = M + J^T D J`` (nv x nv; 138 x 138 for two
  humanoids) with a dense blocked tile Cholesky, up to three times a sim step. Outside the
  kinematic tree's pattern H is almost all zeros: two agents are independent trees unless they
  touch. The dense factorization was 36% of a humanoid-pair step, and its tile storage is shared
  between threads, so two threads stepping two batches crashed.
- The sparse L^T D L factorization of the inertia matrix runs as one launch per tree level (26
  levels for the humanoid pair, twice a step), each a tiny amount of work.

``install()`` swaps in two single-launch kernels (one CPU thread per world) that do the same
arithmetic sparsely:

- ``_newton_search``: the Newton search direction ``-H^-1 grad``, its squared norm and
  ``grad . H^-1 grad``, with the same skip/reuse rules as the stock kernel. Each world's H is
  factorized as ``L^T D L`` in reverse dof order (leaves first), which makes no fill-in on a tree.
  If the upper triangle of H has a nonzero outside the tree pattern (a contact between the two
  agents, or any constraint coupling two branches), that world takes a general path that skips
  exact zeros instead; both are exact factorizations of H, not approximations.
- ``_inertia_ldl``: the stock level-by-level update list, run in order in one launch.

Dof order is depth first in MuJoCo, so the descendants of dof i are the contiguous range
``i + 1 .. subtree_end[i] - 1``; the pattern check reads the rest of each upper-triangle row.
The swap is process-wide but inert elsewhere: CUDA devices, models of at most 32 dofs (which
mujoco_warp solves with a single-tile Cholesky and no factor storage), the deterministic mode and
models whose dofs are not in depth-first order go to the stock functions. ``install()`` refuses,
leaving mujoco_warp as it is, if the functions it replaces are not the ones it was written against.
"""

from __future__ import annotations

import contextlib
import inspect
import weakref

import numpy as np
import warp as wp

#: mujoco_warp solves H with a single tile (no cached factor) up to this many dofs.
_BLOCK_CHOLESKY_DIM = 32


@wp.func
def _tree_factor(
    w: int,
    nv: int,
    anc_adr: wp.array[int],
    anc_num: wp.array[int],
    anc: wp.array[int],
    h: wp.array3d[float],
    factor: wp.array3d[float],
):
    """factor (lower, tree pattern only) = L^T D L of H: D on the diagonal, L below it."""
    for k in range(nv):
        factor[w, k, k] = h[w, k, k]
        a0 = anc_adr[k]
        for a in range(anc_num[k]):
            i = anc[a0 + a]
            factor[w, k, i] = h[w, i, k]
    for kk in range(nv):
        k = nv - 1 - kk
        inv_d = 1.0 / factor[w, k, k]
        a0 = anc_adr[k]
        n = anc_num[k]
        # ancestors of k are listed nearest first, so those after i are the ancestors of i
        for a in range(n):
            i = anc[a0 + a]
            l_ki = factor[w, k, i] * inv_d
            factor[w, i, i] = factor[w, i, i] - l_ki * factor[w, k, i]
            for b in range(a + 1, n):
                j = anc[a0 + b]
                factor[w, i, j] = factor[w, i, j] - l_ki * factor[w, k, j]
        for a in range(n):
            i = anc[a0 + a]
            factor[w, k, i] = factor[w, k, i] * inv_d


@wp.func
def _general_factor(w: int, nv: int, h: wp.array3d[float], factor: wp.array3d[float], nz: wp.array2d[int]):
    """factor (full lower triangle) = L^T D L of H, skipping exact zeros (fill-in included)."""
    for j in range(nv):
        for i in range(j, nv):
            factor[w, i, j] = h[w, j, i]
    for kk in range(nv):
        k = nv - 1 - kk
        inv_d = 1.0 / factor[w, k, k]
        count = int(0)
        for i in range(k):
            if factor[w, k, i] != 0.0:
                nz[w, count] = i
                count += 1
        for a in range(count):
            i = nz[w, a]
            l_ki = factor[w, k, i] * inv_d
            for b in range(a + 1):
                j = nz[w, b]
                factor[w, i, j] = factor[w, i, j] - l_ki * factor[w, k, j]
        for a in range(count):
            i = nz[w, a]
            factor[w, k, i] = factor[w, k, i] * inv_d


@wp.kernel(enable_backward=False)
def _newton_search(
    nv: int,
    refactor_always: int,
    skip_noflip: int,
    anc_adr: wp.array[int],
    anc_num: wp.array[int],
    anc: wp.array[int],
    subtree_end: wp.array[int],
    done: wp.array[bool],
    grad: wp.array2d[float],
    h: wp.array3d[float],
    quad_changed: wp.array[int],
    state_changed: wp.array[int],
    factor: wp.array3d[float],
    nz: wp.array2d[int],
    tree_factored: wp.array[int],
    search: wp.array2d[float],
    search_dot: wp.array[float],
    newton_decrement: wp.array[float],
):
    w = wp.tid()
    if done[w]:
        return
    if skip_noflip != 0:
        if state_changed[w] == 0:
            return  # unchanged constraint states: the previous direction stands
    refactor = True
    if refactor_always == 0:
        refactor = quad_changed[w] > 0
    if refactor:
        on_tree = int(1)
        for i in range(nv):
            for j in range(subtree_end[i], nv):
                if h[w, i, j] != 0.0:
                    on_tree = 0
        if on_tree != 0:
            _tree_factor(w, nv, anc_adr, anc_num, anc, h, factor)
        else:
            _general_factor(w, nv, h, factor, nz)
        tree_factored[w] = on_tree
    tree = tree_factored[w] != 0
    # x = H^-1 grad = L^-1 D^-1 L^-T grad
    for i in range(nv):
        search[w, i] = grad[w, i]
    for ii in range(nv):
        i = nv - 1 - ii
        x_i = search[w, i]
        if tree:
            a0 = anc_adr[i]
            for a in range(anc_num[i]):
                j = anc[a0 + a]
                search[w, j] = search[w, j] - factor[w, i, j] * x_i
        elif x_i != 0.0:
            for j in range(i):
                search[w, j] = search[w, j] - factor[w, i, j] * x_i
    for i in range(nv):
        search[w, i] = search[w, i] / factor[w, i, i]
    for i in range(nv):
        s = search[w, i]
        if tree:
            a0 = anc_adr[i]
            for a in range(anc_num[i]):
                j = anc[a0 + a]
                s -= factor[w, i, j] * search[w, j]
        else:
            for j in range(i):
                s -= factor[w, i, j] * search[w, j]
        search[w, i] = s
    dot = float(0.0)
    decrement = float(0.0)
    for i in range(nv):
        x = search[w, i]
        dot += x * x
        decrement += grad[w, i] * x
        search[w, i] = -x
    search_dot[w] = dot
    newton_decrement[w] = decrement


@wp.kernel(enable_backward=False)
def _inertia_ldl(
    n_updates: int,
    nv: int,
    updates: wp.array[wp.vec3i],
    M_rownnz: wp.array[int],
    M_rowadr: wp.array[int],
    M: wp.array2d[float],
    L: wp.array2d[float],
    D_inv: wp.array2d[float],
):
    """mujoco_warp's sparse L^T D L of M (rows: ancestors ascending, then the diagonal), its
    per-level update list run in order."""
    w = wp.tid()
    for e in range(L.shape[1]):
        L[w, e] = M[w, e]
    for u in range(n_updates):
        update = updates[u]
        i = update[0]
        k = update[1]
        adr_ki = update[2]
        adr_i = M_rowadr[i]
        adr_k = M_rowadr[k]
        tmp = L[w, adr_ki] / L[w, adr_k + M_rownnz[k] - 1]
        for j in range(M_rownnz[i]):
            L[w, adr_i + j] = L[w, adr_i + j] - L[w, adr_k + j] * tmp
        L[w, adr_ki] = tmp
    for i in range(nv):
        D_inv[w, i] = 1.0 / L[w, M_rowadr[i] + M_rownnz[i] - 1]


def dof_tree(parent: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(anc_adr, anc_num, anc, subtree_end) of a dof forest given by each dof's parent (-1: root).

    ``anc[anc_adr[k] : anc_adr[k] + anc_num[k]]`` are the ancestors of k, nearest first;
    ``subtree_end[i]`` is one past the last descendant of i. Raises ValueError unless parents
    come before children and every subtree is a contiguous range (depth-first order)."""
    parent = np.asarray(parent, dtype=np.int64)
    nv = len(parent)
    if np.any(parent >= np.arange(nv)) or np.any(parent < -1):
        raise ValueError("dof parents must precede their children")
    anc: list[int] = []
    adr = np.zeros(nv, np.int32)
    num = np.zeros(nv, np.int32)
    end = np.arange(1, nv + 1)
    for k in range(nv):
        adr[k] = len(anc)
        p = parent[k]
        while p >= 0:
            anc.append(int(p))
            p = parent[p]
        num[k] = len(anc) - adr[k]
    for k in range(nv - 1, -1, -1):
        if parent[k] >= 0:
            end[parent[k]] = max(end[parent[k]], end[k])
    for i in range(nv):  # the range must hold descendants only
        for j in range(i + 1, end[i]):
            if i not in anc[adr[j] : adr[j] + num[j]]:
                raise ValueError(f"dof {j} lies inside the subtree range of dof {i} but is not its descendant")
    return adr, num, np.asarray(anc, np.int32), end.astype(np.int32)


class _Cache:
    """Per-model constants and per-batch scratch, kept across steps (mujoco_warp rebuilds its solver
    context every step), each entry freed with the mujoco_warp Model or Data it belongs to."""

    def __init__(self) -> None:
        self._entries: dict = {}

    def _get(self, kind: str, owner, build):
        key = (kind, id(owner))
        if key not in self._entries:
            self._entries[key] = build()
            weakref.finalize(owner, self._entries.pop, key, None)
        return self._entries[key]

    def tree(self, m):
        """The model's (anc_adr, anc_num, anc, subtree_end) as Warp arrays, or None where its dofs
        are not in depth-first order."""

        def build():
            try:
                arrays = dof_tree(m.dof_parentid.numpy())
            except ValueError:
                return None
            return tuple(wp.array(a, dtype=int, device=m.dof_parentid.device) for a in arrays)

        return self._get("tree", m, build)

    def batch(self, d, nv: int, device):
        """Scratch of one mujoco_warp Data, so that batches stepped in parallel threads never share it."""
        return self._get(
            "batch",
            d,
            lambda: (
                wp.empty((d.nworld, nv), dtype=int, device=device),
                wp.zeros(d.nworld, dtype=int, device=device),
                wp.zeros(d.nworld, dtype=int, device=device),
            ),
        )

    def update_list(self, m):
        """The model's inertia-factorization updates, all levels in the stock order (deepest first)."""

        def build():
            levels = [u.numpy() for u in m.qLD_updates]
            flat = np.concatenate(levels[::-1]) if levels else np.zeros((0, 3), np.int32)
            return wp.array(flat, dtype=wp.vec3i, device=m.M_rowadr.device)

        return self._get("updates", m, build)


_cache = _Cache()
_stock: dict = {}


def _deterministic(m) -> bool:
    from mujoco_warp._src import types

    return bool(m.opt.deterministic & types.DeterminismType.ATOMICS)


def _cholesky_factorize_solve(m, d, ctx, skip_unchanged: bool = False, skip_noflip: bool = False):
    stock = not ctx.h.device.is_cpu or m.nv <= _BLOCK_CHOLESKY_DIM or ctx.hfactor.shape[1] < m.nv or _deterministic(m)
    tree = None if stock else _cache.tree(m)
    if tree is None:
        return _stock["solver._cholesky_factorize_solve"](m, d, ctx, skip_unchanged, skip_noflip)
    nz, tree_factored, unused = _cache.batch(d, m.nv, ctx.h.device)
    adr, num, anc, end = tree
    noflip = skip_unchanged and skip_noflip
    wp.launch(
        _newton_search,
        dim=d.nworld,
        inputs=[
            m.nv,
            0 if skip_unchanged else 1,
            1 if noflip else 0,
            adr,
            num,
            anc,
            end,
            ctx.done,
            ctx.grad,
            ctx.h,
            ctx.quad_changed_count if skip_unchanged else unused,
            ctx.state_changed_count if noflip else unused,
            ctx.hfactor,
            nz,
            tree_factored,
        ],
        outputs=[ctx.search, ctx.search_dot, ctx.newton_decrement],
        device=ctx.h.device,
    )


def _factor_i_sparse(m, d, M, L, D):
    if not M.device.is_cpu or _deterministic(m):
        return _stock["smooth._factor_i_sparse"](m, d, M, L, D)
    updates = _cache.update_list(m)
    wp.launch(
        _inertia_ldl,
        dim=d.nworld,
        inputs=[updates.shape[0], m.nv, updates, m.M_rownnz, m.M_rowadr, M],
        outputs=[L, D],
        device=M.device,
    )


#: (module, function, its parameters) that ``install`` replaces.
_TARGETS = (
    ("solver", "_cholesky_factorize_solve", ["m", "d", "ctx", "skip_unchanged", "skip_noflip"]),
    ("smooth", "_factor_i_sparse", ["m", "d", "M", "L", "D"]),
)
_REPLACEMENTS = {"_cholesky_factorize_solve": _cholesky_factorize_solve, "_factor_i_sparse": _factor_i_sparse}


def _modules():
    from mujoco_warp._src import smooth, solver

    return {"solver": solver, "smooth": smooth}


def installed() -> bool:
    return bool(_stock)


def install() -> bool:
    """Swap the two kernels in (idempotent). Returns False, changing nothing, where mujoco_warp's
    functions are not the ones this module replaces (another mujoco_warp release)."""
    if _stock:
        return True
    modules = _modules()
    for module, name, params in _TARGETS:
        fn = getattr(modules[module], name, None)
        if fn is None or list(inspect.signature(fn).parameters) != params:
            return False
    solver = modules["solver"]
    if getattr(solver, "_BLOCK_CHOLESKY_DIM", None) != _BLOCK_CHOLESKY_DIM:
        return False
    for module, name, _ in _TARGETS:
        _stock[f"{module}.{name}"] = getattr(modules[module], name)
        setattr(modules[module], name, _REPLACEMENTS[name])
    return True


def uninstall() -> None:
    """Put mujoco_warp's own functions back."""
    modules = _modules()
    for key, fn in list(_stock.items()):
        module, name = key.split(".")
        setattr(modules[module], name, fn)
    _stock.clear()


def use(enabled: bool) -> bool:
    """Install (``enabled``) or uninstall; returns whether the fast path is now in place."""
    if enabled:
        return install()
    uninstall()
    return False


@contextlib.contextmanager
def stock():
    """Run the block with mujoco_warp's own kernels (for comparisons)."""
    was = installed()
    uninstall()
    try:
        yield
    finally:
        if was:
            install()
