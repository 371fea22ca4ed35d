"""Gait library: true-model gaits found once (free-path search, minutes), served again in milliseconds.

One JSON file per request key under `<cache>/gait_library/` (cache.cache_dir)
or a folder the user names. The key holds what the gait depends on: the
robot (name and its model hash), direction, switches, rotation bound,
stable margin, load model, objective, cycle period and the path request
(a spec such as "circle:90" or "optimise"). The file holds the key, the path
(to/from dict), the stance table per segment and the plan's report (simulated
displacement, stability, direction), so a served gait can be re-simulated.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from contact_planner.core import cache
from contact_planner.core.cache import cache_dir
from contact_planner.core.robot import RobotModel

KEY_FIELDS = ("direction", "switches", "max_rotation", "stable", "loads", "objective", "period_s", "path")


def library_dir(path: str | Path | None = None) -> Path:
    return Path(path) if path else cache_dir() / "gait_library"


def request_key(robot: RobotModel, **fields) -> dict:
    unknown = set(fields) - set(KEY_FIELDS)
    if unknown:
        raise ValueError(f"unknown library key fields {sorted(unknown)} (known: {', '.join(KEY_FIELDS)})")
    model = cache.key(robot.cache_key(), 12)
    return {"robot": robot.name, "robot_model": model,
            **{k: (float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and k != "switches"
                   else v) for k, v in sorted(fields.items())}}


def _file(key: dict, folder: Path) -> Path:
    """`<robot>-<direction>-<hash of the key>.json` (cache.cache_file: sanitised, inside `folder`)."""
    return cache.cache_file(folder, (key["robot"], key.get("direction", "x")), cache.key(key), ".json")


def store(robot: RobotModel, key: dict, path_dict: dict, stance: np.ndarray, report: dict,
          folder: str | Path | None = None) -> Path:
    """Write one library entry (atomic rename); returns its file."""
    f = _file(key, library_dir(folder))
    entry = {"key": key, "path": path_dict, "legs": list(robot.leg_names),
             "stance": np.asarray(stance, bool).astype(int).tolist(), "report": report}
    return cache.write_text_atomic(f, json.dumps(entry, indent=1, default=float))


def lookup(key: dict, folder: str | Path | None = None) -> dict | None:
    """The entry for a key, or None; a damaged file is reported, not served."""
    f = _file(key, library_dir(folder))
    if not f.exists():
        return None
    try:
        entry = json.loads(f.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"gait library entry {f.name} is unreadable ({type(exc).__name__})") from None
    if entry.get("key") != key:
        raise ValueError(f"gait library entry {f.name} does not match its key")
    return entry


def entries(folder: str | Path | None = None) -> list[dict]:
    """Every entry's key and headline numbers (for listing)."""
    d = library_dir(folder)
    out = []
    for f in sorted(d.glob("*.json")) if d.exists() else []:
        try:
            e = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        rep = e.get("report", {})
        out.append({"file": str(f), **e.get("key", {}), "along_bl": rep.get("along_bl"),
                    "rotation_rad": rep.get("simulated", {}).get("dtheta_rad")})
    return out
