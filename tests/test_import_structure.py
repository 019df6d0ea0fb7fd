"""The import structure of the code: no import cycles, no cycles between distributions, layers.

Every module of ``goc_framework/``, ``hydra_plugins/`` and ``plugins/*/src/*/`` is parsed with
``ast`` (nothing is imported), and every ``import`` statement counts: at module level, inside
functions, under ``if TYPE_CHECKING:``, inside ``try``. Relative imports are resolved, and
``from pkg import name`` is an import of the submodule ``pkg.name`` when there is one, else of
``pkg`` itself. A package's ``__init__`` is a module of its own: a package that imports its
submodules is fine; only a module that imports the ``__init__`` back (``from pkg import X``
with ``X`` defined or re-exported there) closes a cycle. Importing ``a.b.c`` does not count as
importing the parents ``a`` and ``a.b``, which Python executes first.

The layer rules are about direct imports (what a module's own import statements name).
"""

from __future__ import annotations

import ast
import re
import tomllib
from collections import deque
from collections.abc import Container, Iterable
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FRAMEWORK_DIST = "goc-framework"
PLUGIN_PACKAGES = (
    "goc_solvers",
    "goc_kinematic",
    "goc_rekep",
    "goc_maniskill",
    "goc_bag",
    "goc_ros2",
)


# ------------------------------------------------------------------------------ the checker
@dataclass(frozen=True)
class Module:
    name: str
    path: Path
    is_package: bool


@dataclass(frozen=True)
class Import:
    source: str
    target: str
    path: Path
    line: int

    def where(self) -> str:
        try:
            shown = self.path.relative_to(ROOT)
        except ValueError:
            shown = self.path
        return f"{shown}:{self.line}"


def discover(source_root: Path, top: str | None = None) -> dict[str, Module]:
    """The modules under ``source_root`` (a directory on ``sys.path``), by dotted name.

    Args:
        source_root: The directory the module names are relative to.
        top: Only the package (or namespace package) of this top-level name.
    """
    found: dict[str, Module] = {}
    start = source_root / top if top else source_root
    for path in sorted(start.rglob("*.py")):
        rel = path.relative_to(source_root).with_suffix("")
        parts = rel.parts
        if "__pycache__" in parts or any(not p.isidentifier() for p in parts):
            continue
        is_package = parts[-1] == "__init__"
        if is_package:
            parts = parts[:-1]
        if parts:
            name = ".".join(parts)
            found[name] = Module(name, path, is_package)
    return found


def _longest_known(name: str, known: Container[str]) -> str | None:
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in known:
            return candidate
    return None


def _relative_base(module: Module, level: int, name: str | None) -> str:
    parts = module.name.split(".")
    if not module.is_package:
        parts = parts[:-1]
    if level > 1:
        if level - 1 > len(parts):
            raise ValueError(f"{module.path}: relative import beyond the top-level package")
        parts = parts[: len(parts) - (level - 1)]
    return ".".join([*parts, name] if name else parts)


def imports_of(module: Module, known: dict[str, Module]) -> list[Import]:
    """Every import of another known module that ``module``'s source makes, in source order."""
    tree = ast.parse(module.path.read_text(encoding="utf-8"), filename=str(module.path))
    found: list[Import] = []

    def add(target: str | None, node: ast.stmt) -> None:
        if target is not None and target != module.name:
            found.append(Import(module.name, target, module.path, node.lineno))

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(_longest_known(alias.name, known), node)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = _relative_base(module, node.level, node.module)
            else:
                base = node.module or ""
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                is_submodule = alias.name != "*" and sub in known
                add(sub if is_submodule else _longest_known(base, known), node)
    return sorted(set(found), key=lambda i: (i.line, i.target))


def import_graph(imports: Iterable[Import]) -> dict[str, dict[str, Import]]:
    """Module -> imported module -> the first import statement of it."""
    graph: dict[str, dict[str, Import]] = {}
    for imp in imports:
        graph.setdefault(imp.source, {}).setdefault(imp.target, imp)
    return graph


def strongly_connected(graph: dict[str, Iterable[str]]) -> list[set[str]]:
    """Tarjan's strongly connected components (iterative) of a directed graph."""
    nodes = sorted(set(graph) | {v for vs in graph.values() for v in vs})
    succ = {u: sorted(graph.get(u, ())) for u in nodes}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[set[str]] = []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(succ[root]))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            u, it = work[-1]
            advanced = False
            for v in it:
                if v not in index:
                    index[v] = low[v] = counter
                    counter += 1
                    stack.append(v)
                    on_stack.add(v)
                    work.append((v, iter(succ[v])))
                    advanced = True
                    break
                if v in on_stack:
                    low[u] = min(low[u], index[v])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[u])
            if low[u] == index[u]:
                comp = set()
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.add(w)
                    if w == u:
                        break
                components.append(comp)
    return components


def find_cycles(graph: dict[str, Iterable[str]]) -> list[list[str]]:
    """Cycles of a directed graph, shortest first: for every edge that lies on a cycle, the
    shortest cycle through it (so every edge to cut shows up), each once.

    A cycle ``[a, b, c]`` stands for ``a -> b -> c -> a``; it starts at its smallest name.
    Self-loops are left out.
    """
    succ = {u: sorted(set(vs) - {u}) for u, vs in graph.items()}
    cycles: set[tuple[str, ...]] = set()
    for comp in strongly_connected(succ):
        if len(comp) < 2:
            continue
        for u in sorted(comp):
            for v in succ.get(u, ()):
                if v not in comp:
                    continue
                # shortest path v -> u inside the component
                prev: dict[str, str | None] = {v: None}
                queue = deque([v])
                while queue and u not in prev:
                    w = queue.popleft()
                    for x in succ.get(w, ()):
                        if x in comp and x not in prev:
                            prev[x] = w
                            queue.append(x)
                path = [u]
                while path[-1] != v:
                    path.append(prev[path[-1]])
                cycle = [u, *reversed(path[1:])]  # u -> v -> ... -> (back to) u
                k = cycle.index(min(cycle))
                cycles.add(tuple(cycle[k:] + cycle[:k]))
    return [list(c) for c in sorted(cycles, key=lambda c: (len(c), c))]


def describe_cycle(cycle: list[str], graph: dict[str, dict[str, Import]]) -> str:
    edges = zip(cycle, [*cycle[1:], cycle[0]], strict=True)
    lines = [" -> ".join([*cycle, cycle[0]])]
    lines += [f"    {graph[a][b].where()}: {a} imports {b}" for a, b in edges]
    return "\n".join(lines)


def cycle_report(graph: dict[str, dict[str, Import]]) -> list[str]:
    return [describe_cycle(c, graph) for c in find_cycles(graph)]


def within(name: str, prefixes: Iterable[str]) -> bool:
    """Whether module ``name`` is one of ``prefixes`` or inside one of them."""
    return any(name == p or name.startswith(p + ".") for p in prefixes)


# ------------------------------------------------------------------------- this repository
def _normalise(dist: str) -> str:
    return re.sub(r"[-_.]+", "-", dist).lower()


def _requirement_name(req: str) -> str:
    m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", req)
    assert m, f"cannot read the requirement {req!r}"
    return _normalise(m.group(1))


@dataclass
class Repo:
    modules: dict[str, Module]
    imports: list[Import]
    dist_of_top: dict[str, str]  # top-level package -> distribution
    declared: dict[str, set[str]]  # distribution -> the distributions it declares
    pyproject_of: dict[str, Path]

    def dist(self, module: str) -> str:
        return self.dist_of_top[module.split(".")[0]]


def scan(root: Path = ROOT) -> Repo:
    modules: dict[str, Module] = {}
    dist_of_top: dict[str, str] = {}
    declared: dict[str, set[str]] = {}
    pyproject_of: dict[str, Path] = {}

    def add_dist(pyproject: Path, source_root: Path, tops: Iterable[str]) -> None:
        project = tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]
        dist = _normalise(project["name"])
        reqs = list(project.get("dependencies", []))
        for extra in project.get("optional-dependencies", {}).values():
            reqs += extra
        declared[dist] = {_requirement_name(r) for r in reqs}
        pyproject_of[dist] = pyproject
        for top in tops:
            dist_of_top[top] = dist
            modules.update(discover(source_root, top))

    add_dist(root / "pyproject.toml", root, ["goc_framework", "hydra_plugins"])
    for pyproject in sorted(root.glob("plugins/*/pyproject.toml")):
        src = pyproject.parent / "src"
        tops = sorted(p.name for p in src.iterdir() if (p / "__init__.py").is_file())
        tops += sorted(p.stem for p in src.glob("*.py"))
        add_dist(pyproject, src, tops)
    imports = [imp for m in modules.values() for imp in imports_of(m, modules)]
    return Repo(modules, imports, dist_of_top, declared, pyproject_of)


@pytest.fixture(scope="module")
def repo() -> Repo:
    found = scan()
    missing = [p for p in (*PLUGIN_PACKAGES, "goc_framework") if p not in found.modules]
    assert not missing, f"packages not found (moved?), update the check: {missing}"
    return found


def fail_with(title: str, violations: list[str]) -> None:
    if violations:
        pytest.fail(f"{title} ({len(violations)}):\n" + "\n".join(violations), pytrace=False)


# ------------------------------------------------------------------------------------ rules
def test_no_import_cycles_between_modules(repo: Repo) -> None:
    fail_with("import cycles, shortest first", cycle_report(import_graph(repo.imports)))


def test_goc_framework_imports_no_plugin(repo: Repo) -> None:
    fail_with(
        "goc-framework imports plugin packages",
        [
            f"{imp.where()}: {imp.source} imports {imp.target} ({repo.dist(imp.target)})"
            for imp in repo.imports
            if repo.dist(imp.source) == FRAMEWORK_DIST and within(imp.target, PLUGIN_PACKAGES)
        ],
    )


def test_plugins_import_only_the_distributions_they_declare(repo: Repo) -> None:
    violations = []
    for imp in repo.imports:
        src, dst = repo.dist(imp.source), repo.dist(imp.target)
        allowed = {src, FRAMEWORK_DIST, *repo.declared[src]}
        if src != FRAMEWORK_DIST and dst not in allowed:
            pyproject = repo.pyproject_of[src].relative_to(ROOT)
            violations.append(
                f"{imp.where()}: {imp.source} imports {imp.target}, "
                f"but {dst} is not a dependency in {pyproject}"
            )
    fail_with("undeclared imports between plugin distributions", violations)


def external_imports(path: Path, top: str) -> list[int]:
    """Lines of ``path`` that import the third-party package ``top`` (or a module of it)."""
    lines = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names = [node.module]
        else:
            continue
        if any(within(n, (top,)) for n in names):
            lines.append(node.lineno)
    return lines


def test_only_the_ros2_plugin_imports_cyclonedds() -> None:
    # the DDS library is a dependency of goc-ros2 alone: the core and the other plugins
    # (a replay, a simulation) work without it
    code = [*ROOT.glob("goc_framework/**/*.py"), *ROOT.glob("plugins/*/src/**/*.py")]
    found = {p: external_imports(p, "cyclonedds") for p in code}
    ros2 = ROOT / "plugins" / "goc_ros2" / "src"
    offenders = [
        f"{p.relative_to(ROOT)}:{line}"
        for p, lines in found.items()
        for line in lines
        if ros2 not in p.parents
    ]
    fail_with("cyclonedds imported outside goc_ros2", offenders)
    assert any(found[p] for p in found if ros2 in p.parents), "goc_ros2 uses cyclonedds"


def test_no_cycle_between_distributions(repo: Repo) -> None:
    internal = set(repo.declared)
    graph: dict[str, dict[str, str]] = {d: {} for d in internal}
    for d, deps in repo.declared.items():
        for dep in deps & internal:
            graph[d].setdefault(dep, f"declared in {repo.pyproject_of[d].relative_to(ROOT)}")
    for imp in repo.imports:
        src, dst = repo.dist(imp.source), repo.dist(imp.target)
        if src != dst:
            graph[src].setdefault(dst, f"{imp.where()}: {imp.source} imports {imp.target}")
    violations = []
    for cycle in find_cycles(graph):
        edges = zip(cycle, [*cycle[1:], cycle[0]], strict=True)
        violations.append(
            "\n".join([" -> ".join([*cycle, cycle[0]])] + [f"    {graph[a][b]}" for a, b in edges])
        )
    fail_with("cycles between distributions", violations)


def _forbidden(repo: Repo, sources: Iterable[str], targets: Iterable[str]) -> list[str]:
    sources, targets = tuple(sources), tuple(targets)
    return [
        f"{imp.where()}: {imp.source} imports {imp.target}"
        for imp in repo.imports
        if within(imp.source, sources) and within(imp.target, targets)
    ]


def test_experiments_and_perception_do_not_import_the_mpc(repo: Repo) -> None:
    fail_with(
        "goc_framework.experiments / goc_framework.perception import goc_framework.mpc",
        _forbidden(
            repo,
            ["goc_framework.experiments", "goc_framework.perception"],
            ["goc_framework.mpc"],
        ),
    )


REKEP_MAY_IMPORT = (
    "goc_framework.interfaces",
    "goc_framework.planning",
    "goc_framework.model",
    "goc_framework.errors",
    "goc_framework.registry",
)


def test_rekep_baseline_imports_only_the_shared_layers_of_the_framework(repo: Repo) -> None:
    fail_with(
        f"goc_rekep imports goc_framework modules other than {', '.join(REKEP_MAY_IMPORT)}",
        [
            f"{imp.where()}: {imp.source} imports {imp.target}"
            for imp in repo.imports
            if within(imp.source, ["goc_rekep"])
            and within(imp.target, ["goc_framework"])
            and not within(imp.target, REKEP_MAY_IMPORT)
        ],
    )


def test_interfaces_model_and_planning_do_not_import_mpc_experiments_or_cli(repo: Repo) -> None:
    fail_with(
        "goc_framework.interfaces / .model / .planning import .mpc / .experiments / .cli",
        _forbidden(
            repo,
            ["goc_framework.interfaces", "goc_framework.model", "goc_framework.planning"],
            ["goc_framework.mpc", "goc_framework.experiments", "goc_framework.cli"],
        ),
    )


# ------------------------------------------------------------------- the checker, checked
def write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def synthetic(tmp_path: Path, files: dict[str, str]) -> dict[str, dict[str, Import]]:
    write(tmp_path, files)
    modules = discover(tmp_path, "pkg")
    return import_graph(imp for m in modules.values() for imp in imports_of(m, modules))


def test_checker_reports_known_cycles_shortest_first(tmp_path: Path) -> None:
    graph = synthetic(
        tmp_path,
        {
            # the package imports its submodules: no cycle by itself
            "pkg/__init__.py": "from pkg.a import f\nfrom . import free\n",
            "pkg/free.py": "import os\n",
            # a -> b (in a function) -> a (relative, under TYPE_CHECKING)
            "pkg/a.py": "def f():\n    from pkg import b\n",
            "pkg/b.py": (
                "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import f\n"
            ),
            # a three-cycle through a subpackage, with a two-level relative import
            "pkg/sub/__init__.py": "",
            "pkg/sub/x.py": "import pkg.sub.y\n",
            "pkg/sub/y.py": "from ..z import g\n",
            "pkg/z.py": "from pkg.sub import x\ng = 1\n",
        },
    )
    assert find_cycles(graph) == [
        ["pkg.a", "pkg.b"],
        ["pkg.sub.x", "pkg.sub.y", "pkg.z"],
    ]
    report = cycle_report(graph)
    assert report[0].splitlines()[0] == "pkg.a -> pkg.b -> pkg.a"
    assert "pkg/a.py:2: pkg.a imports pkg.b" in report[0]
    assert "pkg/b.py:3: pkg.b imports pkg.a" in report[0]
    assert report[1].splitlines()[0] == "pkg.sub.x -> pkg.sub.y -> pkg.z -> pkg.sub.x"


def test_checker_reports_a_submodule_that_imports_its_package_init_back(tmp_path: Path) -> None:
    graph = synthetic(
        tmp_path,
        {
            "pkg/__init__.py": "from .core import run\nVERSION = 1\n",
            "pkg/core.py": "from pkg import VERSION\n\ndef run(): ...\n",
            "pkg/leaf.py": "from pkg import core\n",
        },
    )
    assert set(graph["pkg.leaf"]) == {"pkg.core"}  # the submodule, not the __init__
    assert find_cycles(graph) == [["pkg", "pkg.core"]]


def test_checker_gives_every_cyclic_edge_a_cycle(tmp_path: Path) -> None:
    # a <-> b and b <-> c: two cycles, although a -> b -> c -> b ... is no simple cycle
    graph = {"a": {"b"}, "b": {"a", "c"}, "c": {"b"}, "d": {"a"}}
    assert find_cycles(graph) == [["a", "b"], ["b", "c"]]
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_checker_rules_catch_violations() -> None:
    here = Path(__file__)
    fake = Repo(
        modules={},
        imports=[
            Import("goc_framework.perception.rgbd", "goc_framework.mpc.cycle", here, 1),
            Import("goc_framework.perception.rgbd", "goc_framework.model.graph", here, 2),
        ],
        dist_of_top={"goc_framework": FRAMEWORK_DIST},
        declared={FRAMEWORK_DIST: set()},
        pyproject_of={FRAMEWORK_DIST: ROOT / "pyproject.toml"},
    )
    with pytest.raises(pytest.fail.Exception, match=r"rgbd imports goc_framework\.mpc\.cycle"):
        test_experiments_and_perception_do_not_import_the_mpc(fake)
    assert within("goc_framework.mpc", ["goc_framework.mpc"])
    assert not within("goc_framework.mpcx", ["goc_framework.mpc"])
