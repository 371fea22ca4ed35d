"""What the docs show exists: commands and their flags, files, code names, ROS names.

Scanned: README.md and docs/*.md, fenced code blocks and inline code spans. A command is the text from
`contact-planner` (or `tools/run.sh`, `python -m contact_planner.cli`) to the next shell operator or comment;
shell continuation lines are joined first. Its sub-command must exist, every `--flag` it names must be
one of that sub-command's options, spelled out (argparse would accept an abbreviation), and the repository
files it reads (`--gait`, `--world-robot`, `--path fourier:config/...`) must exist. A concrete command
(no synopsis brackets `[ ] | ...`, no placeholder such as FILE, RUN, N or <d>, no glob) with more than the
sub-command's name is also parsed by the real argument parser, values and all; nothing is run.
The files, interface types and dotted code names (`path_refine.optimise`) in code spans exist. The `ros2`
lines that name this package name its executables and their parameters, its launch files and their
arguments, and its services' and actions' request fields.
"""

from __future__ import annotations

import ast
import contextlib
import io
import re
import shlex
from dataclasses import dataclass
from functools import cache
from itertools import pairwise
from pathlib import Path

import pytest

from contact_planner.cli.args import build_parser
from contact_planner.cli.commands import COMMANDS

ROOT = Path(__file__).resolve().parents[2]
PAGES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]

FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.S | re.M)
SPAN = re.compile(r"`([^`\n]+(?:\n[^`\n]+)*)`")  # an inline code span, possibly wrapped over lines
START = re.compile(r"(?:^|(?<=\s))(?:contact-planner|(?:\./)?tools/run\.sh|python3? -m contact_planner\.cli)(?=\s|$)")
OPERATOR = re.compile(r"\s(?:\|\||&&|\||;|&|\d?>>?|<)\s|\s#.*$", re.S)  # spaced shell operators, comments
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")
PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_-]*(?:\.[a-z0-9]+)?$|<[^>]*>|\*|\.\.\.")
INPUTS = {"--gait", "--world-robot"}  # flags whose value is a file the repository ships
SYNOPSIS = re.compile(r"[\[\]]|(?<=\w)\|(?=[\w-])")


@dataclass(frozen=True)
class Command:
    where: str
    text: str  # from the sub-command on, e.g. "plan --switches 4"

    @property
    def concrete(self) -> bool:
        return not SYNOPSIS.search(self.text) and not any(PLACEHOLDER.search(t) for t in self.text.split())


def commands_in(text: str, where: str) -> list[Command]:
    """The commands of one code block or span (continuation lines joined, stopped at an operator)."""
    text = re.sub(r"\\\n\s*", " ", text)
    out = []
    for line in text.splitlines():
        for m in START.finditer(line):
            rest = OPERATOR.split(line[m.end():] + " ", maxsplit=1)[0].strip()
            out.append(Command(where, rest if rest or "run.sh" not in m.group(0) else "loop"))
    return out


def doc_commands(pages: list[Path] = PAGES) -> list[Command]:
    found = []
    for page in pages:
        text = page.read_text()
        name = page.relative_to(ROOT).as_posix() if page.is_relative_to(ROOT) else page.name
        for block in FENCE.finditer(text):
            found += commands_in(block.group(1), f"{name} (code block)")
        for span in SPAN.finditer(FENCE.sub("", text)):
            found += commands_in(span.group(1).replace("\n", " "), f"{name} (`{span.group(1)[:60]}`)")
    return found


def _parse(argv: list[str]) -> tuple[int, str]:
    """Parse argv with the real parser: (exit status, what it printed); status 0 when it parsed."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            build_parser(COMMANDS).parse_args(argv)
        except SystemExit as exc:
            return int(exc.code or 0) or (0 if argv[-1:] == ["--help"] else 2), out.getvalue() + err.getvalue()
    return 0, ""


@cache
def options_of(sub: str) -> frozenset[str] | None:
    """The long options of a sub-command, read from its --help; None when there is no such sub-command."""
    status, text = _parse([sub, "--help"])
    return frozenset(FLAG.findall(text)) if status == 0 else None


def problems(cmd: Command) -> list[str]:
    words = cmd.text.split()
    if not words or not re.fullmatch(r"[a-z][a-z-]*", words[0]):
        return []  # `contact-planner` alone, or `contact-planner <command>`: no sub-command named
    options = options_of(words[0])
    if options is None:
        return [f"{cmd.where}: no sub-command {words[0]!r}"]
    bad = [f"{cmd.where}: `{words[0]}` has no option {f}" for f in FLAG.findall(cmd.text) if f not in options]
    for flag, value in pairwise(words):  # the repository's input files a command reads exist
        path = value.removeprefix("fourier:") if flag in INPUTS or value.startswith("fourier:config/") else ""
        if path and not PLACEHOLDER.search(path) and not (ROOT / path).exists():
            bad.append(f"{cmd.where}: {flag} {value}: no such file in the repository")
    if not bad and cmd.concrete and len(words) > 1:  # `contact-planner identify` alone names the command
        status, said = _parse(shlex.split(cmd.text))
        if status:
            bad.append(f"{cmd.where}: `contact-planner {cmd.text}` does not parse: {said.strip().splitlines()[-1]}")
    return bad


def test_the_docs_show_commands():
    found = doc_commands()
    assert len(found) > 40 and sum(c.concrete for c in found) > 10  # the scan sees the pages' commands


def test_every_documented_command_parses():
    bad = [p for cmd in doc_commands() for p in problems(cmd)]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("page, wrong", [
    ("```\ncontact-planner plan --direction lateral \\\n    --switch-count 4   # comment\n```\n", "--switch-count"),
    ("`contact-planner simulate [--engine mujoco] [--cycle N]`\n", "--cycle"),  # an abbreviation is not enough
    ("`contact-planner plan --verify\nsometimes`\n", "invalid choice"),  # a bad value, span wrapped over lines
    ("```\nnice -n 5 contact-planner loop --no-pair | tee x && contact-planner lope\n```\n", "no sub-command"),
    ("`tools/run.sh atlas --grid eleven`\n", "does not parse"),
    ("`contact-planner loop --gait config/gaits/hexapod-sideways.json`\n", "no such file"),
])
def test_a_planted_wrong_command_is_reported(tmp_path, page, wrong):
    (tmp_path / "page.md").write_text("Text `contact-planner` and `contact-planner <command>`.\n" + page)
    found = doc_commands([tmp_path / "page.md"])
    bad = [p for cmd in found for p in problems(cmd)]
    assert len(bad) == 1 and wrong in bad[0], bad


def test_placeholders_and_synopses_are_checked_by_flag_name_only():
    block = ("contact-planner identify RUN... --out FILE.yaml\ncontact-planner plan --grid N  # N: points\n"
             "contact-planner simulate --gait config/gaits/hexapod-<d>-mujoco.json\n")
    found = commands_in(block, "x") + commands_in("contact-planner atlas --robot hexapod|centipede [--grid N]", "y")
    assert [c.concrete for c in found] == [False, False, False, False]
    assert not [p for c in found for p in problems(c)]
    assert not problems(Command("z", "plan --grid N"))  # a placeholder value: flag names only ...
    assert problems(Command("z", "plan --grid eleven"))  # ... a concrete bad value is parsed and refused


# ---- the files and code names the pages point to exist ----

LAYERS = ("core", "model", "solvers", "planning", "execution", "physics", "reports", "ros", "cli")
PATH = re.compile(r"`((?:contact_planner|hexapod_driver|contact_planner_interfaces|test|benchmarks|config|tools|"
                  r"launch|docs)/[A-Za-z0-9_./-]*)`")
NAME = re.compile(r"`((?:[a-z_][a-z0-9_]*\.)+[A-Za-z_][A-Za-z0-9_]*)(?:\([^`]*\))?`")  # `path_refine.optimise(...)`


def _module_file(parts: list[str], root: Path) -> tuple[Path, list[str]] | None:
    """The longest prefix of parts that is a module or package under root, and the names after it."""
    for i in range(len(parts), 0, -1):
        base = root.joinpath(*parts[:i])
        for f in (base.with_suffix(".py"), base / "__init__.py"):
            if f.is_file():
                return f, parts[i:]
    return None


@cache
def top_level_names(module: Path) -> frozenset[str]:
    """The names a module defines or imports at its top level (functions, classes, assignments, imports)."""
    out: set[str] = set()
    for node in ast.parse(module.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            out |= {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            out |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return frozenset(out)


def name_problem(name: str, root: Path = ROOT) -> str | None:
    """None when a dotted name of the docs (`execution.evaluation.RunEvaluator`, `hexapod_driver.motion`,
    `loads.balanced_loads`) is a module of the project, or a name its module defines; also None for names
    that are not the project's (`cp.plan`, `os.environ`); else what is wrong."""
    parts = name.split(".")
    tops = ("contact_planner", "hexapod_driver")
    if parts[0] in tops:
        candidates = [parts]
    else:
        candidates = [[t, *parts] for t in tops] + [["contact_planner", layer, *parts] for layer in LAYERS]
    found = [m for m in (_module_file(c, root) for c in candidates) if m and len(m[1]) < len(parts)]
    if not found:
        return None if parts[0] not in tops else f"no module {name}"
    if any(not rest or rest[0] in top_level_names(f) for f, rest in found):
        return None
    return f"{name}: {found[0][0].relative_to(root)} defines no {found[0][1][0]}"


def path_exists(path: str) -> bool:
    """A file or folder of the repository, or an interface type (`contact_planner_interfaces/msg/GaitPlan`)."""
    return (ROOT / path).exists() or any((ROOT / f"{path}.{ext}").is_file() for ext in ("msg", "srv", "action"))


def doc_references(pages: list[Path] = PAGES) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """(page, path) and (page, dotted name) pairs of the pages' code spans."""
    paths, names = [], []
    for page in pages:
        text = FENCE.sub("", page.read_text())
        where = page.relative_to(ROOT).as_posix() if page.is_relative_to(ROOT) else page.name
        paths += [(where, m.group(1).rstrip(".")) for m in PATH.finditer(text)]
        names += [(where, m.group(1)) for m in NAME.finditer(text)]
    return paths, names


def test_the_files_and_names_the_docs_point_to_exist():
    paths, names = doc_references()
    assert len(paths) > 30 and len(names) > 30  # the scan sees the pages' references
    bad = [f"{w}: no file {p}" for w, p in paths if not path_exists(p)]
    bad += [f"{w}: {why}" for w, n in names if (why := name_problem(n))]
    assert not bad, "\n".join(bad)


def test_a_planted_wrong_reference_is_reported(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("See `contact_planner/planning/request.py`, `request.PlanRequest`, `cp.plan`,\n"
                    "`contact_planner_interfaces/msg/GaitPlan`, `contact_planner_interfaces/GaitPlan` and\n"
                    "`contact_planner/execution.py`, `se2_dp._no_such_helper`, `contact_planner.request`.\n")
    paths, names = doc_references([page])
    assert [p for _, p in paths if not path_exists(p)] == ["contact_planner_interfaces/GaitPlan",
                                                            "contact_planner/execution.py"]
    assert [n for _, n in names if name_problem(n)] == ["se2_dp._no_such_helper", "contact_planner.request"]


# ---- the ros2 command lines: executables, parameters, launch arguments, request fields ----

ROS2 = re.compile(r"(?:^|(?<=\s))ros2 (run|launch|param|service call|action send_goal)\s+(.*)$")
INTERFACES = ROOT / "contact_planner_interfaces"


@cache
def node_parameters() -> dict[str, frozenset[str]]:
    """Every node's parameter names, from the nodes' tables (imports the nodes: rclpy)."""
    from contact_planner.ros.params_file import node_tables

    return {node: frozenset(table) for node, table in node_tables().items()}


def launch_arguments(launch_file: Path) -> frozenset[str]:
    """The arguments a launch file declares: DeclareLaunchArgument("name", ...), or the keys of a dict it
    declares them from (driver.launch.py's `args`)."""
    tree = ast.parse(launch_file.read_text())
    names = {n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") ==
             "DeclareLaunchArgument" and n.args and isinstance(n.args[0], ast.Constant)}
    names |= {k.value for n in ast.walk(tree) if isinstance(n, ast.Assign) and any(
        getattr(t, "id", "") == "args" for t in n.targets) and isinstance(n.value, ast.Dict)
        for k in n.value.keys if isinstance(k, ast.Constant)}
    return frozenset(str(n) for n in names)


def interface_fields(type_name: str) -> frozenset[str] | None:
    """The request (srv) or goal (action) fields of contact_planner_interfaces/srv|action/Name; None if none."""
    f = ROOT / f"{type_name}.{type_name.split('/')[1]}"
    if not f.is_file():
        return None
    first = f.read_text().split("\n---")[0]
    return frozenset(m.group(1) for m in re.finditer(r"^\s*[\w/\[\]<=]+\s+(\w+)", first, re.M))


def ros2_problems(line: str, where: str) -> list[str]:
    """What a `ros2 ...` command of the docs names that the package does not have (other packages skipped)."""
    m = ROS2.search(line)
    if not m:
        return []
    verb, rest = m.group(1), OPERATOR.split(m.group(2) + " ", maxsplit=1)[0].split()
    if verb in ("run", "launch") and rest[:1] != ["contact_planner"]:
        return []  # vrpn_mocap, foxglove_bridge, ...
    bad = []
    if verb == "run" and len(rest) > 1:
        params = node_parameters().get(rest[1])
        if params is None:
            return [f"{where}: no node {rest[1]}"]
        bad += [f"{where}: {rest[1]} has no parameter {p}" for p in re.findall(r"(?:^|\s)-p\s+(\w+):=",
                                                                             " ".join(rest)) if p not in params]
    elif verb == "launch" and len(rest) > 1:
        f = ROOT / "launch" / rest[1]
        if not f.is_file():
            return [f"{where}: no launch file {rest[1]}"]
        declared = launch_arguments(f)
        bad += [f"{where}: {rest[1]} declares no argument {a}" for a in re.findall(r"(?:^|[\s\[])(\w+):=",
                                                                                   " ".join(rest)) if a not in declared]
    elif verb == "param" and len(rest) > 2 and rest[0] in ("set", "get", "describe"):
        params = node_parameters().get(rest[1].lstrip("/"))
        if params is not None and rest[2] not in params:
            bad.append(f"{where}: {rest[1]} has no parameter {rest[2]}")
    elif verb in ("service call", "action send_goal"):
        words = [w for w in rest if not w.startswith("--")]
        if len(words) > 1 and words[1].startswith("contact_planner_interfaces/"):
            fields = interface_fields(words[1])
            if fields is None:
                return [f"{where}: no interface {words[1]}"]
            body = m.group(2)[m.group(2).find("{"):].strip().strip("\"'") if "{" in m.group(2) else "{}"
            keys = re.findall(r"[{,]\s*(\w+):", body)
            bad += [f"{where}: {words[1]} has no field {k}" for k in keys if k not in fields]
    return bad


def doc_ros2_lines(pages: list[Path] = PAGES) -> list[tuple[str, str]]:
    out = []
    for page in pages:
        text = page.read_text()
        where = page.relative_to(ROOT).as_posix() if page.is_relative_to(ROOT) else page.name
        blocks = [re.sub(r"\\\n\s*", " ", b.group(1)) for b in FENCE.finditer(text)]
        spans = [s.group(1).replace("\n", " ") for s in SPAN.finditer(FENCE.sub("", text))]
        out += [(where, line) for chunk in blocks + spans for line in chunk.splitlines() if "ros2 " in line]
    return out


def test_the_docs_ros2_commands_name_what_the_package_has():
    lines = doc_ros2_lines()
    assert len(lines) > 20
    bad = [p for where, line in lines for p in ros2_problems(line, where)]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("line, wrong", [
    ("ros2 run contact_planner driver_node --ros-args -p baud_rate:=57600", "no parameter baud_rate"),
    ("ros2 run contact_planner drive_node", "no node drive_node"),
    ("ros2 launch contact_planner bringup.launch.py sim:=false mocap:=/x", "declares no argument mocap"),
    ("ros2 param set /planner_node trajectory_step 1", "no parameter trajectory_step"),
    ('ros2 service call /plan_gait contact_planner_interfaces/srv/PlanGait "{direction: lateral, switches: 6}"',
     "no field switches"),
    ('ros2 action send_goal --feedback /execute_gait contact_planner_interfaces/action/ExecuteGait '
     '"{robot: hexapod, cycles: 2, repeat: 1}"', "no field repeat"),
])
def test_a_planted_wrong_ros2_command_is_reported(line, wrong):
    bad = ros2_problems(line, "x")
    assert len(bad) == 1 and wrong in bad[0], bad
    assert not ros2_problems(line.split(" ", 3)[0] + " run vrpn_mocap x -p nothing:=1", "x")  # other packages
