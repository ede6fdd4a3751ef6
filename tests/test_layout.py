"""The project's import layout (DESIGN.md, "Who may import whom"), read from the source: no import
cycles between modules or between packages, entry points that never import each other, a library
that knows no entry point, benchmark or scene package, kernels that import nothing of the project,
and no code that guards against the project's own modules being missing."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOP = ("buddy_warp", "kernels", "scenes", "train", "bench")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    return {module_name(p): p for top in TOP for p in (ROOT / top).rglob("*.py")}


def imports_of(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """Project modules that ``path`` imports anywhere in its body (function-level imports too)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        for target in targets:
            # the deepest project module the name refers to
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def graph() -> dict[str, set[str]]:
    modules = project_modules()
    return {name: imports_of(path, name, modules) for name, path in modules.items()}


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_import_reader_sees_module_and_function_level_imports():
    edges = graph()
    assert {"buddy_warp.env", "buddy_warp.rl.imitation"} <= edges["buddy_warp.pipeline"]
    assert "scenes" in edges["train.transfer"]


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_module_imports_a_module_that_imports_it_back():
    modules = project_modules()
    # a package's __init__ importing its own submodules is how a package exposes them, not a cycle
    edges = {
        m: {t for t in targets if not (t.startswith(m + ".") and modules[m].name == "__init__.py")}
        for m, targets in graph().items()
    }
    assert find_cycle(edges) is None, " -> ".join(find_cycle(edges))


def test_no_package_imports_a_package_that_imports_it_back():
    def package(name: str) -> str:
        parts = name.split(".")
        return ".".join(parts[:2]) if parts[0] == "buddy_warp" and len(parts) > 2 else parts[0]

    edges: dict[str, set[str]] = {}
    for name, targets in graph().items():
        for t in targets:
            a, b = package(name), package(t)
            if a != b and not (b.startswith(a + ".") or a.startswith(b + ".")):
                edges.setdefault(a, set()).add(b)
    assert edges and find_cycle(edges) is None, " -> ".join(find_cycle(edges))


def test_who_may_import_whom():
    for name, targets in graph().items():
        top = name.split(".")[0]
        tops = {t.split(".")[0] for t in targets}
        if top == "train":
            assert not any(t.startswith("train") for t in targets), f"{name} imports another entry point: {targets}"
        if top == "buddy_warp":
            assert not tops & {"train", "bench", "scenes"}, f"{name} imports {tops & {'train', 'bench', 'scenes'}}"
        if top == "kernels":
            assert tops <= {"kernels"}, f"{name} imports {tops}"
        if top == "scenes":
            assert tops <= {"scenes", "buddy_warp"}, f"{name} imports {tops}"
        if top in ("tests", "bench"):
            for t in targets:
                assert not (t.startswith("bench.") and any(p.startswith("_") for p in t.split("."))), t


def test_tests_and_benchmarks_use_no_private_helper_of_bench():
    for path in list((ROOT / "tests").glob("*.py")) + list((ROOT / "bench").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("bench"):
                private = [a.name for a in node.names if a.name.startswith("_")]
                assert not private, f"{path.name} imports {private} from {node.module}"


def test_no_code_guards_against_the_projects_own_modules_being_missing():
    for name, path in project_modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Try):
                caught = [h.type for h in node.handlers if h.type is not None]
                names = {n.id for c in caught for n in ast.walk(c) if isinstance(n, ast.Name)}
                if names & {"ImportError", "ModuleNotFoundError"}:
                    body_imports = [
                        n.module if isinstance(n, ast.ImportFrom) else n.names[0].name
                        for n in ast.walk(ast.Module(body=node.body, type_ignores=[]))
                        if isinstance(n, (ast.Import, ast.ImportFrom))
                    ]
                    ours = [m for m in body_imports if m and m.split(".")[0] in TOP]
                    assert not ours, f"{name} guards the import of {ours}"
        text = path.read_text()
        assert "importlib.util.find_spec(\"train" not in text and "find_spec('train" not in text, name
