"""Run folders that survive damage and concurrency: verified checkpoints with fallback, a lock,
no half-made folder after a failed start, one-line CLI errors."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training.runs import RunLock, checkpoint_step, checkpoints, intact_checkpoint, load_policy, verify_policy_folder
from training.train import TrainConfig, train

ROOT = Path(__file__).resolve().parents[1]


def _tiny(tmp_path: Path, **changes) -> TrainConfig:
    base = dict(
        num_scenes=1,
        episode_seconds=1.0,
        eval_every=0,
        n_steps=16,
        batch_size=64,
        n_epochs=1,
        checkpoint_every=128,
        keep_checkpoints=3,
        total_steps=128 * 4,
        progress_bar=False,
        torch_threads=1,
        out=str(tmp_path / "run"),
    )
    return TrainConfig(**{**base, **changes})


def _step(folder: Path) -> int:
    return json.loads((folder / "state.json").read_text())["num_timesteps"]


@pytest.mark.parametrize(
    "damage",
    ["truncate model.zip", "truncate vecnormalize.npz", "break state.json", "delete model.zip"],
)
def test_resume_skips_a_damaged_newest_checkpoint_for_the_newest_intact_one(tmp_path, damage, capsys):
    cfg = _tiny(tmp_path)
    train(cfg)
    done = checkpoints(cfg.out)
    assert len(done) >= 2 and all(verify_policy_folder(c) is None for c in done)
    newest, previous = done[-1], done[-2]
    action, name = damage.split(" ")
    path = newest / name
    if action == "truncate":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif action == "break":
        path.write_text('{"num_timesteps": ')
    else:
        path.unlink()
    problem = verify_policy_folder(newest)
    assert problem is not None and name in problem
    capsys.readouterr()
    state = train(TrainConfig(**{**cfg.to_json(), "total_steps": cfg.total_steps + 128}), resume=True)
    printed = capsys.readouterr().out
    assert f"skipping damaged checkpoint {newest}" in printed and name in printed
    assert f"resuming {Path(cfg.out)} from step {_step(previous):,}" in printed
    assert state["num_timesteps"] >= cfg.total_steps + 128


def test_normalisation_statistics_round_trip_without_pickle(tmp_path):
    from stable_baselines3.common.vec_env import VecNormalize

    from escort_env.fronts.residual import ResidualVecEnv
    from training.runs import load_normalization, save_normalization

    venv = ResidualVecEnv(num_scenes=1, scenario="spiral", max_cycles=20)
    norm = VecNormalize(venv, clip_obs=7.0, gamma=0.9)
    norm.reset()
    for _ in range(3):
        norm.step(np.zeros((venv.num_envs, 3)))
    save_normalization(norm, tmp_path / "vecnormalize.npz")
    back = load_normalization(tmp_path, ResidualVecEnv(num_scenes=1, scenario="spiral", max_cycles=20))
    for a, b in ((back.obs_rms, norm.obs_rms), (back.ret_rms, norm.ret_rms)):
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.var, b.var)
        assert a.count == b.count
    assert (back.clip_obs, back.gamma, back.norm_reward) == (7.0, 0.9, True)


def test_a_run_folder_in_use_refuses_a_second_process_and_a_killed_holder_does_not_block(tmp_path):
    cfg = _tiny(tmp_path)
    train(cfg)
    more = TrainConfig(**{**cfg.to_json(), "total_steps": cfg.total_steps + 128})
    with RunLock(cfg.out):  # this process holds it: a second training run is refused, resumed or fresh
        with pytest.raises(ValueError, match=f"in use by process {os.getpid()}"):
            train(more, resume=True)
        with pytest.raises(ValueError, match=f"in use by process {os.getpid()}"):
            train(more)
    # another process takes the lock and is killed -9 while holding it
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from training.runs import RunLock; "
            f"lock = RunLock({cfg.out!r}).__enter__(); print('held', flush=True); time.sleep(60)",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout.readline().strip() == "held"
    with pytest.raises(ValueError, match=f"in use by process {holder.pid}"):
        train(more, resume=True)
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=10)
    assert train(more, resume=True)["num_timesteps"] >= more.total_steps  # the stale lock went with it


def test_a_failed_start_leaves_no_half_made_folder(tmp_path, monkeypatch):
    import training.train as tt

    with pytest.raises(ValueError, match="learning_rate"):
        _tiny(tmp_path, learning_rate=float("nan"))  # refused before anything is written

    def broken(cfg, venv):
        raise ValueError("the model cannot be built")

    monkeypatch.setattr(tt, "new_model", broken)  # fails after config.json is written
    cfg = _tiny(tmp_path)
    with pytest.raises(ValueError, match="cannot be built"):
        train(cfg)
    assert not Path(cfg.out).exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="cannot be built"):
        train(_tiny(tmp_path, out=str(empty)))
    assert empty.is_dir() and not any(empty.iterdir())  # the folder the user made stays, empty
    monkeypatch.undo()
    train(_tiny(tmp_path, out=str(empty)))  # and is usable for a fresh start


WRITER = """
import sys
from pathlib import Path
from stable_baselines3 import PPO
from escort_env.fronts.residual import ResidualVecEnv
from training.runs import save_policy
venv = ResidualVecEnv(num_scenes=1, scenario="spiral", max_cycles=50)
model = PPO("MlpPolicy", venv, n_steps=8, batch_size=8, device="cpu")
out = Path(sys.argv[1])
print("ready", flush=True)
for k in range(1, 21):
    save_policy(model, out / "checkpoints" / f"step_{k}", {"algo": "ppo", "num_timesteps": k, "wall_s": 0.0})
print("done", flush=True)
"""


def test_kill_minus_nine_during_checkpoint_writes_leaves_an_intact_checkpoint(tmp_path):
    rng = np.random.default_rng(16)
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    for trial in range(4):
        out = tmp_path / f"run{trial}"
        proc = subprocess.Popen(
            [sys.executable, str(script), str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True
        )
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(rng.uniform(0.05, 0.8))  # somewhere inside the 20 writes
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        found = intact_checkpoint(out, report=lambda line: None)
        written = checkpoints(out)
        if found is None:
            assert not written  # killed before the first write finished: nothing claims to be complete
            continue
        assert verify_policy_folder(found) is None
        load_policy(found)  # it loads
        newer = [c for c in written if checkpoint_step(c) > checkpoint_step(found)]
        assert all(verify_policy_folder(c) is not None for c in newer)  # the newest intact one


@pytest.mark.parametrize(
    "args, says",
    [
        (["train", "--config", "/nonexistent/config.json"], "/nonexistent/config.json"),
        (["run", "--scenario-file", "."], "is not a file"),
        (["run", "--scenario", "spiral", "--set", "duration=abc"], "Scenario.duration must be a number"),
        (["run", "--scenario", "random", "--set", "random_field.count=-1"], "RandomField.count"),
        (["train", "--episode-seconds", "inf"], "episode_seconds"),
        (["train", "--torch-threads", "-1"], "torch_threads"),
    ],
)
def test_cli_user_errors_are_one_line_and_exit_code_2(args, says):
    proc = subprocess.run(
        [sys.executable, "-m", "escort_env.tools.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("escort-env: error:") and says in lines[0]


# ---------------------------------------------------------------------------- issue 33: folders that always recover
def test_a_run_stopped_before_its_first_checkpoint_starts_again_in_place(tmp_path, capsys):
    cfg = _tiny(tmp_path, total_steps=128, checkpoint_every=128)
    run = Path(cfg.out)
    (run / "logs").mkdir(parents=True)  # what a run killed before its first checkpoint leaves
    (run / "config.json").write_text(json.dumps(cfg.to_json()))
    (run / "evaluations.csv").write_text("timesteps\n")
    with pytest.raises(ValueError, match="no complete checkpoint.*start the run afresh.*nothing to lose"):
        train(cfg, resume=True)
    train(cfg)  # a fresh start takes the folder over
    assert "restarting" in capsys.readouterr().out and checkpoints(run)
    stranger = tmp_path / "documents"
    stranger.mkdir()
    (stranger / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="is not empty"):  # a folder that is not a run's is never cleaned
        train(_tiny(tmp_path, out=str(stranger)))
    assert (stranger / "notes.txt").read_text() == "mine"


def test_a_run_stopped_while_replacing_best_gets_it_back_and_leftovers_go(tmp_path, capsys):
    from training.runs import recover_policy_folders

    cfg = _tiny(tmp_path)
    train(cfg)
    run = Path(cfg.out)
    os.replace(run / "final", run / f".final.old{os.getpid()}")  # killed between the two renames
    (run / ".best.tmp123").mkdir()  # a half-written copy
    (run / "checkpoints" / "step_final").mkdir()  # a stray folder
    recover_policy_folders(run)
    said = capsys.readouterr().out
    assert (run / "final" / "model.zip").is_file() and verify_policy_folder(run / "final") is None
    assert "recovered" in said and "removed" in said and not list(run.glob(".*.tmp*")) + list(run.glob(".*.old*"))
    with pytest.warns(UserWarning, match="step_final"):
        assert all(p.name != "step_final" for p in checkpoints(run))
    cfg2 = TrainConfig(**{**cfg.to_json(), "total_steps": cfg.total_steps + 128})
    with pytest.warns(UserWarning, match="step_final"):
        train(cfg2, resume=True)  # the stray folder is ignored, not an int() traceback
