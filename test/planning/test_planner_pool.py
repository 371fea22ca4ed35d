"""PlannerPool without ROS: served robots only, background builds with progress, bounded cache."""

import time

import pytest

from contact_planner.core.robot import load_robot
from contact_planner.model.connection import build_atlas
from contact_planner.planning.planner_pool import AtlasBuilding, PlannerPool, load_robot_set
from contact_planner.planning.request import PlanningError


def _wait_ready(pool, name, grid, timeout=120):
    deadline = time.monotonic() + timeout
    seen = []
    while True:
        try:
            return pool.get(name, grid), seen
        except AtlasBuilding as exc:
            seen.append(exc)
            assert time.monotonic() < deadline, "atlas never became ready"
            time.sleep(0.02)


def test_build_atlas_reports_progress_up_to_one_and_a_raise_aborts(monkeypatch):
    import contact_planner.model.connection as connection

    robot = load_robot("hexapod")
    monkeypatch.setattr(connection, "CHUNK_ELEMENTS", 25 * 4 * 6 * 10)  # batches of 10 of the 40 patterns
    got = []
    build_atlas(robot, grid=5, use_cache=False, on_progress=got.append)
    assert got == pytest.approx([0.2375, 0.475, 0.7125, 0.95, 1.0])  # 0.95 x batches done, then the potentials

    class Stop(Exception):
        pass

    def stop(f):
        if f > 0:
            raise Stop
    with pytest.raises(Stop):
        build_atlas(robot, grid=5, use_cache=False, on_progress=stop)


def test_pool_serves_only_its_robots_and_builds_off_the_callers_thread():
    pool = PlannerPool(load_robot_set(["hexapod"]), capacity=1)
    try:
        with pytest.raises(PlanningError, match="unknown robot '/etc/passwd'; this node serves hexapod"):
            pool.get("/etc/passwd")
        t0 = time.monotonic()
        with pytest.raises(AtlasBuilding, match=r"atlas for hexapod (queued for building|building): \d+ % done"):
            pool.get("hexapod", 7)
        assert time.monotonic() - t0 < 0.5  # answered at once, the build runs in the worker
        p7, _ = _wait_ready(pool, "hexapod", 7)
        assert p7.atlas.ax1.size == 7 and pool.get("hexapod", 7) is p7
        p9, _ = _wait_ready(pool, "hexapod", 9)
        assert p9.atlas.ax1.size == 9 and pool.status() == {"hexapod@9": "ready"}  # capacity 1: grid 7 dropped
    finally:
        pool.close()


def test_failed_build_is_reported_once_then_retried(monkeypatch):
    import contact_planner.planning.planner_pool as pp

    calls = []

    def boom(*a, **k):
        calls.append(1)
        raise MemoryError("no memory")
    monkeypatch.setattr(pp, "build_atlas", boom)
    pool = PlannerPool(load_robot_set(["hexapod"]))
    try:
        with pytest.raises(AtlasBuilding):
            pool.get("hexapod", 7)
        deadline = time.monotonic() + 10
        while "failed" not in pool.status().get("hexapod@7", "") and time.monotonic() < deadline:
            time.sleep(0.01)
        with pytest.raises(PlanningError, match="could not be built: MemoryError"):
            pool.get("hexapod", 7)
        with pytest.raises(AtlasBuilding):  # asked again: built again
            pool.get("hexapod", 7)
    finally:
        pool.close()


def test_robot_set_from_a_directory_skips_bad_files_naming_them(tmp_path):
    (tmp_path / "bad.yaml").write_text("name: [unclosed\n")
    (tmp_path / "good.yaml").write_text(load_robot("hexapod").source and open(load_robot("hexapod").source).read())
    logged = []
    robots = load_robot_set([str(tmp_path), "hexapod"], log=logged.append)
    assert list(robots) == ["hexapod"] and len(logged) == 2  # bad.yaml; the second 'hexapod' name is taken
    assert "bad.yaml" in logged[0] and "taken" in logged[1]


def test_preload_queues_the_first_robot_then_cached_atlases_then_builds(monkeypatch, tmp_path):
    import contact_planner.planning.planner_pool as pp

    monkeypatch.setenv("CONTACT_PLANNER_CACHE", str(tmp_path))  # an empty cache of this test's own
    robots = load_robot_set(["centipede", "hexapod"])
    build_atlas(robots["hexapod"], grid=5)  # cached now; the centipede's is not
    started = []

    def record(robot, grid, **_k):
        started.append(robot.name)
        raise MemoryError("not built in this test")
    monkeypatch.setattr(pp, "build_atlas", record)
    for first, want in ((None, ["hexapod", "centipede"]), ("centipede", ["centipede", "hexapod"])):
        started.clear()
        pool = PlannerPool(robots)
        try:
            assert pool.preload(["centipede", "hexapod"], 5, first=first) == want
            deadline = time.monotonic() + 10
            while len(started) < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert started == want  # the worker's order, not just the returned list
        finally:
            pool.close()


def test_a_ready_planner_has_its_default_path_table_computed():
    from contact_planner.planning.gains import default_path

    pool = PlannerPool(load_robot_set(["hexapod"]))
    try:
        pool.preload(["hexapod"], 5)
        p, _ = _wait_ready(pool, "hexapod", 5)
        assert p.has_displacements(default_path(p.robot))
    finally:
        pool.close()
