"""`compasscal flight` on a CSV imports neither scipy.spatial nor scipy.linalg (~0.3 s each of start-up on the 2-core
machine; issue 23): the attitude is held as quaternion arrays (geometry.quaternions) and the yaw knots' system is
solved by reference.solve_tridiagonal. Run in a fresh interpreter, as a user runs the command."""

from __future__ import annotations

import json
import subprocess
import sys


def test_flight_on_a_csv_never_imports_scipy_spatial_or_linalg(tmp_path):
    from compasscal.simulation.flight import write_flight_csv

    csv, _ = write_flight_csv(tmp_path / "f.csv", seed=3, duration_s=120.0)
    script = ("import sys, json\n"
              "from compasscal.cli.main import main\n"
              f"code = main(['flight', {str(csv)!r}, '--date', '2026-06-01', '-o', {str(tmp_path / 'cal.json')!r}, "
              "'-q'])\n"
              "print(json.dumps([code, sorted(m for m in sys.modules if m.startswith(('scipy.spatial', "
              "'scipy.linalg')))]))\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    code, loaded = json.loads(out.stdout.strip().splitlines()[-1])
    assert code == 0 and (tmp_path / "cal.json").exists()
    assert loaded == []
