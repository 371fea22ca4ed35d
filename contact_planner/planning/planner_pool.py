"""Planners for a fixed set of robots, their atlases built off the caller's thread (ROS-agnostic).

`PlannerPool(robots)` serves only the robots it was given (name -> RobotModel, see
`load_robot_set`): a request can never make it read a file. `get(name, grid)` returns the ready
`Planner` at once, or queues the atlas build and raises `AtlasBuilding` with the progress
("atlas for centipede building: 40 % done"). One daemon worker builds the atlases one at a time (the
centipede's build alone peaks at about 700 MB), reporting progress through
`connection.build_atlas(on_progress=...)`; `close()` aborts a running build at its next batch. At most
`capacity` ready planners are kept (least recently used dropped; the atlas disk cache makes a
rebuild a load). `preload` queues the given first robot, then the robots whose atlas is cached (a
load: well under a second), then those to build, so one slow build (the centipede's, about a minute)
never delays a robot that loads. Before a planner is marked ready its default path's displacement
table is computed (this imports scipy's interpolation), so the first plan does not pay for it.
`LongPlan(robot, grid, request)` runs one long plan (a path search of minutes) in a worker process of
its own, with progress, the best gait so far, and cancel (see its doc).
"""

from __future__ import annotations

import math
import os
import queue
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from contact_planner.core.robot import RobotConfigError, RobotModel, load_robot
from contact_planner.model.connection import atlas_cached, build_atlas
from contact_planner.planning import true_dispatch
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanningCancelled, PlanningError
from hexapod_driver.robot_file import quote

MAX_ROBOTS = 64  # robots one pool serves (a directory of YAMLs included)


class AtlasBuilding(PlanningError):
    """The robot's atlas is not ready yet; ask again later."""

    def __init__(self, robot: str, fraction: float, queued: bool):
        self.robot, self.fraction, self.queued = robot, fraction, queued
        state = "queued for building" if queued else "building"
        super().__init__(f"atlas for {robot} {state}: {int(100 * fraction)} % done")


class _Cancelled(Exception):
    pass


@dataclass
class _Build:
    fraction: float = 0.0
    started: bool = False
    error: str = ""
    done: bool = False


def load_robot_set(entries: Iterable[str], log: Callable[[str], None] = print) -> dict[str, RobotModel]:
    """Robots by name from entries that are package robot names, YAML paths or directories of YAMLs.

    A file that does not load is logged (naming the file and the key) and skipped; a name given twice
    keeps the first. At most MAX_ROBOTS robots.
    """
    out: dict[str, RobotModel] = {}
    for entry in entries:
        entry = str(entry).strip()
        if not entry:
            continue
        p = Path(entry).expanduser()
        sources = sorted([*p.glob("*.yaml"), *p.glob("*.yml")]) if p.is_dir() else [entry]
        for src in sources:
            try:
                robot = load_robot(src)
            except (RobotConfigError, OSError, ValueError) as exc:
                log(f"robot {quote(src, 200)} not served: {exc}")
                continue
            if robot.name in out:
                log(f"robot {robot.name} from {src} not served: the name is taken by {out[robot.name].source}")
                continue
            if len(out) >= MAX_ROBOTS:
                log(f"robot {robot.name} from {src} not served: at most {MAX_ROBOTS} robots")
                continue
            out[robot.name] = robot
    return out


def _cached(robot: RobotModel, grid: int) -> bool:
    try:
        return atlas_cached(robot, grid)
    except (OSError, ValueError):
        return False


class PlannerPool:
    """Ready planners per (robot, grid), atlases built by one background worker (see module doc)."""

    def __init__(self, robots: dict[str, RobotModel], capacity: int = 4,
                 log: Callable[[str], None] = print):
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        self.robots = dict(robots)
        self.capacity = capacity
        self.log = log
        self._lock = threading.Lock()
        self._ready: OrderedDict[tuple[str, int], Planner] = OrderedDict()
        self._builds: dict[tuple[str, int], _Build] = {}
        self._queue: queue.Queue[tuple[str, int] | None] = queue.Queue()
        self._closing = threading.Event()
        self._worker = threading.Thread(target=self._work, name="atlas-builder", daemon=True)
        self._worker.start()

    def names(self) -> list[str]:
        return sorted(self.robots)

    def key(self, name: str, grid: int = 0) -> tuple[str, int]:
        """(robot, grid points per axis); grid 0: the robot's default. Unknown robots: PlanningError."""
        robot = self.robots.get(name)
        if robot is None:
            raise PlanningError(f"robot: unknown robot {quote(name)}; this node serves "
                                f"{', '.join(self.names()) or 'no robots'}")
        return name, int(grid) or int(robot.grid)

    def preload(self, names: Iterable[str], grid: int = 0, first: str | None = None) -> list[str]:
        """Queue the atlases of `names`: `first` (if among them), then cached ones, then builds; the order."""
        given = [self.key(n, grid) for n in dict.fromkeys(names)]
        rank = {k: (0 if k[0] == first else 1 if _cached(self.robots[k[0]], k[1]) else 2, i)
                for i, k in enumerate(given)}
        keys = sorted(given, key=rank.__getitem__)
        for k in keys:
            self._enqueue(k)
        return [k[0] for k in keys]

    def get(self, name: str, grid: int = 0) -> Planner:
        """The ready planner, else AtlasBuilding (build queued if needed), or PlanningError if it failed."""
        k = self.key(name, grid)
        with self._lock:
            p = self._ready.get(k)
            if p is not None:
                self._ready.move_to_end(k)
                return p
            b = self._builds.get(k)
            if b is not None and b.done and b.error:
                del self._builds[k]  # report the failure once; the next request tries again
                raise PlanningError(f"atlas for {name} (grid {k[1]}) could not be built: {b.error}")
        self._enqueue(k)
        with self._lock:
            b = self._builds.get(k) or _Build()
        raise AtlasBuilding(name, b.fraction, not b.started)

    def status(self) -> dict[str, str]:
        """'ready' / 'building 40 %' / 'queued' / 'failed: ...' per (robot, grid) known to the pool."""
        with self._lock:
            out = {f"{n}@{g}": "ready" for n, g in self._ready}
            for (n, g), b in self._builds.items():
                out[f"{n}@{g}"] = (f"failed: {b.error}" if b.error else
                                   f"building {int(100 * b.fraction)} %" if b.started else "queued")
        return out

    def close(self, timeout: float = 1.0) -> None:
        """Stop the worker: a running build is aborted at its next batch of patterns."""
        self._closing.set()
        self._queue.put(None)
        self._worker.join(timeout)

    # ------------------------------------------------------------------ worker
    def _enqueue(self, k: tuple[str, int]) -> None:
        with self._lock:
            if k in self._ready or (k in self._builds and not self._builds[k].done):
                return
            self._builds[k] = _Build()
        self._queue.put(k)

    def _work(self) -> None:
        while not self._closing.is_set():
            k = self._queue.get()
            if k is None:
                return
            b = self._builds[k]
            b.started = True

            def progress(f: float, b=b) -> None:
                b.fraction = f
                if self._closing.is_set():
                    raise _Cancelled

            t0 = time.perf_counter()
            try:
                robot = self.robots[k[0]]
                atlas = build_atlas(robot, grid=k[1], progress=False, on_progress=progress)
                planner = Planner(robot, grid=k[1], atlas=atlas)
                planner.warm_up()
            except _Cancelled:
                return
            except Exception as exc:  # MemoryError included: report it, keep the worker alive
                b.error, b.done = f"{type(exc).__name__}: {quote(exc, 200)}", True
                self.log(f"atlas for {k[0]} (grid {k[1]}) failed: {b.error}")
                continue
            with self._lock:
                self._ready[k] = planner
                self._ready.move_to_end(k)
                while len(self._ready) > self.capacity:
                    old, _ = self._ready.popitem(last=False)
                    self.log(f"planner for {old[0]} (grid {old[1]}) dropped (cache holds {self.capacity})")
                del self._builds[k]
            how = "loaded from the cache" if atlas.from_cache else "built"
            self.log(f"atlas for {k[0]} (grid {k[1]}) {how} in {time.perf_counter() - t0:.1f} s: ready")


# ---------------------------------------------------------------------- long plans
LONG_PLAN_NICE = 10  # the worker process yields the cores to the fast plans and the rest of the chain
_BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass
class LongPlanEvent:
    """What a long plan reports: kind "log" (text), "best" (along_bl, value_bl: the best gait so far, BL per
    cycle along the request and in the objective's units), or "done" (result: a PlanResult or None, text: the
    error when there is none, cancelled)."""

    kind: str
    text: str = ""
    along_bl: float = math.nan
    value_bl: float = math.nan
    result: object = None
    cancelled: bool = False


class LongPlan:
    """One plan (a path search of up to MAX_BUDGET_S, or any request) in a worker process of its own.

    The process (spawned, niced by LONG_PLAN_NICE, one BLAS thread) builds its planner from the atlas
    cache, plans with `Planner.plan(request, cancel, progress, on_best)` and reports LongPlanEvents: its
    progress lines, every better gait, and at the end the PlanResult. `cancel()` stops it at its next
    check (well under a second on the hexapod); the result is then the best gait found so far (not stored
    in the gait library), or none. A minutes-long search thus never holds the caller's interpreter: the
    fast plans of the same node keep their latency. `close()` ends the process (terminate, then kill);
    the worker also exits by itself when its parent is gone.
    """

    def __init__(self, robot: RobotModel, grid: int, request, nice: int = LONG_PLAN_NICE, post=None):
        import multiprocessing as mp

        ctx = mp.get_context("spawn")  # never fork a process that runs DDS threads
        self._events = ctx.Queue()
        self._cancel = ctx.Event()
        self.started = time.monotonic()
        saved = {k: os.environ.get(k) for k in _BLAS_THREADS}
        for k in _BLAS_THREADS:
            os.environ.setdefault(k, "1")
        try:
            self._proc = ctx.Process(target=_long_plan_main, name="long-plan", daemon=True,
                                     args=(robot, int(grid), request, self._events, self._cancel, int(nice),
                                           os.getpid(), post))
            self._proc.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
        self.done = False

    def cancel(self) -> None:
        self._cancel.set()

    def events(self, timeout: float = 0.2) -> list[LongPlanEvent]:
        """The events reported since the last call (waits up to `timeout` for the first one). A worker that
        died without a result gives a "done" event with the reason."""
        out: list[LongPlanEvent] = []
        try:
            out.append(self._events.get(timeout=timeout))
            while True:
                out.append(self._events.get_nowait())
        except queue.Empty:
            pass
        if any(e.kind == "done" for e in out):
            self.done = True
        elif not self.done and not self._proc.is_alive() and self._events.empty():
            self.done = True
            out.append(LongPlanEvent("done", text=f"the planning process ended without a result (exit code "
                                                  f"{self._proc.exitcode})"))
        return out

    def close(self, timeout: float = 2.0) -> None:
        self._cancel.set()
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout)
        self._events.close()


def _long_plan_main(robot, grid, request, events, cancel, nice, parent, post=None) -> None:
    """The worker process of LongPlan (module level: spawn imports it). post: None, or a picklable
    callable(planner, result, progress=..., cancel=...) -> PlanResult run on the plan (physics.repair.verify_and_repair:
    the caller's layer names it)."""
    import traceback

    def orphan_watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(3)  # the node is gone: nobody wants the result

    threading.Thread(target=orphan_watch, daemon=True).start()
    try:
        os.nice(nice)
    except OSError:
        pass
    best: list = []
    t0 = time.perf_counter()

    def on_best(plan) -> None:
        best[:] = [plan]
        value = plan.per_second_bl if request.objective == "per-second" else plan.along_bl
        events.put(LongPlanEvent("best", along_bl=float(plan.along_bl), value_bl=float(value)))

    try:
        planner = Planner(robot, grid=grid)
        events.put(LongPlanEvent("log", text=f"planning {robot.name} {request.direction} in a worker process "
                                             f"(pid {os.getpid()})"))
        def say(text: str) -> None:
            events.put(LongPlanEvent("log", text=text))

        res = planner.plan(request, cancel, progress=say, on_best=on_best)
        if post is not None:
            res = post(planner, res, progress=say, cancel=cancel)
        events.put(LongPlanEvent("done", result=res))
    except PlanningCancelled:
        if best:
            res = true_dispatch.result_of_plan(planner, request, best[0], time.perf_counter() - t0, store=False)
            events.put(LongPlanEvent("done", result=res, cancelled=True,
                                     text="cancelled: the best gait found so far"))
        else:
            events.put(LongPlanEvent("done", cancelled=True, text="cancelled before any gait was found"))
    except (PlanningError, RobotConfigError) as exc:
        events.put(LongPlanEvent("done", text=str(exc)))
    except Exception as exc:  # MemoryError included: answered, the node keeps serving
        events.put(LongPlanEvent("log", text=traceback.format_exc()))
        events.put(LongPlanEvent("done", text=f"internal error: {type(exc).__name__}: {quote(exc, 200)}"))
