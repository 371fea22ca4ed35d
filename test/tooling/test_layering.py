"""The layering rule (docs/architecture.md), checked on the source by an AST walk.

Over every module of contact_planner and hexapod_driver:
- no upward import: a module imports only its own layer and the layers LAYERS lists below it;
- no cycle among modules (top-level, function-body and TYPE_CHECKING imports all count);
- a function-body import of the project's own modules only where DEFERRED allows it, each marked
  `# deferred: <the heavy third-party import it defers>` on its line;
- no private name (`_x`) of one module imported or read by another, nor of another object than self / cls;
- ROS (rclpy, the message packages, the project's interfaces) imported only by ROS_MODULES.
Over every file under test/: no private name of the code used (private_uses_in_test says how it is found and
what it cannot see).
The checker also runs on planted bad trees (one per rule) and must report each.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("contact_planner", "hexapod_driver")

# layer -> the layers it may import (besides itself). hexapod_driver is one layer, `driver`, below all of
# contact_planner: it imports nothing of contact_planner. `api` is contact_planner/__init__.py.
LAYERS: dict[str, set[str]] = {
    "driver": set(),
    "core": {"driver"},
    "model": {"core", "driver"},
    "solvers": {"core"},
    "planning": {"core", "model", "solvers", "driver"},
    "execution": {"core", "model", "solvers", "planning", "driver"},
    "physics": {"core", "model", "solvers", "planning", "execution", "driver"},
    "reports": {"core", "model", "solvers", "planning", "execution", "physics", "driver"},
    "ros": {"core", "model", "solvers", "planning", "execution", "physics", "reports", "driver"},
    "cli": {"core", "model", "solvers", "planning", "execution", "physics", "reports", "ros", "driver"},
    "api": {"core", "model", "planning", "execution"},
}

# Function-body imports of the project's own modules: importer -> the module prefixes it may import
# inside a function, each deferring a heavy third-party import (named in the line's `# deferred:` comment).
DEFERRED: dict[str, tuple[str, ...]] = {
    # mujoco (and its EGL set-up): loaded only by the commands, reports and nodes that use the physics world
    "contact_planner.cli.commands": ("contact_planner.physics",),
    "contact_planner.cli.run_commands": ("contact_planner.physics",),  # identify --model mujoco only
    "contact_planner.reports.paper_report": ("contact_planner.physics",),
    "contact_planner.ros.sim_robot_node": ("contact_planner.physics",),
    "contact_planner.ros.closed_loop": ("contact_planner.physics",),
    "contact_planner.ros.planner_node": ("contact_planner.physics",),  # /plan_gait's `verify` only
    "contact_planner.ros.executor_node": ("contact_planner.physics",),  # execute_gait's `verify` only
}

ROS_PACKAGES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "launch", "launch_ros", "rosidl_runtime_py",
                "rosbag2_py", "tf2_ros", "message_filters"}
ROS_SUFFIXES = ("_msgs", "_srvs", "_interfaces")  # the message packages, contact_planner_interfaces among them


def is_ros(module: str) -> bool:
    top = module.split(".")[0]
    return top in ROS_PACKAGES or top.endswith(ROS_SUFFIXES)


# ROS lives under contact_planner/ros/ and in hexapod_driver's node and its ROS helpers
ROS_MODULES = ("contact_planner.ros", "hexapod_driver.driver_node", "hexapod_driver.trajectory_msg",
               "hexapod_driver.node_main", "hexapod_driver.node_params")

DEFERRED_MARK = re.compile(r"#\s*deferred:\s*\S")


@dataclass(frozen=True)
class Import:
    importer: str
    target: str  # the imported module (a project module when own)
    names: tuple[str, ...]  # names taken from it (from-imports)
    line: int
    in_function: bool
    marked: bool  # the line carries a `# deferred:` comment


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def modules(root: Path, packages: tuple[str, ...] = PACKAGES) -> dict[str, Path]:
    out = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            if path.name != "__main__.py":
                out[module_name(root, path)] = path
    return out


def imports_of(name: str, path: Path, known: set[str]) -> list[Import]:
    src = path.read_text()
    lines = src.splitlines()
    tree = ast.parse(src)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: list[Import] = []

    def marked(node: ast.stmt) -> bool:
        return any(DEFERRED_MARK.search(lines[i - 1]) for i in range(node.lineno, (node.end_lineno or node.lineno) + 1))

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                for a in child.names:
                    found.append(Import(name, a.name, (), child.lineno, in_function, marked(child)))
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    up = package.split(".")[: len(package.split(".")) - (child.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                plain = [a.name for a in child.names if f"{base}.{a.name}" not in known]
                for a in child.names:  # `from pkg import module`: the module itself is imported
                    if f"{base}.{a.name}" in known:
                        found.append(Import(name, f"{base}.{a.name}", (), child.lineno, in_function, marked(child)))
                if plain or not child.names:
                    found.append(Import(name, base, tuple(plain), child.lineno, in_function, marked(child)))
            visit(child, inner)

    visit(tree, False)
    return found


def own(target: str, packages: tuple[str, ...]) -> bool:
    return target.split(".")[0] in packages


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] == "hexapod_driver":
        return "driver"
    if parts[0] == "contact_planner":
        if len(parts) == 1:
            return "api"
        return parts[1] if parts[1] in LAYERS else None
    return None


def private_reads(name: str, path: Path, aliases: dict[str, str]) -> list[tuple[int, str]]:
    """`x._y` read or set where x is an imported project module or another object than self / cls (a
    private name of another module's object); a third-party module's (`os._exit`) is not the project's."""
    tree = ast.parse(path.read_text())
    foreign = {a.asname or a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
               for a in n.names if a.name.split(".")[0] not in PACKAGES}
    out = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.attr.startswith("_")
                and not node.attr.startswith("__") and node.value.id not in ("self", "cls")
                and node.value.id not in foreign):
            what = aliases.get(node.value.id, node.value.id)
            out.append((node.lineno, f"{what}.{node.attr}"))
    return out


def module_aliases(path: Path, known: set[str], package: str) -> dict[str, str]:
    out = {}
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name in known and a.asname:
                    out[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            for a in node.names:
                if f"{base}.{a.name}" in known:
                    out[a.asname or a.name] = f"{base}.{a.name}"
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                strong(w)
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def violations(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> list[str]:
    mods = modules(root, packages)
    known = set(mods)
    out: list[str] = []
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        where = path.relative_to(root).as_posix()
        mine = layer_of(name)
        if mine is None:
            out.append(f"{where}: module outside the layers (put it in one of {sorted(LAYERS)})")
            continue
        for imp in imports_of(name, path, known):
            if is_ros(imp.target) and not name.startswith(ROS_MODULES):
                out.append(f"{where}:{imp.line}: ROS import {imp.target} outside {', '.join(ROS_MODULES)}")
            if not own(imp.target, packages):
                continue
            if imp.target != name:
                graph[name].add(imp.target if imp.target in known else imp.target)
            theirs = layer_of(imp.target)
            if theirs is not None and theirs != mine and theirs not in LAYERS[mine]:
                out.append(f"{where}:{imp.line}: {mine} imports {theirs} ({imp.target}): upward or sideways")
            private = [n for n in imp.names if n.startswith("_") and not n.startswith("__")]
            if private and imp.target != name:
                out.append(f"{where}:{imp.line}: private name {', '.join(private)} of {imp.target} imported")
            if imp.in_function:
                allowed = DEFERRED.get(name, ())
                if not any(imp.target == p or imp.target.startswith(p + ".") for p in allowed):
                    out.append(f"{where}:{imp.line}: function-body import of {imp.target} (not in DEFERRED)")
                elif not imp.marked:
                    out.append(f"{where}:{imp.line}: function-body import of {imp.target} without a "
                               "`# deferred: <heavy import>` comment")
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for line, what in private_reads(name, path, module_aliases(path, known, package)):
            out.append(f"{where}:{line}: private name {what} read across modules or objects")
    for comp in cycles({k: {t for t in v if t in known} for k, v in graph.items()}):
        out.append("import cycle: " + " -> ".join(comp))
    return out


def test_the_package_keeps_its_layering_rule():
    found = violations()
    assert not found, "layering rule (docs/architecture.md) broken:\n" + "\n".join(found)


def test_every_layer_named_in_the_rule_is_a_folder():
    for layer in LAYERS:
        if layer not in ("driver", "api"):
            assert (ROOT / "contact_planner" / layer / "__init__.py").is_file(), layer
    for name in DEFERRED:
        assert name in modules(ROOT), f"DEFERRED names a module that does not exist: {name}"


# ---- the tests use the code's public names only ----

ATTR_CALLS = {"getattr", "setattr", "delattr", "hasattr"}  # and monkeypatch.setattr / delattr


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_uses_in_test(path: Path, known: set[str], packages: tuple[str, ...] = PACKAGES) -> list[tuple[int, str]]:
    """Private names of the project a test file uses: imported from a project module (`from m import _f`),
    read or set on a project module (`mod._f`), on any object but self / cls (`node._thread`, `a.b._c`),
    by name (`getattr(x, "_y")`, `monkeypatch.setattr(x, "_y", ...)`) or in a dotted target string
    (`"contact_planner.m._f"`). A private name the file itself defines (its own helper class's `self._x`, a
    `def _f`) is the test's own and allowed; third-party modules' privates (`os._exit`) are not the rule's."""
    tree = ast.parse(path.read_text())
    foreign = {a.asname or a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
               for a in n.names if a.name.split(".")[0] not in packages}
    mine: set[str] = set()
    for n in ast.walk(tree):
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            mine.add(n.name)
        elif isinstance(n, ast.Attribute) and isinstance(n.ctx, ast.Store) and isinstance(n.value, ast.Name) \
                and n.value.id in ("self", "cls"):
            mine.add(n.attr)
    aliases = module_aliases(path, known, "")
    out: list[tuple[int, str]] = []
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and (n.module or "").split(".")[0] in packages:
            out += [(n.lineno, f"{n.module}.{a.name}") for a in n.names if _private(a.name)]
        elif isinstance(n, ast.Attribute) and _private(n.attr) and n.attr not in mine:
            base = n.value
            if isinstance(base, ast.Name) and (base.id in ("self", "cls") or base.id in foreign):
                continue
            what = aliases.get(base.id, base.id) if isinstance(base, ast.Name) else ast.unparse(base)
            out.append((n.lineno, f"{what}.{n.attr}"))
        elif isinstance(n, ast.Call) and len(n.args) >= 2 and isinstance(n.args[1], ast.Constant) \
                and isinstance(n.args[1].value, str) and _private(n.args[1].value) \
                and n.args[1].value not in mine and (
                    (isinstance(n.func, ast.Name) and n.func.id in ATTR_CALLS)
                    or (isinstance(n.func, ast.Attribute) and n.func.attr in ATTR_CALLS)):
            out.append((n.lineno, f"{ast.unparse(n.args[0])}.{n.args[1].value}"))
        if isinstance(n, ast.Call):  # a dotted target: monkeypatch.setattr("pkg.m._f", ...), mock.patch(...)
            out += [(a.lineno, a.value) for a in n.args if isinstance(a, ast.Constant) and isinstance(a.value, str)
                    and a.value.split(".")[0] in packages and re.fullmatch(r"[\w.]+", a.value)
                    and any(_private(p) for p in a.value.split("."))]
    return sorted(set(out))


def violations_in_tests(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> list[str]:
    known = set(modules(root, packages))
    out = []
    for path in sorted((root / "test").rglob("*.py")):
        where = path.relative_to(root).as_posix()
        out += [f"{where}:{line}: private name {what} of the code used by a test (give the code a public way)"
                for line, what in private_uses_in_test(path, known, packages)]
    return out


def test_the_tests_use_no_private_name_of_the_code():
    found = violations_in_tests()
    assert not found, "\n".join(found)


# ---- the checker on planted violations ----

def plant(tmp_path: Path, files: dict[str, str]) -> Path:
    base = {
        "contact_planner/__init__.py": "",
        "contact_planner/core/__init__.py": "",
        "contact_planner/core/robot.py": "X = 1\n",
        "contact_planner/model/__init__.py": "",
        "contact_planner/model/rft.py": "from contact_planner.core.robot import X\n",
        "contact_planner/planning/__init__.py": "",
        "contact_planner/planning/planner.py": "from contact_planner.model import rft\n",
        "contact_planner/ros/__init__.py": "",
        "contact_planner/ros/node.py": "import rclpy\nfrom contact_planner.planning.planner import rft\n",
        "hexapod_driver/__init__.py": "",
        "hexapod_driver/driver_node.py": "import rclpy\n",
        "hexapod_driver/bus.py": "B = 2\n",
    }
    for rel, text in {**base, **files}.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path


def test_a_clean_planted_tree_passes(tmp_path):
    assert violations(plant(tmp_path, {})) == []


def test_an_upward_import_is_reported(tmp_path):
    root = plant(tmp_path, {"contact_planner/core/robot.py": "from contact_planner.planning import planner\n"})
    assert any("core imports planning" in v for v in violations(root))


def test_the_driver_importing_contact_planner_is_reported(tmp_path):
    root = plant(tmp_path, {"hexapod_driver/bus.py": "from contact_planner.core.robot import X\n"})
    assert any("driver imports core" in v for v in violations(root))


def test_a_cycle_inside_a_layer_is_reported(tmp_path):
    root = plant(tmp_path, {
        "contact_planner/model/rft.py": "from contact_planner.model.loads import L\n",
        "contact_planner/model/loads.py": "def f():\n    from contact_planner.model import rft  # deferred: x\n",
    })
    found = violations(root)
    assert "import cycle: contact_planner.model.loads -> contact_planner.model.rft" in found
    assert any("function-body import of contact_planner.model.rft (not in DEFERRED)" in v for v in found)


def test_a_function_body_import_needs_the_allow_list_and_its_comment(tmp_path, monkeypatch):
    body = "def f():\n    from contact_planner.core.robot import X\n    return X\n"
    root = plant(tmp_path, {"contact_planner/planning/planner.py": body})
    assert any("not in DEFERRED" in v for v in violations(root))
    monkeypatch.setitem(DEFERRED, "contact_planner.planning.planner", ("contact_planner.core",))
    assert any("without a `# deferred" in v for v in violations(root))
    marked = body.replace("import X\n", "import X  # deferred: scipy\n")
    assert violations(plant(tmp_path, {"contact_planner/planning/planner.py": marked})) == []


def test_a_private_name_across_modules_is_reported(tmp_path):
    root = plant(tmp_path, {
        "contact_planner/core/robot.py": "_HIDDEN = 1\n",
        "contact_planner/model/rft.py": "from contact_planner.core.robot import _HIDDEN\n",
        "contact_planner/model/loads.py": "from contact_planner.core import robot\nY = robot._HIDDEN\n",
        "contact_planner/planning/planner.py": ("import os\ndef f(planner, tp):\n    planner._cache = tp\n"
                                                "    os._exit(0)\n"),
    })
    found = violations(root)
    assert any("private name _HIDDEN of contact_planner.core.robot imported" in v for v in found)
    assert any("private name contact_planner.core.robot._HIDDEN read" in v for v in found)
    assert any("planner.py:3: private name planner._cache read" in v for v in found)
    assert not any("os._exit" in v for v in found)  # a third-party module's private name is not the rule's


def test_ros_outside_the_ros_modules_is_reported(tmp_path):
    root = plant(tmp_path, {"contact_planner/model/rft.py": "from sensor_msgs.msg import JointState\n",
                            "contact_planner/model/loads.py": "def f():\n    from std_srvs.srv import Trigger\n",
                            "hexapod_driver/bus.py": "import rclpy\n"})
    found = violations(root)
    assert any(v.startswith("contact_planner/model/rft.py:1: ROS import sensor_msgs.msg") for v in found)
    assert any(v.startswith("contact_planner/model/loads.py:2: ROS import std_srvs.srv") for v in found)
    assert any(v.startswith("hexapod_driver/bus.py:1: ROS import rclpy") for v in found)


def test_a_module_outside_the_layers_is_reported(tmp_path):
    root = plant(tmp_path, {"contact_planner/misc.py": "Z = 3\n"})
    assert any("contact_planner/misc.py: module outside the layers" in v for v in violations(root))


def test_a_test_using_a_private_name_of_the_code_is_reported(tmp_path):
    root = plant(tmp_path, {
        "test/test_x.py": (
            "import os\n"
            "from contact_planner.core import robot\n"
            "from contact_planner.core.robot import _HIDDEN\n"
            "from contact_planner.model import rft as r\n"
            "class Fake:\n"
            "    def __init__(self):\n"
            "        self._mine = 1\n"
            "def _helper(node, monkeypatch):\n"
            "    node._thread.is_alive()\n"
            "    r._solve(node.loop._step, Fake()._mine, os._exit)\n"
            "    getattr(robot, '_X')\n"
            "    monkeypatch.setattr(robot, '_Y', 1)\n"
            "    monkeypatch.setattr('contact_planner.core.robot._Z', 1)\n"
            "    return _helper, self._ok\n"),
    })
    found = violations_in_tests(root)
    for line, what in ((3, "contact_planner.core.robot._HIDDEN"), (9, "node._thread"),
                       (10, "contact_planner.model.rft._solve"), (10, "node.loop._step"),
                       (11, "robot._X"), (12, "robot._Y"), (13, "contact_planner.core.robot._Z")):
        assert any(v.startswith(f"test/test_x.py:{line}: private name {what} ") for v in found), (line, what, found)
    assert len(found) == 7, found  # the file's own Fake()._mine, _helper, self._ok and os._exit are not reported
