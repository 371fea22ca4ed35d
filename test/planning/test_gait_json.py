"""A replayed gait_json is checked like a robot file: every malformed input is a ValueError naming the field."""

import copy
import json
import math

import pytest

from contact_planner.execution.executed_plan import MAX_GAIT_JSON_CHARS, build_execution, result_from_json
from contact_planner.planning.request import PlanRequest


@pytest.fixture(scope="module")
def good(planner):
    res = planner.plan(PlanRequest(direction="lateral", contact_switches=2, pair=True))
    return build_execution(planner.robot, res).gait_json()


def _set(d, path, value):
    d = copy.deepcopy(d)
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is _DEL:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


_DEL = object()


def bad_inputs(good: str) -> list[tuple[str, str]]:
    """(input, the field its error must name) for the kinds of bad gait_json tried."""
    g = json.loads(good)
    n = len(g["labels"])
    edits = [
        (("samples",), float("inf"), "samples"), (("samples",), "abc", "samples"), (("samples",), 10**400, "samples"),
        (("pair",), "x", "pair"), (("pair",), [1], "pair"), (("cycles",), [1], "cycles"),
        (("cycles",), "abc", "cycles"),
        (("cycles",), -1, "cycles"), (("cycles",), 10**9, "cycles"), (("cycles",), 1.5, "cycles"),
        (("patterns",), [["x"] * 6] * 6, "patterns"), (("patterns",), [[True] * 5], "patterns"),
        (("patterns",), [], "patterns"), (("patterns",), [[1, 0, 1, 0, 1, 0]], "patterns"),
        (("patterns",), [[False] * 6] * len(g["patterns"]), "patterns"),
        (("legs",), ["x"] * 6, "legs"), (("legs",), "L1", "legs"), (("legs",), g["legs"][::-1], "legs"),
        (("labels",), [0] * (n - 1), "labels"), (("labels",), [99] * n, "labels"), (("labels",), [-1] * n, "labels"),
        (("labels",), ["0"] * n, "labels"), (("labels",), [True] * n, "labels"), (("labels",), None, "labels"),
        (("predicted", "dx_bl"), float("nan"), "predicted"), (("predicted", "dy_bl"), "1", "predicted"),
        (("predicted",), [1, 2, 3], "predicted"), (("predicted",), _DEL, "predicted"),
        (("path", "kind"), "spiral", "path.kind"), (("path", "samples"), 3, "path.samples"),
        (("path", "samples"), 10**7, "path.samples"), (("path", "radius_rad"), -1.0, "path.radius_rad"),
        (("path", "radius_rad"), float("inf"), "path.radius_rad"), (("path", "radius_rad"), "0.5", "path.radius_rad"),
        (("path", "centre_rad"), [0.0], "path.centre_rad"), (("path",), "circle:30", "path"),
        (("path",), None, "path"), (("extra",), 1, "gait_json.extra"), (("robot",), "centipede", "robot"),
        (("robot",), "x" * 10**5, "robot"),
        (("robot",), 5, "robot"), (("direction",), "sideways", "direction"), (("direction",), None, "direction"),
        (("objective",), float("inf"), "objective"), (("objective",), "best", "objective"),
        (("notes",), [1], "notes"), (("notes",), {str(k): k for k in range(1000)}, "notes"),
        (("solver",), {"a": 1}, "solver"), (("solve_time_s",), None, "solve_time_s"),
        (("pair", "partner"), "x", "pair.partner"), (("pair", "partner", "labels"), [99] * n, "pair.partner.labels"),
        (("pair", "partner", "legs"), ["x"] * 6, "pair.partner.legs"), (("pair", "kind"), {"a": 1}, "pair.kind"),
    ]
    # a non-finite number is written NaN / Infinity, which strict JSON refuses before any field is read
    out = [(json.dumps(_set(g, path, v)), "JSON allows" if isinstance(v, float) and not math.isfinite(v) else field)
           for path, v, field in edits]
    out += [("[" * 10**7, "gait_json"), ("[" * 100_000 + "]" * 100_000, "gait_json"), ("{" * 50_000, "gait_json"),
            ("{not json", "gait_json"), ("", "gait_json"), ("null", "gait_json"), ("[]", "gait_json"),
            ("1e999", "gait_json"), ('"gait"', "gait_json"),
            (json.dumps(_set(g, ("samples",), "MARK")).replace('"MARK"', "Infinity"), "gait_json"),
            (good.replace('"dx_bl": ', '"dx_bl": NaN, "x": ', 1), "gait_json"),
            (good[:-1] + ', "pad": "' + "x" * (10 * 10**6) + '"}', "gait_json"),
            (good[:-1] + ', "n": 1' + "0" * 5000 + "}", "gait_json"),
            (json.dumps(_set(g, ("cycles",), "MARK")).replace('"MARK"', "1" + "0" * 5000), "gait_json")]
    return out


def test_the_good_gait_replays(planner, good):
    res = result_from_json(planner.robot, good)
    assert res.partner is not None and res.gait.samples == len(json.loads(good)["labels"])


def test_every_bad_gait_json_is_refused_with_a_short_error_naming_the_field(planner, good):
    tried = bad_inputs(good)
    clean = []
    for text, field in tried:
        assert text != good
        with pytest.raises(ValueError) as exc:
            result_from_json(planner.robot, text)
        msg = str(exc.value)
        assert "gait_json" in msg and field in msg and len(msg) < 300, (field, msg[:400])
        clean.append(field)
    print(f"gait_json: {len(tried)} bad inputs tried, {len(clean)} refused with the field named")
    assert len(clean) == len(tried) and MAX_GAIT_JSON_CHARS <= 1_000_000
