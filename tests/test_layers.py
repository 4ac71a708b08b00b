"""The layers' imports point one way only, and no module imports itself back.

protocol <- emulator.truth <- emulator.models, kernels <- emulator.devices, coop <- emulator.fix
<- emulator.plan <- emulator.node <- emulator.runtime <- modes <- view <- processes
<- emulator.study <- emulator.cli. ground sits beside the node layer: it may
import protocol and emulator.truth.geodesy (the one ENU source) and nothing
else of the emulator; of the emulator only the run's packages (runtime, modes,
view, processes) and cli import ground. Every import counts, inside functions too.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("protocol", "emulator", "ground")

#: rank of each layer; a module may import from a lower rank, or within its own layer
LAYERS: dict[str, int] = {
    "protocol": 0,
    "emulator.truth": 1,
    "emulator.scenarios": 1,  # data: the scenario files shipped with the package
    "emulator.models": 2,  # the sensors' error models and the Kalman update, shared by all
    "emulator.kernels": 2,  # the fix's arithmetic kernels (pure functions of arrays)
    "emulator.devices": 3,
    "emulator.coop": 3,  # the cooperative estimators
    "emulator.fix": 4,  # the leader's estimators and the one registry of both kinds
    "emulator.plan": 5,  # the scenario loader: composes the devices' and the fix's configs
    "emulator.node": 6,
    "ground": 6,
    "emulator.runtime": 7,  # the run (options, layout, directory) and its shells
    "emulator.modes": 8,  # simulate, replay, verify
    "emulator.view": 9,  # the live and the finished run's view
    "emulator.processes": 10,  # the processes of a run over UDP
    "emulator.study": 11,
    "emulator.cli": 12,
    "emulator": 13,  # the package's facade, emulator/__init__.py
}
#: the one exception to "ground imports only protocol"
GROUND_MAY_IMPORT = ("emulator.truth.geodesy",)
IMPORTS_GROUND = (
    "emulator.runtime",
    "emulator.modes",
    "emulator.view",
    "emulator.processes",
    "emulator.cli",
)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer(module: str) -> str:
    best = max(
        (name for name in LAYERS if module == name or module.startswith(name + ".")), key=len
    )
    return best


def imports_of(path: Path) -> set[str]:
    """Every project module ``path`` imports (absolute imports; the project uses no others)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        out |= {n for n in names if n.split(".")[0] in PACKAGES}
    return out


@functools.cache
def project_graph() -> dict[str, set[str]]:
    files = [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    modules = {module_name(p): p for p in files}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        # "from a.b import c" names a.b.c when c is a module, else a.b
        graph[name] = {m for m in imports_of(path) if m in modules} - {name}
    return graph


def violations(graph: dict[str, set[str]]) -> list[str]:
    bad = []
    for src, targets in graph.items():
        ls = layer(src)
        for dst in targets:
            ld = layer(dst)
            if dst.startswith("ground") and not src.startswith("ground"):
                if not src.startswith(IMPORTS_GROUND):
                    bad.append(f"{src} -> {dst}: only the run's packages and cli import ground")
                continue
            if src.startswith("ground") and not dst.startswith(("ground", "protocol")):
                if dst not in GROUND_MAY_IMPORT:
                    bad.append(f"{src} -> {dst}: ground imports protocol (and geodesy) only")
                continue
            if ls != ld and LAYERS[ld] >= LAYERS[ls]:
                bad.append(f"{src} -> {dst}: {ls} (rank {LAYERS[ls]}) imports {ld} upwards")
    return sorted(bad)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Import cycles between modules (Tarjan's strongly connected components)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_every_module_has_a_layer() -> None:
    graph = project_graph()
    assert len(graph) > 40
    for name in graph:
        assert layer(name) in LAYERS, name


def test_imports_point_down_only() -> None:
    assert violations(project_graph()) == []


def test_no_import_cycles() -> None:
    assert cycles(project_graph()) == []


def test_the_checks_catch_what_they_forbid() -> None:
    graph = {
        "protocol.codec": {"emulator.node.base"},  # upwards
        "emulator.coop.ci": {"emulator.devices.clock"},  # sideways between two of rank 3
        "emulator.plan.scenario": {"ground.core.monitor"},  # the emulator into ground
        "ground.core.monitor": {"emulator.fix.snapshot.solve"},  # ground into the emulator
        "emulator.node.a": {"emulator.node.b"},
        "emulator.node.b": {"emulator.node.a"},  # a cycle inside one layer
    }
    assert len(violations(graph)) == 4
    assert cycles(graph) == [["emulator.node.a", "emulator.node.b"]]


@pytest.mark.parametrize(
    "path",
    ["runtime/shells/shell", "runtime/shells/memnet", "runtime/shells/sync",
     "runtime/shells/lockstep", "runtime/run/options", "runtime/run/layout",
     "processes/launcher", "modes/simulate", "modes/replay", "view/viewer"],
)  # fmt: skip
def test_runtime_modules_are_where_the_code_map_says(path: str) -> None:
    """The run's code by concern (docs/ARCHITECTURE.md's map)."""
    assert (ROOT / "emulator" / f"{path}.py").exists()


#: the packages whose every module has a test module of its own name
TESTED_ONE_BY_ONE = (
    "emulator/node",
    "emulator/fix",
    "emulator/fix/snapshot",
    "emulator/fix/filter",
    "emulator/coop",
    "emulator/models",
    "protocol",
)


@pytest.mark.parametrize("package", TESTED_ONE_BY_ONE)
def test_each_module_has_its_test_module(package: str) -> None:
    """tests/test_<module>.py, or tests/test_<package>_<module>.py where two packages
    share a module name (config)."""
    tests = ROOT / "tests"
    missing = []
    for path in sorted((ROOT / package).glob("*.py")):
        name, pkg = path.stem, Path(package).name
        if name == "__init__":
            continue
        own = tests / f"test_{pkg}_{name}.py"
        plain = tests / f"test_{name}.py"
        shared = sum(1 for p in TESTED_ONE_BY_ONE if (ROOT / p / path.name).exists()) > 1
        if not (own.exists() if shared else (plain.exists() or own.exists())):
            missing.append(f"{package}/{path.name}")
    assert not missing, missing


def test_a_process_of_a_run_starts_without_scipy_or_matplotlib() -> None:
    """Six processes start for a run: what a UAV or the ground imports to fly costs each
    of them. scipy (a quarter second) loads only for a jammed channel, matplotlib only
    for the ground's figures at the end."""
    import subprocess
    import sys

    code = (
        "import sys, emulator.cli, emulator.processes.launcher, ground.service; "
        "print(sorted(m for m in ('scipy', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == "[]"
