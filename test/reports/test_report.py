"""The reproduction command on a small grid (11 x 11 for both robots, in-process): report, tables, every figure,
and the paper's checks, which hold on this grid as on the robots' default ones (`contact-planner reproduce`)."""

import json
import struct

from cli_support import run_cli


def _png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_reproduce_writes_report_and_figures(tmp_path):
    out = tmp_path / "rep"
    proc = run_cli("reproduce", "--out", str(out), "--grid", "7", "--trials", "2", "--no-physics")
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = (out / "report.md").read_text()
    for heading in ("### hexapod forward", "### hexapod lateral", "### centipede lateral", "## Checks",
                    "## The centipede hypothesis", "## Robustness under execution noise",
                    "## Beyond the paper: planning on the true model"):
        assert heading in report
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reality_gap"] == [] and "## The reality gap" not in report  # left out (test_physics has it)
    expected = {"connection_field": (1760, 462), "gaits": (1650, 550), "displacement": (1650, 440),
                "tracks": (660, 660)}
    assert set(summary["figures"]) == set(expected)
    for name, path in summary["figures"].items():
        assert (out / path.split("/")[-1]).stat().st_size > 5000
        assert _png_size(path) == expected[name], name
        assert f"]({path.split('/')[-1]})" in report
    rows = summary["studies"][1]["rows"]
    assert [r["n0"] for r in rows] == [2, 3, 4, 5, 6]
    assert all(r["convergence_bl"] < 1e-4 for r in rows)
    assert len(summary["checks"]) == 4 and all(c["pass"] for c in summary["checks"]), summary["checks"]
    assert "supported" in report and isinstance(summary["centipede_hypothesis"]["supported"], bool)
    beyond = summary["beyond_the_paper"]
    cases = {(r["case"], r["direction"]) for r in beyond["rows"]}
    assert {("circle 60", "lateral"), ("circle 90", "forward"), ("free", "lateral"), ("free", "forward")} <= cases
    for r in beyond["rows"]:
        assert abs(r["rotation_rad"]) <= 0.05 + 1e-9 and abs(r["direction_error_deg"]) <= 2.0, r
        if "recorded_bl" in r:  # a library gait replays to the value recorded when it was planned
            assert r["admissible"] and abs(r["along_bl"] - r["recorded_bl"]) < 1e-4, r
