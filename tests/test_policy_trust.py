"""Loading a policy runs no stranger's code (issue 33, items 1-4): folders named by a config
resolve against that config's folder, never the working directory; a folder is checked against
its manifest before anything is read; a model's pickled entries are never unpickled; a named
path that leaves its tree is refused; a scenario's name cannot lead its files out of ``--out``."""

from __future__ import annotations

import base64
import json
import shutil
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from training.evaluate import ESCORTS, SHIPPED  # noqa: E402
from training.frozen import FrozenPolicy  # noqa: E402
from training.runs import _write_manifest, intact_checkpoint, load_policy, policy_config  # noqa: E402
from training.trust import resolve_named_policy  # noqa: E402


class _Payload:
    """Unpickling this writes the marker file: what a hostile model zip would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def _hostile_copy(source: Path, folder: Path, marker: Path) -> Path:
    """A copy of the policy ``source`` whose model zip carries a payload in every pickled entry of
    its ``data``, with a manifest that matches it (an attacker writes their own)."""
    import cloudpickle

    shutil.copytree(source, folder)
    zip_path = folder / "model.zip"
    with zipfile.ZipFile(zip_path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(members["data"])
    payload = base64.b64encode(cloudpickle.dumps(_Payload(marker))).decode()
    for entry in data.values():
        if isinstance(entry, dict) and ":serialized:" in entry:
            entry[":serialized:"] = payload
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(zip_path, "w") as archive:
        for name, content in members.items():
            archive.writestr(name, content)
    (folder / "manifest.json").unlink()
    _write_manifest(folder)
    return folder


def test_a_hostile_model_zip_is_read_without_running_its_payload(tmp_path):
    marker = tmp_path / "ran.txt"
    folder = _hostile_copy(ESCORTS, tmp_path / "hostile", marker)
    with pytest.warns(UserWarning, match="can carry code"):
        model, _ = load_policy(folder)
    assert not marker.exists()
    actions, _ = model.predict(np.zeros((2,) + model.observation_space.shape, np.float32), deterministic=True)
    assert actions.shape == (2, 3) and np.all(np.isfinite(actions))


def test_a_run_started_in_a_hostile_directory_uses_the_package_s_policies(tmp_path, monkeypatch):
    """The shipped residual policy names its frozen escorts; a folder of the same relative name in
    the working directory, holding a payload, is never looked at."""
    marker = tmp_path / "ran.txt"
    _hostile_copy(ESCORTS, tmp_path / "training" / "policies" / "escorts_ppo", marker)
    monkeypatch.chdir(tmp_path)
    config = policy_config(SHIPPED["residual"])
    assert Path(config["escort_policy"]) == ESCORTS.resolve()
    from training.envs import EnvOptions, make_venv

    options = EnvOptions.from_config(config, strict=False).replace(episode_seconds=0.1)
    venv = make_venv(options, 1, evaluation=True)
    assert venv.escorts.folder.resolve() == ESCORTS.resolve() and not marker.exists()


def test_a_tampered_truncated_or_unlisted_folder_is_refused(tmp_path):
    folder = tmp_path / "escorts"
    shutil.copytree(ESCORTS, folder)
    zip_path = folder / "model.zip"
    original = zip_path.read_bytes()
    tampered = bytearray(original)  # the same size, other bytes: the weights changed
    tampered[len(tampered) // 2] ^= 0xFF
    zip_path.write_bytes(bytes(tampered))
    with pytest.raises(ValueError, match="does not match its checksum in manifest.json; refusing to load it"):
        load_policy(folder)
    with pytest.raises(ValueError, match="refusing"):
        FrozenPolicy(folder)
    zip_path.write_bytes(original[: len(original) // 2])  # truncated
    with pytest.raises(ValueError, match="model.zip is .* bytes, manifest.json says"):
        load_policy(folder)
    (folder / "manifest.json").unlink()  # no manifest: nothing can be checked
    with pytest.raises(ValueError, match="no manifest.json.*--trust-unverified"):
        load_policy(folder)
    with pytest.raises(ValueError, match="is not a readable SB3 model"), warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        load_policy(folder, trust_unverified=True)  # trusted, and still one line for a broken zip


def test_a_checkpoint_without_its_manifest_is_skipped_on_resume(tmp_path):
    for step in (100, 200):
        shutil.copytree(ESCORTS, tmp_path / "checkpoints" / f"step_{step}")
    (tmp_path / "checkpoints" / "step_200" / "manifest.json").unlink()
    said = []
    assert intact_checkpoint(tmp_path, said.append).name == "step_100"
    assert "manifest.json is missing" in said[0]


def test_a_named_policy_folder_stays_inside_its_tree(tmp_path):
    run = tmp_path / "runs" / "hov"
    run.mkdir(parents=True)
    assert resolve_named_policy("../escorts/best", run) == (tmp_path / "runs" / "escorts" / "best").resolve()
    for name in ("../../../etc", "/etc", str(tmp_path / "elsewhere" / "policy")):
        with pytest.raises(ValueError, match="outside .* refused"):
            resolve_named_policy(name, run)
    assert resolve_named_policy(str(ESCORTS), run) == ESCORTS.resolve()  # the shipped policies are always allowed
    (run / "config.json").write_text(json.dumps({"mode": "residual", "escort_policy": "../../../etc"}))
    with pytest.raises(ValueError, match="outside"):
        policy_config(run)


@pytest.mark.parametrize("name", ["../../../elsewhere/escaped", "a/b", ".hidden", "", "x" * 65, "-rf"])
def test_a_scenario_name_cannot_lead_its_files_out_of_the_output_folder(tmp_path, name):
    from escort_env.scenarios import Scenario, make_scenario

    with pytest.raises(ValueError, match="Scenario.name must be a plain name"):
        make_scenario("spiral").replace(name=name)
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"name": name}))
    with pytest.raises(ValueError, match="name"):
        Scenario.from_file(path)
    assert (
        Scenario.from_file(path.with_name("ok.json")) if False else make_scenario("spiral").replace(name="my-run_2.b")
    )


def test_evaluate_from_a_hostile_directory_runs_the_package_s_policies(tmp_path, monkeypatch):
    """``escort-env evaluate``'s own function, run where a hostile ``training/policies`` lies."""
    from training.evaluate import evaluate

    marker = tmp_path / "ran.txt"
    for name in ("escorts_ppo", "residual_ppo"):
        _hostile_copy(ESCORTS, tmp_path / "training" / "policies" / name, marker)
    monkeypatch.chdir(tmp_path)
    results = evaluate(SHIPPED["residual"], None, ["spiral"], ["none"], 1000, 1, 0.3, progress=False)
    assert set(results["spiral"]["none"]) == {"expert", "residual"} and not marker.exists()
    with pytest.raises(ValueError, match="refusing|no manifest"):
        hostile = tmp_path / "training" / "policies" / "residual_ppo"
        (hostile / "state.json").write_text((hostile / "state.json").read_text() + " ")  # tampered after its manifest
        evaluate(hostile, None, ["spiral"], ["none"], 1000, 1, 0.3, progress=False)
