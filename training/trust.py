"""What may be loaded from a policy folder, and from where.

A saved stable-baselines3 model is a zip whose ``data`` entry holds cloudpickled objects (its
spaces, schedules, policy class), and unpickling runs whatever a file says. So a policy folder is
loaded here only

* from where its name leads: a folder that a run's ``config.json`` names (``escort_policy``) is
  read relative to that config's folder and must stay inside the tree that folder is in (its
  parent), or inside the shipped policies; never relative to the working directory;
* after it is checked against its ``manifest.json`` (every file's size and SHA-256): a folder
  without one is refused unless trusted explicitly (``trust_unverified``, ``--trust-unverified``);
* without unpickling its ``data``: every pickled entry is replaced by what its plain, readable
  twin in the same JSON says (a ``Box``'s bounds, shape and dtype; the network's sizes), or by
  nothing where inference needs nothing (the last rollout's observations, the schedules, which
  SB3 rebuilds from the plain learning rate); an entry this project never writes is refused.
  SB3 reads the tensors with ``torch.load(weights_only=True)``.

The first load of a folder from outside the package warns, once, that a model zip can carry code.
"""

from __future__ import annotations

import ast
import json
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["POLICY_ROOT", "safe_custom_objects", "resolve_named_policy", "warn_outside_package"]

#: the shipped policies
POLICY_ROOT = Path(__file__).resolve().parent / "policies"

#: pickled ``data`` entries that inference does without (SB3 rebuilds or resets each)
_DROPPED = (
    "_last_obs",
    "_last_original_obs",
    "_last_episode_starts",
    "ep_info_buffer",
    "ep_success_buffer",
    "rollout_buffer_class",
    "replay_buffer_class",
    "action_noise",
)

_warned: set[Path] = set()


def resolve_named_policy(name: str | Path, named_by: str | Path) -> Path:
    """The policy folder that the ``config.json`` in folder ``named_by`` names as ``name``:
    relative to ``named_by``, and inside ``named_by``'s parent tree or the shipped policies;
    anything else is a ``ValueError`` that says where the name led."""
    named_by = Path(named_by).resolve()
    path = Path(name)
    folder = (path if path.is_absolute() else named_by / path).resolve()
    trees = (named_by.parent, POLICY_ROOT)
    if not any(folder == tree or tree in folder.parents for tree in trees):
        raise ValueError(
            f"{named_by / 'config.json'} names the policy folder {str(name)!r}, which leads to {folder}: outside "
            f"{named_by.parent} and the shipped policies, refused (a named folder is read relative to the folder "
            "of the config that names it)"
        )
    return folder


def warn_outside_package(folder: Path) -> None:
    """One warning per folder from outside the package: a model zip can carry code."""
    folder = Path(folder).resolve()
    if folder in _warned or folder == POLICY_ROOT or POLICY_ROOT in folder.parents:
        return
    _warned.add(folder)
    warnings.warn(
        f"loading the policy in {folder}: a saved model can carry code; its manifest was checked and its "
        "pickled entries are not unpickled, but load only folders from sources you trust",
        UserWarning,
        stacklevel=3,
    )


def _bound(entry: dict, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """A Box's ``low`` or ``high`` from its readable fields: the scalar ``low_repr`` of a uniform
    bound, or (saved by an older gymnasium) the printed array itself, numbers only."""
    text = entry.get(f"{name}_repr")
    if text not in (None, "None"):
        return np.full(shape, float(text))
    text = str(entry[name])
    if "..." in text:
        raise ValueError(f"its {name} was printed abridged")
    values = np.array(text.replace("[", " ").replace("]", " ").split(), dtype=float)
    return values.reshape(shape)


def _box(entry: dict, key: str):
    """The ``gymnasium.spaces.Box`` that a pickled space's readable fields describe."""
    import gymnasium

    try:
        raw = entry["_shape"]
        shape = tuple(int(s) for s in (ast.literal_eval(raw) if isinstance(raw, str) else raw))
        dtype = np.dtype(str(entry["dtype"]))
        low, high = _bound(entry, "low", shape), _bound(entry, "high", shape)
    except (KeyError, TypeError, ValueError, SyntaxError) as err:
        raise ValueError(f"model.zip's {key} is not a Box this project writes ({err}): refused") from None
    if ":type:" in entry and "gymnasium.spaces.box.Box" not in str(entry[":type:"]):
        raise ValueError(f"model.zip's {key} is a {entry[':type:']}, not a Box: refused")
    return gymnasium.spaces.Box(low, high, shape, dtype)


def _policy_kwargs(entry: dict) -> dict:
    """The policy's keywords from the readable fields of its pickled ``policy_kwargs``."""
    from .extractors import AgentTypeSplit

    out: dict[str, Any] = {}
    for key, text in entry.items():
        if key in (":type:", ":serialized:"):
            continue
        if key == "features_extractor_class":
            if "AgentTypeSplit" not in str(text):
                raise ValueError(f"model.zip's features extractor {text} is not one this project writes: refused")
            out[key] = AgentTypeSplit
            continue
        try:
            out[key] = ast.literal_eval(text) if isinstance(text, str) else text  # literals only, never code
        except (ValueError, SyntaxError):
            raise ValueError(f"model.zip's policy_kwargs[{key!r}] is not a plain value: refused") from None
    return out


def safe_custom_objects(zip_path: Path, algo_cls: type) -> dict[str, Any]:
    """SB3 ``custom_objects`` that replace every pickled entry of ``zip_path``'s ``data`` (module
    docstring), so that loading it unpickles nothing; a ``ValueError`` for a damaged zip or an
    entry this project never writes."""
    try:
        with zipfile.ZipFile(zip_path) as archive:
            data = json.loads(archive.read("data"))
    except (zipfile.BadZipFile, KeyError, OSError, ValueError, UnicodeDecodeError) as err:
        raise ValueError(f"{zip_path} is not a readable SB3 model ({type(err).__name__}: {err})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{zip_path}: its data is not a JSON object")
    out: dict[str, Any] = {}
    for key, entry in data.items():
        if not (isinstance(entry, dict) and ":serialized:" in entry):
            continue
        if key == "policy_class":
            out[key] = algo_cls.policy_aliases["MlpPolicy"]
        elif key in ("observation_space", "action_space"):
            out[key] = _box(entry, key)
        elif key == "policy_kwargs":
            out[key] = _policy_kwargs(entry)
        elif key in ("lr_schedule", "clip_range"):
            out[key] = 0.2 if key == "clip_range" else (lambda _: 0.0)  # rebuilt by SB3 from the plain values
        elif key in _DROPPED:
            out[key] = None
        else:
            raise ValueError(f"{zip_path}: its data holds a pickled {key!r}, which this project never writes: refused")
    return out
