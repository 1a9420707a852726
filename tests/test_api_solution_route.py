"""docs/api.md, "From a Solution to the controller": the documented example runs, and the
compiled runtime's emulated plant follows the predicted trajectory (19) of the discrete law
(the ZOH model is exact for a control held over each period)."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_solution_route_example_runs(tmp_path):
    text = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    section = text.split("## From a Solution to the controller", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    script = tmp_path / "route.py"
    script.write_text(code, encoding="utf-8")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300, check=False, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    m = re.search(r"max \|ytrue - y\*\| = (\S+) m", out.stdout)
    assert m, out.stdout
    assert float(m.group(1)) < 1e-9  # metres, on a 50 mm move
