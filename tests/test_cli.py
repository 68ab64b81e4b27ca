"""The escort-env command: demo, bench, and errors."""

import json
import subprocess
import sys

from escort_env.tools.cli import main


def test_demo_prints_metrics_and_writes_figures(tmp_path, capsys):
    assert main(["demo", "--duration", "3.0", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "escort-env demo: spiral" in out and "form. RMSE m" in out
    for name in ("trajectories.png", "performance.png", "escort.gif", "metrics.json"):
        assert (tmp_path / name).stat().st_size > 0
    assert json.loads((tmp_path / "metrics.json").read_text())["collisions"] == 0


def test_bench_reports_rates(tmp_path, capsys):
    path = tmp_path / "new_dir" / "bench.json"
    assert main(["bench", "--scenes", "1", "4", "--min-time", "0.05", "--no-memory", "--json", str(path)]) == 0
    report = json.loads(path.read_text())
    assert [r["num_scenes"] for r in report["results"]] == [1, 4]
    assert all(
        r["physics"]["vehicle_steps_per_s"] > 0 and r["expert"]["vehicle_steps_per_s"] > 0 for r in report["results"]
    )
    assert report["single_env"]["parallel_env"]["seconds_per_step"] > 0 and report["machine"]["blas"]
    out = capsys.readouterr().out
    assert "veh-steps/s" in out and "EscortParallelEnv.step" in out
    assert "loop/phys" in out and "act/phys" in out  # the expert's own share beside the whole loop's
    # like with like: our whole environment step, and the residual environment's, beside the peers'
    for r in report["results"]:
        assert r["vec_env"]["agent_steps_per_s"] > 0 and r["residual_env"]["agent_steps_per_s"] > 0
        for peer in ("vmas_navigation", "vmas_simple_spread"):
            assert "agent_steps_per_s" in r[peer] or "not installed" in r[peer]["unavailable"]  # never a silent gap
    mpe = report["single_env"]["mpe2_simple_spread"]
    assert "agent_steps_per_s" in mpe or "unavailable" in mpe
    parts = report["profile"]["seconds_per_step"]
    assert parts["whole step"] > 0 and 0 < parts["physics (Sim.step)"] < parts["whole step"]
    assert "where EscortVecEnv.step's time goes" in out
    expert = report["residual_profile"]["seconds_per_step"]
    assert 0 < expert["expert (RG-SAPF act)"] < expert["whole step"] and "the rest (fronts, resets, infos)" in expert
    assert "where the residual environment's step's time goes" in out
    assert isinstance(report["machine"]["compiled_kernels"], bool) and report["machine"]["kernel_threads"] >= 1


def test_console_script_entry_point():
    out = subprocess.run(
        [sys.executable, "-m", "escort_env.tools.cli", "--help"], capture_output=True, text=True, check=True
    )
    assert "demo" in out.stdout and "bench" in out.stdout


def test_compare_prints_the_papers_table(capsys):
    assert main(["compare", "--scenario", "pool_triangle", "--set", "duration=2", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "RG-APF" in out and "paper SAPF" in out and "99.04" in out
