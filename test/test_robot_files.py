"""Robot YAML files that must fail cleanly: sizes, duplicate keys, alias bombs, servo range, encodings,
and atlas cache names that stay inside the cache folder."""

import os
from pathlib import Path

import numpy as np
import pytest

from contact_planner.core.robot import MAX_GRID, RobotConfigError, load_robot
from contact_planner.model import connection

CONFIG = Path(__file__).resolve().parent.parent / "config"
HEXAPOD = (CONFIG / "hexapod.yaml").read_text()
CENTIPEDE = (CONFIG / "centipede.yaml").read_text()


def _write(tmp_path, text, name="robot.yaml"):
    p = tmp_path / name
    p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
    return p


def _fails(path, *needles):
    with pytest.raises(RobotConfigError) as err:
        load_robot(path)
    msg = str(err.value)
    assert str(path) in msg, msg  # every error names the file
    for n in needles:
        assert n in msg, msg
    return msg


def test_cache_file_stays_inside_the_cache_folder_whatever_the_name(tmp_path, monkeypatch):
    cache = tmp_path / "cache" / "deep"
    (cache / "atlas-x").mkdir(parents=True)  # so that the unsanitised name would resolve: cache/deep/atlas-x/../..
    (tmp_path / "somewhere").mkdir()
    monkeypatch.setenv("CONTACT_PLANNER_CACHE", str(cache))
    p = _write(tmp_path, HEXAPOD.replace("name: hexapod", "name: x/../../../somewhere/ESCAPED", 1)
               .replace("grid: 21", "grid: 5"))
    robot = load_robot(p)
    atlas = connection.build_atlas(robot)
    written = Path(atlas.cache_path)
    assert written.parent == cache.resolve() and written.is_file() and "/" not in written.name[6:]
    assert {f.parent for f in tmp_path.rglob("*.npz")} == {cache.resolve()}
    assert not any((tmp_path / "somewhere").iterdir())
    assert connection.build_atlas(robot).from_cache  # and it is found again


@pytest.mark.parametrize("old,new,key", [
    ("grid: 21", f"grid: {MAX_GRID + 1}", "shape.grid"),
    ("grid: 21", "grid: 3000", "shape.grid"),
    ("segments: 3", "segments: 1000000000", "body.segments"),
])
def test_sizes_are_bounded_naming_the_key(tmp_path, old, new, key):
    _fails(_write(tmp_path, HEXAPOD.replace(old, new, 1)), f"'{key}'")


def _many_legs(n):
    """The centipede with n legs (a pair per segment) and its contact rules."""
    segs = (n + 1) // 2
    legs = "\n".join(f"  - {{name: L{i}, segment: {i}, side: left}}\n  - {{name: R{i}, segment: {i}, side: right}}"
                     for i in range(1, segs + 1))
    body = CENTIPEDE.replace("segments: 6", f"segments: {segs}", 1).replace("max_stance: 12", f"max_stance: {n}")
    start, end = body.index("\nlegs:"), body.index("\ncontacts:")
    return body[:start] + "\nlegs:\n" + legs + body[end:]


def test_leg_and_pattern_counts_are_bounded(tmp_path):
    _fails(_write(tmp_path, _many_legs(40)), "'legs'", "at most 32 legs")
    _fails(_write(tmp_path, _many_legs(22)), "'contacts.min_stance'", "2^legs")


def test_duplicate_keys_and_alias_bombs_are_refused(tmp_path):
    dup = HEXAPOD.replace("name: hexapod", "name: hexapod\nname: other", 1)
    _fails(_write(tmp_path, dup), "duplicate key 'name'", "line 5")
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True)) + HEXAPOD
    _fails(_write(tmp_path, bomb), "aliases are not allowed")


def test_joint_limits_beyond_the_servo_range_are_refused(tmp_path):
    # direction -1 and offset 100: -90 deg is servo angle 190 deg, beyond +-150
    text = HEXAPOD.replace("zero_offset_deg: 0.0, direction: 1, min_deg: -90, max_deg: 90}",
                           "zero_offset_deg: 100.0, direction: -1, min_deg: -90, max_deg: 90}", 1)
    _fails(_write(tmp_path, text), "joints[0].min_deg", "300 deg range")
    text = HEXAPOD.replace("min_deg: -90, max_deg: 90}", "min_deg: -170, max_deg: 90}", 1)
    _fails(_write(tmp_path, text), "joints[0].min_deg")


def test_unreadable_and_non_utf8_files_are_named(tmp_path):
    _fails(_write(tmp_path, b"name: hexa\xffpod\n"), "not UTF-8")
    _fails(_write(tmp_path, b"x" * 2_000_000), "larger than")
    p = _write(tmp_path, HEXAPOD, "locked.yaml")
    os.chmod(p, 0)
    try:
        if os.access(p, os.R_OK):  # running as root: permissions do not apply
            pytest.skip("file permissions do not bind this user")
        _fails(p, "cannot read")
    finally:
        os.chmod(p, 0o644)


def test_yaml_errors_quote_no_file_contents(tmp_path):
    secret = "s3cr3t-token-value"
    msg = _fails(_write(tmp_path, f"name: [{secret}\nbody: {{\n"), "not valid YAML")
    assert secret not in msg
    msg = _fails(_write(tmp_path, f"{secret}: 1\n"))  # a mapping without the robot keys
    assert secret not in msg


def test_the_shipped_robots_still_load():
    for name in ("hexapod", "centipede"):
        r = load_robot(name)
        assert r.patterns.shape[0] > 0 and np.all(r.patterns.any(1))
