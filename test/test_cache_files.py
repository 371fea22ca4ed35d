"""Every file the package writes stays inside its folder, whatever the robot's name holds (cache.py)."""

import os

import numpy as np
import pytest

from contact_planner.core import cache
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import load_robot
from contact_planner.model.connection import build_atlas
from contact_planner.planning import library
from contact_planner.planning.gains import cached_displacement_table, table_cache_file
from contact_planner.planning.true_model import TrueModelPlanner
from hexapod_driver.robot_file import resolve_robot_path

HOSTILE = ["../../pwned", "../pwned", "/tmp/pwned", "a/../../b", "..", ".", "x\x01y", "-", "pwned/..", "~root"]


@pytest.mark.parametrize("name", HOSTILE + ["", "a" * 300])
def test_cache_file_stays_in_its_folder(tmp_path, name):
    f = cache.cache_file(tmp_path / "c", (name, name), "0123abcd", ".npy")
    assert f.parent == (tmp_path / "c").resolve()
    assert f.name.endswith("-0123abcd.npy") and "/" not in f.name and ".." not in f.name
    with pytest.raises(ValueError):
        cache.inside(tmp_path, "../x")


def test_write_atomic_leaves_no_temporary_file_on_failure(tmp_path):
    f = tmp_path / "d" / "x.json"
    cache.write_text_atomic(f, "1")
    with pytest.raises(RuntimeError):
        cache.write_atomic(f, lambda out: (out.write(b"2"), (_ for _ in ()).throw(RuntimeError("disk"))))
    assert f.read_text() == "1" and sorted(p.name for p in f.parent.iterdir()) == ["x.json"]


@pytest.fixture
def hostile_robot(tmp_path, monkeypatch):
    """A hexapod whose YAML `name` is ../../pwned, with the cache two folders below tmp_path."""
    text = resolve_robot_path("hexapod").read_text().replace("name: hexapod", "name: ../../pwned", 1)
    src = tmp_path / "robots" / "evil.yaml"
    src.parent.mkdir()
    src.write_text(text)
    folder = tmp_path / "a" / "b" / "cache"
    monkeypatch.setenv("CONTACT_PLANNER_CACHE", str(folder))
    robot = load_robot(src)
    assert robot.name == "../../pwned"
    return robot, folder


def _written(root):
    return sorted(os.path.relpath(os.path.join(d, f), root) for d, _, fs in os.walk(root) for f in fs)


def test_every_writer_names_its_files_inside_the_cache_folder(tmp_path, hostile_robot):
    robot, folder = hostile_robot
    atlas = build_atlas(robot, grid=5, progress=False)  # Atlas.save into the cache
    path = ShapePath.circle(0.3, 8)
    cached_displacement_table(atlas, path)  # gains: beside the atlas
    assert table_cache_file(atlas, path).is_file()
    TrueModelPlanner(robot, steps=1).table(path)  # true_model._cached_table: segments/
    key = library.request_key(robot, direction="../../lateral", switches=2, path="circle:17")
    library.store(robot, key, path.to_dict(), np.ones((8, 6), bool), {"along_bl": 0.1})  # gait_library/
    assert library.lookup(key)["report"]["along_bl"] == 0.1
    files = _written(tmp_path)
    outside = [f for f in files if not f.startswith(os.path.join("a", "b", "cache") + os.sep)
               and not f.startswith("robots" + os.sep)]
    assert not outside, outside
    inside = [f for f in files if f.startswith(os.path.join("a", "b", "cache"))]
    assert len(inside) == 4 and all("pwned" in f for f in inside), inside
    assert {os.path.dirname(f) for f in inside} == {os.path.join("a", "b", "cache"),
                                                    os.path.join("a", "b", "cache", "segments"),
                                                    os.path.join("a", "b", "cache", "gait_library")}
