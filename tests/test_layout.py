"""The import graph: no circles, no library module importing a study, the env not importing simulate."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
#: module name -> source folder (the package-dir mapping of pyproject.toml)
ROOTS = {"piezohyd_gym": REPO / "piezohyd_gym", "piezohyd_gym.agents": REPO / "agents"}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg, root in ROOTS.items():
        for p in root.rglob("*.py"):
            rel = p.relative_to(root).with_suffix("")
            parts = [x for x in rel.parts if x != "__init__"]
            name = ".".join([pkg, *parts])
            if pkg == "piezohyd_gym" and parts[:1] == ["agents"]:
                continue
            out[name] = p
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Project modules imported anywhere in the file (module level or inside functions)."""
    tree = ast.parse(path.read_text())
    is_pkg = path.name == "__init__.py"
    base = name.split(".") if is_pkg else name.split(".")[:-1]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                mod = ".".join(base[: len(base) - node.level + 1] + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    return {m: _imports(m, p, known) - {m} for m, p in mods.items()}


def _is_package_init(m: str, g: dict[str, set[str]]) -> bool:
    return any(o.startswith(m + ".") for o in g)


def test_no_library_module_imports_a_study():
    g = _graph()
    library = [m for m in g if not m.startswith("piezohyd_gym.studies") and not m.startswith("piezohyd_gym.cli")]
    bad = {m: sorted(x for x in g[m] if x.startswith("piezohyd_gym.studies")) for m in library}
    assert not {m: v for m, v in bad.items() if v}


def test_the_env_does_not_import_simulate():
    g = _graph()
    for m in g:
        if m.startswith("piezohyd_gym.envs"):
            assert "piezohyd_gym.simulate" not in g[m], m


def test_the_physics_imports_neither_the_envs_nor_the_agents():
    """The layers: physics <- envs <- agents (function-local imports counted too)."""
    g = _graph()
    for m in g:
        if m.startswith("piezohyd_gym.physics"):
            bad = sorted(x for x in g[m] if x.startswith(("piezohyd_gym.envs", "piezohyd_gym.agents")))
            assert not bad, (m, bad)


def test_the_envs_do_not_import_the_agents():
    g = _graph()
    for m in g:
        if m.startswith("piezohyd_gym.envs"):
            bad = sorted(x for x in g[m] if x.startswith("piezohyd_gym.agents"))
            assert not bad, (m, bad)


def test_only_the_cli_imports_the_cli():
    """The command line is the outer shell: no library module (physics, envs, agents) imports it."""
    g = _graph()
    for m in g:
        if not m.startswith("piezohyd_gym.cli"):
            bad = sorted(x for x in g[m] if x.startswith("piezohyd_gym.cli"))
            assert not bad, (m, bad)


def test_no_import_circles():
    """Between modules (package __init__ re-exports left out), counting lazy imports too."""
    g = _graph()
    edges = {m: {t for t in v if not _is_package_init(t, g)} for m, v in g.items() if not _is_package_init(m, g)}
    state: dict[str, int] = {}
    cycles = []

    def visit(m, stack):
        state[m] = 1
        stack.append(m)
        for t in sorted(edges.get(m, ())):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t) :] + [t])
            elif t not in state:
                visit(t, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [])
    assert not cycles, cycles


def test_a_singular_solve_in_one_row_leaves_the_other_rows_advanced(monkeypatch):
    """The fallback lives in physics.core.advance: the batch is redone row by row, the failing row is NaN."""
    from piezohyd_gym.physics import core
    from piezohyd_gym.physics.model import get_plant

    plant = get_plant(None)
    op = plant.operating_point(np.array([0.0, 100e3, 200e3]))
    st = core.initial_state(plant, op)
    v = np.array([300.0, 300.0, 300.0])
    ref = core.advance(plant, op, st, v, 2e-5, 2, backend="numpy")
    real_step = core.step
    marker = op.rest_pa[1]

    def step(plant_, op_, x, fa, fb, h, method):
        if x.shape[0] > 1 or op_.rest_pa[0] == marker:
            raise np.linalg.LinAlgError("Singular matrix")
        return real_step(plant_, op_, x, fa, fb, h, method)

    monkeypatch.setattr(core, "step", step)
    out = core.advance(plant, op, st, v, 2e-5, 2, backend="numpy")
    assert np.isnan(out.x[1]).all()
    np.testing.assert_array_equal(out.x[[0, 2]], ref.x[[0, 2]])
    np.testing.assert_array_equal(out.force_n, ref.force_n)
    np.testing.assert_array_equal(out.hysterons, ref.hysterons)
