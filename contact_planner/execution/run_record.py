"""Run records: one executed gait as a rosbag2 (MCAP storage) and a short JSON summary (ROS-agnostic).

A record is a folder `<stamp>-<label>/` holding
- `bag/`: a rosbag2 (metadata.yaml + one .mcap file), written with the `rosbags` package (no ROS
  install needed; `ros2 bag info`, Foxglove and PlotJuggler open it), with the real message types:
  `/planned_gait` (contact_planner_interfaces/GaitPlan: gait JSON, cycle times, prediction),
  `/joint_trajectory` (trajectory_msgs/JointTrajectory: the executed set-points),
  `/joint_states` (sensor_msgs/JointState: what the driver read), the capture's pose topic
  (geometry_msgs/PoseStamped), `/execution_status` (contact_planner_interfaces/ExecutionStatus: the
  driver's account), `/gait_evaluation` (contact_planner_interfaces/CycleDisplacement: the live
  per-cycle evaluation), `/run/request` and `/run/robot_yaml` (std_msgs/String: the goal's fields and
  the evaluation's settings as JSON, the robot YAML text);
- `summary.json`: robot, gait id, label, per-cycle evaluation and its mean, the driver's last state,
  message counts. It is written last: a folder without it is an unfinished record.

The project's own message types are registered from the interfaces package's .msg files (the
source tree's, or an installed share/contact_planner_interfaces/msg). Numpy arrays in, bag out;
`read_run` gives the arrays back and raises RunRecordError (naming the folder and what is wrong)
for a missing, truncated or corrupt record. Times are s on the driver's clock; bag timestamps ns.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from contact_planner.execution.evaluation import (
    DEFAULT_MIN_SERVO_MOTION_RAD,
    EvaluationLimits,
    RunEvaluator,
    parse_up_axis,
    quaternion_product,
    spatial_pose,
)
from contact_planner.execution.sim_robot import tilt_quaternion

FORMAT = 1
SUMMARY = "summary.json"
BAG = "bag"
POSE_TOPIC = "/capture/pose"  # the default name of the capture's topic in a record
STARTED, FINISHED, ABORTED, STOPPED = 2, 3, 4, 5  # ExecutionStatus states
STATE_NAMES = {0: "accepted", 1: "rejected", 2: "started", 3: "finished", 4: "aborted", 5: "stopped"}
PROJECT_MSGS = ("CycleDisplacement", "ExecutionStatus", "GaitPlan")
CYCLE_KEYS = ("index", "start", "end", "dx_bl", "dy_bl", "dtheta_rad", "valid", "reason", "max_tilt_rad",
              "tipped")


class RunRecordError(ValueError):
    """A run record that cannot be read (missing, truncated, corrupt, or not a run record)."""


@dataclass
class RunRecord:
    """One executed gait. Times s (driver clock), angles rad, positions m; cycles as dicts (CYCLE_KEYS)."""

    robot: str
    gait_id: str
    label: str
    body_length_m: float
    cycle_start_s: np.ndarray  # (K + 1,) from the trajectory's time 0
    predicted: np.ndarray  # (K, 3) dx_bl, dy_bl, dtheta_rad per cycle (NaN: unknown)
    gait_json: str = ""
    request: dict[str, Any] = field(default_factory=dict)  # the goal's fields
    evaluation: dict[str, Any] = field(default_factory=dict)  # evaluation settings (EvaluationLimits, up, servo)
    robot_yaml: str = ""  # the text of the robot YAML the run was planned for
    traj_names: list[str] = field(default_factory=list)
    traj_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (T,) from time 0
    traj_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (T, J)
    traj_stamp_s: float = math.nan  # the trajectory's header stamp (its id)
    joint_names: list[str] = field(default_factory=list)
    joint_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,)
    joint_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # (N, J)
    pose_topic: str = POSE_TOPIC
    pose_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (M,)
    pose_p: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (M, 3)
    pose_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # (M, 4) x, y, z, w
    status: list[dict[str, Any]] = field(default_factory=list)  # t, state, start_s, approach_s, duration_s, ...
    cycles: list[dict[str, Any]] = field(default_factory=list)  # the live evaluation
    source: str = ""  # what recorded it: loop, execute_gait, rollout, synthetic
    summary: dict[str, Any] = field(default_factory=dict)  # as read back
    path: Path | None = None

    @property
    def start_s(self) -> float:
        """The driver's start stamp (STARTED), NaN if it never started."""
        for s in self.status:
            if s["state"] == STARTED:
                return float(s["start_s"])
        return math.nan

    @property
    def end_state(self) -> str:
        ends = [s for s in self.status if s["state"] in (FINISHED, ABORTED, STOPPED, 1)]
        return STATE_NAMES[ends[-1]["state"]] if ends else ("started" if self.status else "not started")


# ---------------------------------------------------------------------------- message types
def interfaces_msg_dir() -> Path:
    """The interfaces package's msg folder: the source tree's, else an installed share folder."""
    here = Path(__file__).resolve().parents[2] / "contact_planner_interfaces" / "msg"
    if here.is_dir():
        return here
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        d = Path(prefix) / "share" / "contact_planner_interfaces" / "msg"
        if d.is_dir():
            return d
    raise RunRecordError("the contact_planner_interfaces .msg files were not found (source tree or "
                         "AMENT_PREFIX_PATH share/contact_planner_interfaces/msg)")


_STORE = None


def typestore():
    """The ROS 2 Jazzy type store with the project's messages registered."""
    global _STORE
    if _STORE is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.ROS2_JAZZY)
        d = interfaces_msg_dir()
        types: dict = {}
        for name in PROJECT_MSGS:
            types.update(get_types_from_msg((d / f"{name}.msg").read_text(), f"contact_planner_interfaces/msg/{name}"))
        store.register(types)
        _STORE = store
    return _STORE


def _ns(t: float) -> int:
    return int(round(t * 1e9)) if math.isfinite(t) else 0


def _time(store, t: float):
    ns = _ns(t)
    return store.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(store, t: float, frame: str = ""):
    return store.types["std_msgs/msg/Header"](stamp=_time(store, t), frame_id=frame)


def _s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _f(v) -> float:
    return float(v) if v is not None else math.nan


def _cycle_msg(store, gait_id: str, c: dict, pred) -> Any:
    t = store.types["contact_planner_interfaces/msg/CycleDisplacement"]
    return t(header=_header(store, _f(c.get("end")), "cycle_start"), gait_id=gait_id,
             cycle_index=int(c.get("index", 0)), start_stamp=_time(store, _f(c.get("start"))),
             end_stamp=_time(store, _f(c.get("end"))), dx_bl=_f(c.get("dx_bl")), dy_bl=_f(c.get("dy_bl")),
             dtheta_rad=_f(c.get("dtheta_rad")), predicted_dx_bl=float(pred[0]), predicted_dy_bl=float(pred[1]),
             predicted_dtheta_rad=float(pred[2]), valid=bool(c.get("valid", False)), reason=str(c.get("reason", "")),
             max_tilt_rad=_f(c.get("max_tilt_rad")), tipped=bool(c.get("tipped", False)))


# ---------------------------------------------------------------------------- writing
def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-")[:60] or "run"


def record_folder(root: str | Path, label: str, now: float | None = None) -> Path:
    """A new folder name `<root>/<UTC stamp>-<label>` (a suffix when it exists)."""
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(time.time() if now is None else now))
    base = Path(root) / f"{stamp}-{_slug(label)}"
    p, k = base, 1
    while p.exists():
        k += 1
        p = base.with_name(f"{base.name}-{k}")
    return p


def write_run(rec: RunRecord, folder: str | Path) -> Path:
    """Write `rec` into the new folder `folder` (bag/, then summary.json); returns the folder."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=False)
    counts: dict[str, int] = {}
    with Writer(folder / BAG, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns: dict[str, Any] = {}
        for topic, typ, msg, t in _run_messages(store, rec):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=store)
            w.write(conns[topic], _ns(t), store.serialize_cdr(msg, typ))
            counts[topic] = counts.get(topic, 0) + 1
    summary = summarize(rec)
    summary["counts"] = counts
    summary["sha256"] = bag_digests(folder / BAG)
    tmp = folder / (SUMMARY + ".tmp")
    tmp.write_text(json.dumps(summary, indent=1, default=_json_default) + "\n")
    tmp.replace(folder / SUMMARY)
    return folder


def _run_messages(store, rec: RunRecord) -> Iterator[tuple[str, str, Any, float]]:
    """The record as (topic, message type, message, time s) in the bag's order: the request and robot file,
    the plan, the trajectory, joint states, poses, execution status, the evaluated cycles."""
    T = store.types
    t0 = rec.traj_stamp_s if math.isfinite(rec.traj_stamp_s) else (rec.start_s if math.isfinite(rec.start_s)
                                                                     else 0.0)
    k = len(rec.cycle_start_s) - 1
    pred = np.asarray(rec.predicted, float).reshape(-1, 3) if len(rec.predicted) else np.full((k, 3), np.nan)
    s = "std_msgs/msg/String"
    meta = {"format": FORMAT, "robot": rec.robot, "gait_id": rec.gait_id, "label": rec.label,
            "source": rec.source, "request": rec.request, "evaluation": rec.evaluation,
            "pose_topic": rec.pose_topic}
    yield "/run/request", s, T[s](data=json.dumps(meta)), t0
    yield "/run/robot_yaml", s, T[s](data=rec.robot_yaml), t0
    gp = "contact_planner_interfaces/msg/GaitPlan"
    yield "/planned_gait", gp, T[gp](
        header=_header(store, t0), gait_id=rec.gait_id, robot=rec.robot, body_length_m=float(rec.body_length_m),
        cycle_start_s=np.asarray(rec.cycle_start_s, float),
        predicted=[_cycle_msg(store, rec.gait_id, {"index": i, "valid": True, "reason": "prediction",
                                                   "dx_bl": p[0], "dy_bl": p[1], "dtheta_rad": p[2]}, p)
                   for i, p in enumerate(pred)],
        gait_json=rec.gait_json), t0
    if len(rec.traj_t):
        yield "/joint_trajectory", "trajectory_msgs/msg/JointTrajectory", _trajectory_msg(store, rec, t0), t0
    js = "sensor_msgs/msg/JointState"
    for tt, q in zip(rec.joint_t, rec.joint_q, strict=True):
        yield "/joint_states", js, T[js](header=_header(store, float(tt)), name=list(rec.joint_names),
                                         position=np.asarray(q, float), velocity=np.zeros(0),
                                         effort=np.zeros(0)), float(tt)
    ps = "geometry_msgs/msg/PoseStamped"
    for tt, p, q in zip(rec.pose_t, rec.pose_p, rec.pose_q, strict=True):
        pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                                           orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2],
                                                                                         w=q[3]))
        yield rec.pose_topic, ps, T[ps](header=_header(store, float(tt), "world"), pose=pose), float(tt)
    es = "contact_planner_interfaces/msg/ExecutionStatus"
    for st in rec.status:
        yield "/execution_status", es, T[es](
            header=_header(store, _f(st.get("t"))), state=int(st["state"]), trajectory_id=rec.gait_id,
            start_stamp=_time(store, _f(st.get("start_s"))), approach_s=_f(st.get("approach_s")),
            duration_s=_f(st.get("duration_s")), points=int(st.get("points", 0)),
            tracking_error_rad=_f(st.get("tracking_error_rad")), message=str(st.get("message", ""))), _f(st.get("t"))
    cd = "contact_planner_interfaces/msg/CycleDisplacement"
    for c in rec.cycles:
        i = int(c.get("index", 0))
        yield ("/gait_evaluation", cd, _cycle_msg(store, rec.gait_id, c, pred[i] if i < len(pred) else [math.nan] * 3),
               _f(c.get("end")))


def _trajectory_msg(store, rec: RunRecord, t0: float):
    """The record's joint trajectory as a trajectory_msgs/JointTrajectory stamped t0 (s)."""
    T = store.types
    jt, jp = "trajectory_msgs/msg/JointTrajectory", "trajectory_msgs/msg/JointTrajectoryPoint"
    dur = T["builtin_interfaces/msg/Duration"]
    pts = []
    for tt, q in zip(rec.traj_t, rec.traj_q, strict=True):
        ns = _ns(float(tt))
        pts.append(T[jp](positions=np.asarray(q, float), velocities=np.zeros(0), accelerations=np.zeros(0),
                         effort=np.zeros(0),
                         time_from_start=dur(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)))
    return T[jt](header=_header(store, t0), joint_names=list(rec.traj_names), points=pts)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def cycle_means(cycles: list[dict], tipped: bool = True) -> dict[str, float]:
    """Mean dx, dy (BL), dtheta (rad) over the valid cycles (and not tipped unless `tipped`); NaN if none."""
    ok = [c for c in cycles if c.get("valid") and (tipped or not c.get("tipped"))]
    if not ok:
        return {"dx_bl": math.nan, "dy_bl": math.nan, "dtheta_rad": math.nan, "cycles": 0}
    a = np.array([[c["dx_bl"], c["dy_bl"], c["dtheta_rad"]] for c in ok], float)
    m = a.mean(0)
    return {"dx_bl": float(m[0]), "dy_bl": float(m[1]), "dtheta_rad": float(m[2]), "cycles": len(ok)}


def summarize(rec: RunRecord) -> dict[str, Any]:
    """The summary.json content of a record."""
    pred = np.asarray(rec.predicted, float).reshape(-1, 3)
    return {"format": FORMAT, "robot": rec.robot, "gait_id": rec.gait_id, "label": rec.label, "source": rec.source,
            "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "bag": BAG, "storage": "mcap",
            "cycles_planned": len(rec.cycle_start_s) - 1, "driver": rec.end_state,
            "driver_message": next((s.get("message", "") for s in reversed(rec.status) if s.get("message")), ""),
            "cycles": [{k: c.get(k) for k in CYCLE_KEYS} for c in rec.cycles], "mean": cycle_means(rec.cycles),
            "predicted_mean": ({k: float(v) for k, v in zip(("dx_bl", "dy_bl", "dtheta_rad"),
                                                             np.nanmean(pred, 0), strict=True)}
                               if len(pred) and np.isfinite(pred).any() else None),
            "joint_states": len(rec.joint_t), "poses": len(rec.pose_t)}


# ---------------------------------------------------------------------------- reading
def read_summary(folder: str | Path) -> dict[str, Any]:
    """summary.json of a record folder; RunRecordError when it is missing or not JSON."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RunRecordError(f"{folder}: no such run record (not a folder)")
    p = folder / SUMMARY
    if not p.is_file():
        raise RunRecordError(f"{folder}: no {SUMMARY}: the record was not completed (the recording stopped "
                             f"before the end) or this is not a run record")
    try:
        data = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunRecordError(f"{folder}: {SUMMARY} is corrupt ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise RunRecordError(f"{folder}: {SUMMARY} is not a run record summary of format {FORMAT}")
    return data


def bag_digests(bag: Path) -> dict[str, str]:
    """sha256 of every file in the bag folder, by name (the summary keeps them: a damaged bag is found)."""
    import hashlib

    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(bag.iterdir()) if p.is_file()}


def read_run(folder: str | Path) -> RunRecord:
    """The record in `folder` (its bag is the data; the summary is checked against it)."""
    folder = Path(folder)
    summary = read_summary(folder)
    bag = folder / BAG
    _check_digests(folder, bag, summary)
    rows = _bag_rows(folder, bag, summary)
    if "/run/request" not in rows or "/planned_gait" not in rows:
        raise RunRecordError(f"{folder}: the bag has no /run/request or /planned_gait: not a run record")
    meta = json.loads(rows["/run/request"][0][1].data)
    plan = rows["/planned_gait"][0][1]
    rec = RunRecord(robot=plan.robot, gait_id=plan.gait_id, label=meta.get("label", ""),
                    body_length_m=float(plan.body_length_m), cycle_start_s=np.asarray(plan.cycle_start_s, float),
                    predicted=np.array([[c.predicted_dx_bl, c.predicted_dy_bl, c.predicted_dtheta_rad]
                                        for c in plan.predicted], float).reshape(-1, 3),
                    gait_json=plan.gait_json, request=meta.get("request") or {},
                    evaluation=meta.get("evaluation") or {}, source=meta.get("source", ""),
                    pose_topic=meta.get("pose_topic", POSE_TOPIC), summary=summary, path=folder)
    rec.traj_stamp_s = _s(plan.header.stamp)
    if "/run/robot_yaml" in rows:
        rec.robot_yaml = rows["/run/robot_yaml"][0][1].data
    if "/joint_trajectory" in rows:
        jt = rows["/joint_trajectory"][0][1]
        rec.traj_names = list(jt.joint_names)
        rec.traj_t = np.array([_s(p.time_from_start) for p in jt.points], float)
        rec.traj_q = np.array([np.asarray(p.positions, float) for p in jt.points], float).reshape(
            len(jt.points), len(rec.traj_names))
    _read_tracks(rec, rows)
    rec.status = [{"t": _s(m.header.stamp), "state": int(m.state), "start_s": _s(m.start_stamp),
                   "approach_s": m.approach_s, "duration_s": m.duration_s, "points": int(m.points),
                   "tracking_error_rad": m.tracking_error_rad, "message": m.message}
                  for _t, m in rows.get("/execution_status", [])]
    rec.cycles = [{"index": int(m.cycle_index), "start": _s(m.start_stamp), "end": _s(m.end_stamp), "dx_bl": m.dx_bl,
                   "dy_bl": m.dy_bl, "dtheta_rad": m.dtheta_rad, "valid": bool(m.valid), "reason": m.reason,
                   "max_tilt_rad": m.max_tilt_rad, "tipped": bool(m.tipped)}
                  for _t, m in rows.get("/gait_evaluation", [])]
    return rec


def _check_digests(folder: Path, bag: Path, summary: dict[str, Any]) -> None:
    """The bag is closed (metadata.yaml) and each file has the sha256 the summary wrote, else RunRecordError."""
    if not (bag / "metadata.yaml").is_file():
        raise RunRecordError(f"{folder}: {BAG}/metadata.yaml is missing: the bag is truncated (not closed)")
    want_sha = summary.get("sha256") or {}
    have_sha = bag_digests(bag)
    for name, digest in want_sha.items():
        if name not in have_sha:
            raise RunRecordError(f"{folder}: {BAG}/{name} is missing: the bag is truncated")
        if have_sha[name] != digest:
            try:
                size = (bag / name).stat().st_size
            except OSError:
                size = -1
            raise RunRecordError(f"{folder}: {BAG}/{name} ({size} bytes) is truncated or corrupt: its sha256 is not "
                                 f"the one written in {SUMMARY}")


def _bag_rows(folder: Path, bag: Path, summary: dict[str, Any]) -> dict[str, list]:
    """topic -> [(message type, message)] of the bag, in order; each topic has the count the summary wrote."""
    from rosbags.rosbag2 import Reader

    store = typestore()
    rows: dict[str, list] = {}
    try:
        with Reader(bag) as r:
            for conn, _ts, raw in r.messages():
                rows.setdefault(conn.topic, []).append((conn.msgtype, store.deserialize_cdr(raw, conn.msgtype)))
    except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds on a damaged file; all mean the same
        raise RunRecordError(f"{folder}: the bag is truncated or corrupt ({type(exc).__name__}: {exc})") from None
    counts = {k: len(v) for k, v in rows.items()}
    want = summary.get("counts") or {}
    short = {k: (counts.get(k, 0), n) for k, n in want.items() if counts.get(k, 0) != n}
    if short:
        k, (have, n) = next(iter(short.items()))
        raise RunRecordError(f"{folder}: the bag is truncated: {k} has {have} of the {n} messages the summary "
                             f"counts")
    return rows


def _read_tracks(rec: RunRecord, rows: dict[str, list]) -> None:
    """The joint readings (those with the first message's joints) and the capture's poses into rec."""
    js = [m for _t, m in rows.get("/joint_states", [])]
    if js:
        rec.joint_names = list(js[0].name)
        keep = [m for m in js if list(m.name) == rec.joint_names and len(m.position) == len(rec.joint_names)]
        rec.joint_t = np.array([_s(m.header.stamp) for m in keep], float)
        rec.joint_q = np.array([np.asarray(m.position, float) for m in keep], float).reshape(len(keep), -1)
    poses = [m for _t, m in rows.get(rec.pose_topic, [])]
    rec.pose_t = np.array([_s(m.header.stamp) for m in poses], float)
    rec.pose_p = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in poses],
                          float).reshape(-1, 3)
    rec.pose_q = np.array([[m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w]
                           for m in poses], float).reshape(-1, 4)


def list_runs(root: str | Path) -> list[tuple[Path, dict[str, Any] | None, str]]:
    """Every record folder under `root` (recursively, sorted): (folder, summary or None, error or '')."""
    root = Path(root)
    if (root / SUMMARY).is_file() or (root / BAG).is_dir():
        found = [root]
    else:
        found = sorted({p.parent for p in root.glob(f"**/{SUMMARY}")}
                       | {p.parent for p in root.glob(f"**/{BAG}") if p.is_dir()})
    out: list[tuple[Path, dict[str, Any] | None, str]] = []
    for f in found:
        try:
            out.append((f, read_summary(f), ""))
        except RunRecordError as exc:
            out.append((f, None, str(exc)))
    return out


def find_record(root: str | Path, gait_id: str) -> Path | None:
    """The complete record of `gait_id` under `root` (the newest if several), or None."""
    hits = [f for f, s, _e in list_runs(root) if s is not None and s.get("gait_id") == gait_id]
    return hits[-1] if hits else None


# ---------------------------------------------------------------------------- offline evaluation
def evaluate_record(rec: RunRecord, limits=None) -> list:
    """The record's cycles re-evaluated with the evaluation core (evaluation.RunEvaluator), fed as the
    evaluation node is: joint states and poses in stamp order, the run started at the driver's start
    stamp with the plan's cycle times and ended by the driver's end state. Returns CycleReports.

    limits: EvaluationLimits (default: the record's evaluation settings, else the defaults)."""
    ev_cfg = rec.evaluation or {}
    if limits is None:
        keys = {f for f in EvaluationLimits.__dataclass_fields__}
        kw = {k: float(v) for k, v in ev_cfg.items() if k in keys}
        if "max_tilt_deg" in ev_cfg:
            kw["max_tilt_rad"] = math.radians(float(ev_cfg["max_tilt_deg"]))
        limits = EvaluationLimits(**kw)
    start = rec.start_s
    if not math.isfinite(start):
        raise RunRecordError(f"{rec.path or rec.gait_id}: the driver never started the trajectory "
                             f"({rec.end_state}): nothing to evaluate")
    ev = RunEvaluator(rec.body_length_m, up=parse_up_axis(ev_cfg.get("up_axis", "z")), limits=limits,
                      min_servo_motion_rad=float(ev_cfg.get("min_servo_motion_rad", DEFAULT_MIN_SERVO_MOTION_RAD)))
    pred = np.asarray(rec.predicted, float).reshape(-1, 3)
    reports = list(ev.start_run(rec.gait_id, start, rec.cycle_start_s,
                                pred if len(pred) == len(rec.cycle_start_s) - 1 else None, rec.body_length_m))
    events: list[tuple[float, int, int]] = []  # (t, kind order, index): joints before poses at one stamp
    events += [(float(t), 0, i) for i, t in enumerate(rec.joint_t)]
    events += [(float(t), 1, i) for i, t in enumerate(rec.pose_t)]
    ends = [s for s in rec.status if s["state"] in (FINISHED, ABORTED, STOPPED) and s["t"] >= start - 1.0]
    events += [(float(s["t"]), 2, i) for i, s in enumerate(ends)]
    for t, kind, i in sorted(events):
        if kind == 0:
            ev.add_joints(t, rec.joint_q[i])
        elif kind == 1:
            reports += ev.add_pose(t, rec.pose_p[i], rec.pose_q[i])[0]
        else:
            s = ends[i]
            why = STATE_NAMES[s["state"]] + (f": {s['message']}" if s.get("message") else "")
            reports += ev.stop_run(rec.gait_id, None if s["state"] == FINISHED else t, why)
    reports += ev.tick(math.inf)
    return reports


def report_dict(r) -> dict[str, Any]:
    """A CycleReport as a record's cycle dict (CYCLE_KEYS)."""
    return {"index": r.index, "start": r.start, "end": r.end, "dx_bl": r.dx_bl, "dy_bl": r.dy_bl,
            "dtheta_rad": r.dtheta_rad, "valid": r.valid, "reason": r.reason, "max_tilt_rad": r.max_tilt_rad,
            "tipped": r.tipped}


# ---------------------------------------------------------------------------- records made offline
def record_from_tracks(robot, label: str, cycle_start_s, traj_names: list[str], traj_t, traj_q,
                       joint_t, joint_q, pose_track, predicted=None, start_s: float = 100.0,
                       pose_rate_hz: float = 60.0, joint_rate_hz: float = 10.0, source: str = "synthetic",
                       evaluation: dict | None = None, gait_json: str = "", request: dict | None = None,
                       pose_noise_m: float = 0.0, seed: int = 0) -> RunRecord:
    """A run record as the executor would write it, from an offline run (a simulator, a MuJoCo rollout).

    joint_t (N,), joint_q (N, J) in traj_names order: the joint angles (rad, s from the trajectory's time
    0), resampled at joint_rate_hz as the driver reads them; pose_track (P, 4): t (s from time 0), x, y (m),
    theta (rad), resampled at pose_rate_hz as the capture's z-up poses (plus Gaussian noise of pose_noise_m
    on x and y, seeded). The driver's statuses say it started at start_s and finished; the record's live
    cycles are the evaluation core's (evaluate_record) of these poses.
    """
    edges = np.asarray(cycle_start_s, float)
    end = float(edges[-1])
    rng = np.random.default_rng(seed)
    jt = np.arange(0.0, end + 0.5, 1.0 / joint_rate_hz)
    jq = np.stack([np.interp(jt, joint_t, np.asarray(joint_q)[:, j]) for j in range(np.shape(joint_q)[1])], -1)
    track = np.asarray(pose_track, float)
    pt = np.arange(-0.5, end + 0.5, 1.0 / pose_rate_hz)
    xy = np.stack([np.interp(pt, track[:, 0], track[:, k]) for k in (1, 2, 3)], -1)
    xy[:, :2] += rng.normal(0.0, pose_noise_m, (len(pt), 2)) if pose_noise_m > 0 else 0.0
    poses = [spatial_pose(float(x), float(y), float(th), "z", 0.05) for x, y, th in xy]
    if track.shape[1] >= 6:  # the body's up axis: the capture's orientation tilts with it
        up = np.stack([np.interp(pt, track[:, 0], track[:, k]) for k in (4, 5)], -1)
        poses = [(p, quaternion_product(tilt_quaternion(float(a), float(b)), q)) for (p, q), (a, b) in zip(poses, up,
                                                                                                       strict=True)]
    k = len(edges) - 1
    pred = np.full((k, 3), np.nan) if predicted is None else np.asarray(predicted, float).reshape(k, 3)
    rec = RunRecord(robot=robot.name, gait_id=f"{int(start_s)}.000000000", label=label,
                    body_length_m=float(robot.body_length), cycle_start_s=edges, predicted=pred,
                    gait_json=gait_json, request=request or {}, evaluation=evaluation or {"up_axis": "z"},
                    robot_yaml=Path(robot.source).read_text() if robot.source else "",
                    traj_names=list(traj_names), traj_t=np.asarray(traj_t, float), traj_q=np.asarray(traj_q, float),
                    traj_stamp_s=start_s - 1.0, joint_names=list(traj_names), joint_t=start_s + jt, joint_q=jq,
                    pose_t=start_s + pt, pose_p=np.array([p for p, _ in poses]).reshape(-1, 3),
                    pose_q=np.array([q for _, q in poses]).reshape(-1, 4), source=source,
                    status=[{"t": start_s - 1.0, "state": 0, "start_s": 0.0, "duration_s": end},
                            {"t": start_s, "state": STARTED, "start_s": start_s, "duration_s": end},
                            {"t": start_s + end, "state": FINISHED, "start_s": start_s, "duration_s": end}])
    rec.cycles = [report_dict(r) for r in evaluate_record(rec)]
    return rec
