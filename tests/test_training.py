"""escort-env train / evaluate: kill and resume with the same step count, atomic checkpoints,
VecNormalize statistics and SAC's replay buffer restored, the evaluation table and plots."""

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

from training import evaluate as ev
from training.runs import checkpoint_step, latest_checkpoint, load_policy, policy_config, read_evaluations, save_policy
from training.train import TrainConfig, train

ROOT = Path(__file__).resolve().parents[1]

TINY = (
    "--num-scenes 2 --episode-seconds 2 --n-steps 16 --batch-size 128 --n-epochs 1 --eval-every 512 "
    "--eval-seeds 50 51 --eval-seconds 3 --checkpoint-every 256 --no-progress-bar --torch-threads 1"
).split()


def tiny(tmp_path: Path, name: str, **changes) -> TrainConfig:
    """A run of a few hundred timesteps, no evaluation, into ``tmp_path / name``."""
    base = {"num_scenes": 1, "episode_seconds": 1.0, "eval_every": 0, "progress_bar": False}
    return TrainConfig(**{**base, **changes, "out": str(tmp_path / name)})


def strict_json(path: Path):
    """``path`` parsed by a JSON reader that rejects NaN and infinities (not JSON)."""

    def reject(token: str):
        raise ValueError(f"{path}: {token} is not valid JSON")

    return json.loads(path.read_text(), parse_constant=reject)


def _cli(*args: str, timeout: float) -> subprocess.CompletedProcess:
    """``escort-env ARGS`` in a fresh process, its output captured."""
    cmd = [sys.executable, "-m", "escort_env.tools.cli", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=False)


def _train_cli(out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "escort_env.tools.cli", "train", "--out", str(out), *TINY, *extra]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_train_is_killed_resumes_with_the_same_step_count_and_evaluates(tmp_path):
    out = tmp_path / "run"
    proc = _train_cli(out, "--total-steps", "1000000")
    deadline = time.monotonic() + 120
    while (
        (latest_checkpoint(out) is None or checkpoint_step(latest_checkpoint(out)) < 512)
        and proc.poll() is None
        and time.monotonic() < deadline
    ):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)  # no chance to clean up: only complete checkpoints may remain
    proc.wait()
    ckpt = latest_checkpoint(out)
    assert ckpt is not None, proc.stdout.read()
    step = json.loads((ckpt / "state.json").read_text())["num_timesteps"]
    assert step == checkpoint_step(ckpt) >= 512
    saved, _ = load_policy(ckpt)

    rollout = 2 * 8 * 16  # rows × n_steps
    done = _cli(
        "train",
        "--out",
        str(out),
        "--resume",
        "--total-steps",
        str(step + 2 * rollout),
        "--no-progress-bar",
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"resuming {out} from step {step:,}" in done.stdout and "eval @ " in done.stdout
    # 3 s evaluation episodes end inside the 5 s settling window: no formation RMSE, and no NaN
    for name in ("config.json", "expert_baseline.json", "final/state.json"):
        strict_json(out / name)
    assert strict_json(out / "expert_baseline.json")["formation_rmse_m"] is None
    assert "nan" not in (out / "evaluations.csv").read_text().lower()
    resumed = sorted((out / "logs").glob("progress_resume*.csv"))
    assert resumed, "the resumed run logs beside the first"
    first = resumed[0].read_text().splitlines()
    col = first[0].split(",").index("time/total_timesteps")
    assert int(first[1].split(",")[col]) == step + rollout  # it went on from the checkpoint's count
    final = json.loads((out / "final" / "state.json").read_text())
    assert final["num_timesteps"] == step + 2 * rollout
    rows = read_evaluations(out)
    assert [r["timesteps"] for r in rows] == sorted({r["timesteps"] for r in rows})  # redone ones replaced
    # the resumed weights started from the checkpoint's (not a fresh network)
    model, _ = load_policy(out / "final")
    before = saved.policy.state_dict()["mlp_extractor.policy_net.0.weight"]
    after = model.policy.state_dict()["mlp_extractor.policy_net.0.weight"]
    assert float((after - before).abs().max()) < 0.5

    report = tmp_path / "eval"
    code = _cli(
        "evaluate",
        "--residual",
        str(out / "final"),
        "--scratch",
        "none",
        "--scenarios",
        "spiral",
        "--presets",
        "none",
        "--episodes",
        "2",
        "--seconds",
        "3",
        "--seed",
        "900",
        "--out",
        str(report),
        "--quiet",
        timeout=300,
    )
    assert code.returncode == 0, code.stdout + code.stderr
    table = (report / "results.md").read_text()
    assert "| spiral | none | expert |" in table and "| spiral | none | residual |" in table
    for name in ("results.json", "error_vs_time_spiral_none.png", "learning_curves.png"):
        assert (report / name).is_file(), name
    episodes = strict_json(report / "results.json")["results"]["spiral"]["none"]["expert"]["episodes"]
    assert [e["formation_held_s"] for e in episodes] == [pytest.approx(3.0)] * 2  # nominal: never lost
    assert all(e["formation_rmse_m"] is None for e in episodes)  # inside the settling window
    assert "| - |" in table or "| - " in table


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_off_policy_checkpoint_restores_replay_buffer_and_normalisation(tmp_path, algo):
    cfg = tiny(
        tmp_path,
        algo,
        algo=algo,
        total_steps=160,
        learning_starts=32,
        batch_size=32,
        buffer_size=2000,
        checkpoint_every=80,
        net_arch=(16,),
    )
    state = train(cfg)
    assert state["num_timesteps"] == 160
    ckpt = latest_checkpoint(cfg.out)
    assert (ckpt / "replay_buffer.pkl").is_file() and (ckpt / "vecnormalize.npz").is_file()
    with np.load(ckpt / "vecnormalize.npz", allow_pickle=False) as f:  # plain arrays, no pickle
        count = float(f["obs_count"])
    from dataclasses import replace

    state = train(replace(cfg, total_steps=240), resume=True)
    assert state["num_timesteps"] == 240
    from training.runs import algo_class

    model = algo_class(algo).load(Path(cfg.out) / "final" / "model.zip")
    model.load_replay_buffer(Path(cfg.out) / "final" / "replay_buffer.pkl")
    assert model.replay_buffer.size() == 240 // 8  # every transition kept across the resume, 8 rows a step
    with np.load(Path(cfg.out) / "final" / "vecnormalize.npz", allow_pickle=False) as f:
        assert float(f["obs_count"]) > count  # statistics carried on, not restarted


def test_a_checkpoint_that_fails_midway_leaves_no_partial_folder(tmp_path, monkeypatch):
    from stable_baselines3 import PPO

    cfg = tiny(
        tmp_path, "r", total_steps=128, n_steps=16, batch_size=64, n_epochs=1, checkpoint_every=64, net_arch=(8,)
    )
    train(cfg)
    good = latest_checkpoint(cfg.out)

    def broken(self, path, *a, **k):
        Path(path).write_bytes(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(PPO, "save", broken)
    model, _ = load_policy(good)
    with pytest.raises(OSError):
        save_policy(model, Path(cfg.out) / "checkpoints" / "step_999", {"algo": "ppo", "num_timesteps": 999})
    assert latest_checkpoint(cfg.out) == good


def test_configuration_errors_are_clear(tmp_path):
    with pytest.raises(ValueError, match="algo"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="TD3 has no state-dependent exploration"):
        TrainConfig(algo="td3", use_sde=True)
    with pytest.raises(ValueError, match="action_noise"):
        TrainConfig(algo="td3", action_noise=-0.1)
    with pytest.raises(ValueError, match="mode"):
        TrainConfig(mode="imitation")
    with pytest.raises(ValueError, match="unknown TrainConfig keys"):
        TrainConfig.from_json({"algo": "ppo", "learning_rat": 1e-3})
    with pytest.raises(ValueError, match="eval_every"):
        TrainConfig(eval_every=-1)
    with pytest.raises(ValueError, match="no complete checkpoint"):
        train(TrainConfig(out=str(tmp_path / "empty"), progress_bar=False), resume=True)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "x").write_text("")
    with pytest.raises(ValueError, match="not empty"):
        train(TrainConfig(out=str(tmp_path / "busy"), progress_bar=False))
    from escort_env.tools.cli import main

    assert main(["train", "--out", str(tmp_path / "none"), "--resume"]) == 2
    run = tmp_path / "a_run"  # a run folder instead of its policy: refused before any episode, with the way out
    (run / "final").mkdir(parents=True)
    (run / "final" / "model.zip").write_text("")
    (run / "final" / "state.json").write_text("{}")
    with pytest.raises(ValueError, match=r"run folder, pass one of .*a_run/final"):
        ev.evaluate(run, None, ["spiral"], ["none"], 0, 1, 1.0, progress=False)
    with pytest.raises(ValueError, match="does not exist"):
        ev.evaluate(tmp_path / "nowhere", None, ["spiral"], ["none"], 0, 1, 1.0, progress=False)


def test_confidence_interval_and_table():
    mean, low, high = ev.confidence_interval([1.0, 2.0, 3.0, 4.0])
    assert mean == 2.5 and 1.0 <= low < mean < high <= 4.0
    assert ev.confidence_interval([0, 0, 0]) == (0.0, 0.0, 0.0)
    episode = {k: 1.0 for k in ev.METRICS} | {"collisions": 0}
    results = {
        "spiral": {
            "none": {
                "expert": {"episodes": [episode, episode]},
                "residual": {"episodes": [dict(episode, formation_rmse_m=0.5)] * 2},
            }
        }
    }
    table = ev.markdown_table(results, 1000, 2, 30.0)
    row = next(line for line in table.splitlines() if line.startswith("| spiral | none | residual | -0.500"))
    assert row.endswith("| -50.0 % | +0.0 % |")
    assert "-0.500 [-0.500, -0.500]*" in row  # the same change on every seed: excludes zero
    assert row.count("0.000 [0.000, 0.000]") == len(ev.METRICS) - 1


def test_paired_bootstrap_removes_the_between_seed_spread():
    from scipy import stats

    from escort_env.core.rules.metrics import paired_difference

    rng = np.random.default_rng(3)
    seeds = rng.normal(0.0, 1.0, 32)  # a spread between seeds much larger than the effect
    expert = 5.0 + seeds
    policy = expert - 0.1 + rng.normal(0.0, 0.02, 32)
    mean, low, high = paired_difference(policy, expert)
    assert high < 0  # the paired interval sees the effect ...
    _, ulow, uhigh = ev.confidence_interval(policy)
    _, elow, ehigh = ev.confidence_interval(expert)
    assert ulow < ehigh and elow < uhigh  # ... which the unpaired intervals cannot tell from noise
    ref = stats.bootstrap((policy - expert,), np.mean, confidence_level=0.95, method="percentile", random_state=0)
    assert low == pytest.approx(ref.confidence_interval.low, abs=0.005)
    assert high == pytest.approx(ref.confidence_interval.high, abs=0.005)
    assert mean == pytest.approx(np.mean(policy - expert))
    assert paired_difference([1.0, None, 3.0], [0.5, 2.0, None]) == (0.5, 0.5, 0.5)  # incomplete pairs skipped
    with pytest.raises(ValueError, match="equal lengths"):
        paired_difference([1.0], [1.0, 2.0])


def test_the_shipped_policies_load_offline():
    for name, folder in ev.SHIPPED.items():
        assert (folder / "model.zip").is_file(), f"shipped {name} policy missing: {folder}"
        config = policy_config(folder)
        from training.envs import EnvOptions, make_venv

        # the environment it was trained on (gain form, message ages, ...)
        options = EnvOptions.from_config(config, strict=False).replace(overrides=(), episode_seconds=0.1)
        venv = make_venv(options, 1, evaluation=True)
        model, norm = load_policy(folder, venv)
        assert norm is not None
        venv.seed(0)
        actions, _ = model.predict(norm.reset(), deterministic=True)
        assert actions.shape == (venv.num_envs, 3) and np.all(np.isfinite(actions))


def test_normalization_statistics_read_alike_from_both_formats():
    from training.envs import EnvOptions, make_venv
    from training.runs import load_normalization, read_normalization

    for name in ("scratch_ppo", "escorts_ppo"):  # a pre-.npz pickle, and .npz
        folder = ev.POLICY_ROOT / name
        config = policy_config(folder)
        options = EnvOptions.from_config(config, strict=False).replace(overrides=(), episode_seconds=0.1)
        venv = make_venv(options, 1, evaluation=True)
        norm, data = load_normalization(folder, venv), read_normalization(folder)
        np.testing.assert_array_equal(data["obs_mean"], norm.obs_rms.mean)
        np.testing.assert_array_equal(data["obs_var"], norm.obs_rms.var)
        assert data["settings"]["clip_obs"] == norm.clip_obs and data["settings"]["epsilon"] == norm.epsilon
    assert read_normalization(ev.POLICY_ROOT) is None  # no statistics there


def test_the_expert_baseline_is_the_residual_s_own_expert_with_its_gains():
    """A residual on a tuned expert is measured against that tuned expert, not the default."""
    from escort_env.policy import make_expert
    from escort_env.scenarios import make_scenario
    from escort_env.tools.episode import run_scenario

    cfg = TrainConfig(gains="tuned-realistic", overrides=("disturbances=realistic",), episode_seconds=6.0)
    tuned = ev.expert_baseline(cfg, [3], 6.0)
    default = ev.expert_baseline(TrainConfig(overrides=("disturbances=realistic",), episode_seconds=6.0), [3], 6.0)
    scenario = make_scenario("spiral").with_overrides(["disturbances=realistic", "duration=6"])
    core = run_scenario(scenario, lambda spec, b: make_expert(spec, b, gains="tuned-realistic"), [3], progress=False)
    assert tuned["formation_rmse_m"] != default["formation_rmse_m"]
    assert tuned["formation_rmse_m"] == pytest.approx(core[0][0]["formation_rmse_m"], rel=1e-9)


def test_a_run_s_own_hov_autopilot_travels_to_its_evaluations():
    from training.envs import EnvOptions

    options = EnvOptions(overrides=("disturbances=varying", "autopilot=tuned-varying"), gains="tuned-varying")
    assert options.autopilot_overrides() == ("autopilot=tuned-varying",)
    assert EnvOptions(overrides=("disturbances=harsh",)).autopilot_overrides() == ()
