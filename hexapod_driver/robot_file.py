"""Reading robot files: strict YAML (no aliases, no duplicate keys, bounded size, UTF-8) and
typed access to its keys with errors that name the file and the key, never quoting contents."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

MAX_FILE_BYTES = 1_000_000
QUOTE_CHARS = 40  # messages quote at most this much of a user's text


def quote(text: object, limit: int = QUOTE_CHARS) -> str:
    """repr of at most `limit` characters of a value (long strings are cut and marked)."""
    s = str(text)
    if len(s) > limit:
        return repr(s[:limit]) + f"... ({len(s)} characters)"
    return repr(s)


class RobotConfigError(ValueError):
    """A robot YAML that cannot describe a robot; the message names the key."""


class KeyReader:
    """Typed access to a YAML mapping with error messages that name the key."""

    def __init__(self, data: Any, source: str, prefix: str = ""):
        self.data = data
        self.source = source
        self.prefix = prefix

    def fail(self, key: str, msg: str) -> RobotConfigError:
        return RobotConfigError(f"{self.source}: key '{self.prefix}{key}': {msg}")

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
        node = self.data
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                if default is not ...:
                    return default
                raise self.fail(key, "missing")
            node = node[part]
        if kind is float and isinstance(node, int) and not isinstance(node, bool):
            node = float(node)
        if isinstance(node, bool) and kind is not bool:
            raise self.fail(key, f"expected {_kind_name(kind)}, got a boolean")
        if not isinstance(node, kind):
            raise self.fail(key, f"expected {_kind_name(kind)}, got {node!r}")
        if isinstance(node, float) and not math.isfinite(node):
            raise self.fail(key, f"expected a finite number, got {node!r}")
        return node

    def positive(self, key: str, default: Any = ...) -> float:
        value = self.get(key, float, default)
        if value <= 0:
            raise self.fail(key, f"must be positive, got {value}")
        return value


def _kind_name(kind: type | tuple[type, ...]) -> str:
    names = {int: "an integer", float: "a number", str: "a string", list: "a list",
             dict: "a mapping", bool: "a boolean"}
    if isinstance(kind, tuple):
        return " or ".join(names.get(k, k.__name__) for k in kind)
    return names.get(kind, kind.__name__)


class _StrictLoader(yaml.SafeLoader):
    """Safe YAML without aliases (no alias bombs) and without duplicate mapping keys."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(None, None, "anchors and aliases are not allowed in robot files",
                                              event.start_mark)
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                dup = key in seen
            except TypeError:  # an unhashable key: the base constructor reports it
                break
            if dup:
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def read_yaml(path: str | Path) -> Any:
    """A robot YAML's data; RobotConfigError naming the file for unreadable, oversized, non-UTF-8 or
    invalid YAML, duplicate keys and aliases (the message quotes no file contents beyond the YAML
    error's position and key)."""
    path = Path(path)
    try:
        raw = path.read_bytes() if path.stat().st_size <= MAX_FILE_BYTES else None
    except OSError as exc:
        raise RobotConfigError(f"{path}: cannot read: {exc.strerror or type(exc).__name__}") from None
    if raw is None or len(raw) > MAX_FILE_BYTES:
        raise RobotConfigError(f"{path}: larger than {MAX_FILE_BYTES} bytes, not a robot file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RobotConfigError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    try:
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise RobotConfigError(f"{path}: not valid YAML{where}: {exc.problem or exc.context}") from None
    except yaml.YAMLError as exc:
        raise RobotConfigError(f"{path}: not valid YAML: {type(exc).__name__}") from None
    except RecursionError:
        raise RobotConfigError(f"{path}: not valid YAML: nested too deeply") from None


CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"  # the source tree's robot files


def config_dir() -> Path:
    """The robot configs: the source tree's config/, else the installed share folder."""
    if CONFIG_DIR.is_dir():
        return CONFIG_DIR
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("contact_planner")) / "config"
    except Exception:  # noqa: BLE001 - no ament index: fall back to the source layout
        return CONFIG_DIR


def resolve_robot_path(robot: str | Path) -> Path:
    """A robot name (hexapod, centipede) or a path to a robot YAML."""
    text = str(robot)
    if text.endswith((".yaml", ".yml")) or "/" in text:
        path = Path(text)
    else:
        path = config_dir() / f"{text}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in config_dir().glob("*.yaml") if p.stem != "params")
        raise RobotConfigError(f"unknown robot '{text}': no file {path} (known: {', '.join(known)})")
    return path
