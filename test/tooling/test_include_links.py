"""tools/include_links.sh: the wheels' machine-wide include links survive deleting the checkout that made them."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "include_links.sh"
PY_LINK = "include/python3.11"
NP_LINK = "lib/python3.11/site-packages/numpy/_core/include"


def _run(link_root, env=None):
    return subprocess.run(["bash", str(SCRIPT), sys.executable, str(link_root)], capture_output=True, text=True,
                          timeout=60, env=dict(os.environ, **(env or {})))


def test_links_point_outside_the_checkout_and_repair_dangling_ones(tmp_path):
    root = tmp_path / "opt"
    (root / NP_LINK).parent.mkdir(parents=True)
    (root / NP_LINK).symlink_to(tmp_path / "deleted-checkout" / ".venv" / "numpy-include")  # dangling
    out = _run(root)
    assert out.returncode == 0, out.stderr
    for link, header in ((PY_LINK, "Python.h"), (NP_LINK, "numpy/arrayobject.h")):
        path = root / link
        assert path.is_symlink() and (path / header).is_file()
        target = path.resolve()
        assert ROOT.resolve() not in target.parents and Path(sys.prefix).resolve() not in target.parents
    first = os.readlink(root / NP_LINK)
    assert _run(root).returncode == 0 and os.readlink(root / NP_LINK) == first  # idempotent


def test_deleting_the_checkout_leaves_the_links_working(tmp_path):
    # a checkout whose venv holds numpy 9.9.9's headers: link from it, then delete it
    site = tmp_path / "checkout" / ".venv" / "site"
    inc = site / "numpy" / "_core" / "include"
    (inc / "numpy").mkdir(parents=True)
    (inc / "numpy" / "arrayobject.h").write_text("/* numpy 9.9.9 */\n")
    (site / "numpy" / "__init__.py").write_text(f"__version__ = '9.9.9'\ndef get_include():\n    return {str(inc)!r}\n")
    root = tmp_path / "opt"
    out = _run(root, {"PYTHONPATH": str(site)})
    assert out.returncode == 0, out.stderr
    subprocess.run(["rm", "-rf", str(tmp_path / "checkout")], check=True)
    assert (root / NP_LINK / "numpy" / "arrayobject.h").read_text() == "/* numpy 9.9.9 */\n"
    assert (root / PY_LINK / "Python.h").is_file()
