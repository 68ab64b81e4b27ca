"""The escort-env command: demo, bench, and errors."""

import json
import subprocess
import sys

from escort_env.cli import main


def test_demo_prints_a_summary(capsys):
    assert main(["demo", "--duration", "1.0"]) == 0
    out = capsys.readouterr().out
    assert "escort_env demo" in out and "hov" in out and "state finite: True" in out


def test_bench_reports_rates(tmp_path, capsys):
    path = tmp_path / "new_dir" / "bench.json"
    assert main(["bench", "--scenes", "1", "4", "--min-time", "0.05", "--json", str(path)]) == 0
    report = json.loads(path.read_text())
    assert [r["num_scenes"] for r in report["results"]] == [1, 4]
    assert all(r["vehicle_steps_per_s"] > 0 for r in report["results"])
    assert "vehicle-steps/s" in capsys.readouterr().out


def test_console_script_entry_point():
    out = subprocess.run([sys.executable, "-m", "escort_env.cli", "--help"], capture_output=True, text=True, check=True)
    assert "demo" in out.stdout and "bench" in out.stdout
