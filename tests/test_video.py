"""Episode videos through the ecosystem's own recorders, from ``render_mode="rgb_array"``:
Gymnasium's ``RecordVideo`` around the single-agent view, and Gymnasium's ``save_video`` on the
frames of the PettingZoo environment (PettingZoo ships no recorder of its own)."""

from __future__ import annotations

import numpy as np
import pytest

from escort_env import escort_v0
from tests.extras import need

need("moviepy")
pytest.importorskip("matplotlib")

from gymnasium.utils.save_video import save_video  # noqa: E402
from gymnasium.wrappers import RecordVideo  # noqa: E402


def _mp4s(folder):
    return sorted(p for p in folder.iterdir() if p.suffix == ".mp4")


def test_record_video_wraps_the_single_agent_view(tmp_path):
    from escort_env.fronts.single_agent import SingleEscortEnv

    env = RecordVideo(
        SingleEscortEnv(render_mode="rgb_array", scenario="spiral", max_cycles=12),
        str(tmp_path),
        episode_trigger=lambda episode: True,
        fps=10,
        disable_logger=True,
    )
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(3, dtype=np.float32))
        done = terminated or truncated
    env.close()
    videos = _mp4s(tmp_path)
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


def test_save_video_from_the_parallel_env(tmp_path):
    env = escort_v0.parallel_env(scenario="static_obstacles", max_cycles=10, render_mode="rgb_array")
    env.reset(seed=1)
    frames = [env.render()]
    while env.agents:
        env.step({a: env.action_space(a).sample() for a in env.agents})
        frames.append(env.render())
    env.close()
    assert all(f.dtype == np.uint8 and f.ndim == 3 and f.shape == frames[0].shape for f in frames)
    save_video(frames, str(tmp_path), fps=10, name_prefix="escort", save_logger=None)
    videos = _mp4s(tmp_path)
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
