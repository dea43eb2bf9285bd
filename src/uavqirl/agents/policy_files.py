"""Policy files: ``save_policy`` writes a learner to an ``.npz`` archive, ``load_policy`` reads it.

Policy files are ``.npz`` archives without pickles: one array per learned table (entries
``table/NAME``) and an entry ``metadata`` holding a JSON document: ``format``
(``"uavqirl-policy"``), ``format_version``, ``package_version``, ``algorithm``,
``hyperparameters``, ``formulation``, ``scenario_toml`` (the scenario as a TOML file),
``episodes_done`` (the schedules' position), ``seed``, ``rng_state`` (the generator's
``bit_generator.state``) and ``tables`` (name -> dtype and shape). Resuming from one continues
bitwise as if training had never stopped. `uavqirl.agents.training` re-exports these names.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from uavqirl.agents.base import Agent, get_algorithm
from uavqirl.agents.generators import generator_from_state
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import build_model

__all__ = ["POLICY_FORMAT", "POLICY_FORMAT_VERSION", "PolicyFileError", "load_policy",
           "save_policy"]

POLICY_FORMAT = "uavqirl-policy"
POLICY_FORMAT_VERSION = 1
NORM_TOL = 1e-6
"""How far a row of probabilities (or of squared amplitudes) may sum from 1 in a policy file.

Learning renormalises each row after every update, so saved rows are 1 to a few ulps; 1e-6
leaves room for rounding and refuses tables that are not distributions."""


class PolicyFileError(ValueError):
    """A policy file cannot be read or does not describe a policy; the message names the file."""


def _jsonable(value: Any) -> Any:
    """A generator state as JSON data (arrays become tagged lists)."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return {"__ndarray__": value.tolist(), "dtype": str(value.dtype)}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def _from_jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        if set(value) == {"__ndarray__", "dtype"}:
            return np.asarray(value["__ndarray__"], dtype=value["dtype"])
        return {k: _from_jsonable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_from_jsonable(v) for v in value]
    return value


def save_policy(agent: Agent, path: str | Path) -> Path:
    """Write ``agent`` to ``path`` (an ``.npz`` policy file, see the module docstring).

    Atomic: written to a temporary file in the same folder, then moved over ``path``; an
    existing file is replaced. Returns the path.
    """
    from uavqirl import __version__

    if not str(path):
        raise PolicyFileError("policy file path is empty: name a file to save the policy to")
    target = Path(path)
    state = agent.state_dict()
    tables = state.pop("tables")
    meta = {
        "format": POLICY_FORMAT,
        "format_version": POLICY_FORMAT_VERSION,
        "package_version": __version__,
        "algorithm": state["algorithm"],
        "hyperparameters": state["hyperparameters"],
        "formulation": state["formulation"],
        "scenario_toml": state["scenario_toml"],
        "episodes_done": state["episodes_done"],
        "seed": state["seed"],
        "rng_state": _jsonable(state["rng_state"]),
        "tables": {k: {"dtype": str(v.dtype), "shape": list(v.shape)} for k, v in tables.items()},
    }
    text = json.dumps(meta, allow_nan=False)
    entries: dict[str, Any] = {f"table/{k}": np.ascontiguousarray(v) for k, v in tables.items()}
    entries["metadata"] = np.array(text)
    folder = target.parent if str(target.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **entries)
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp makes the file 0600; give it the mode of any other new file (0666 & ~umask).
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def load_policy(path: str | Path) -> Agent:
    """Read a policy file written by `save_policy`; returns the agent.

    ``agent.scenario`` is the file's scenario, ``agent.model`` its MDP.

    Raises `PolicyFileError` (a ValueError naming the file) if the file is missing, not an
    ``.npz`` policy, of another format version, or inconsistent.
    """
    name = str(path)

    def bad(why: str) -> PolicyFileError:
        return PolicyFileError(f"{name}: {why}")

    try:
        with np.load(name, allow_pickle=False) as npz:
            if "metadata" not in npz.files:
                raise bad("not a uavqirl policy file (no metadata entry)")
            meta_text = str(npz["metadata"][()])
            arrays = {k[len("table/"):]: npz[k] for k in npz.files if k.startswith("table/")}
    except PolicyFileError:
        raise
    except FileNotFoundError:
        raise bad("no such file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as err:
        raise bad(f"cannot read as an .npz policy file ({type(err).__name__}: {err})") from None
    try:
        meta = json.loads(meta_text)
    except json.JSONDecodeError as err:
        raise bad(f"metadata is not valid JSON ({err})") from None
    if not isinstance(meta, dict) or meta.get("format") != POLICY_FORMAT:
        raise bad(f"not a uavqirl policy file (format must be {POLICY_FORMAT!r})")
    if meta.get("format_version") != POLICY_FORMAT_VERSION:
        raise bad(f"format_version {meta.get('format_version')!r} is not supported "
                  f"(this version reads {POLICY_FORMAT_VERSION})")
    required = ("algorithm", "hyperparameters", "formulation", "scenario_toml",
                "episodes_done", "rng_state")
    missing = [k for k in required if k not in meta]
    if missing:
        raise bad(f"metadata lacks {', '.join(missing)}")
    try:
        generator_from_state(_from_jsonable(meta["rng_state"]))
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        detail = f"missing key {err}" if isinstance(err, KeyError) else str(err).splitlines()[0]
        raise bad(f"rng_state: not a NumPy bit generator state ({detail})") from None
    try:
        scenario = Scenario.from_toml(str(meta["scenario_toml"]), source=f"{name}:scenario")
        model = build_model(scenario, str(meta["formulation"]))
        state = {
            "algorithm": meta["algorithm"], "hyperparameters": meta["hyperparameters"],
            "episodes_done": meta["episodes_done"], "seed": meta.get("seed"),
            "rng_state": _from_jsonable(meta["rng_state"]),
            "formulation": meta["formulation"], "scenario_toml": meta["scenario_toml"],
            "tables": arrays,
        }
        agent = get_algorithm(str(meta["algorithm"])).from_state_dict(state, model)
    except (ValueError, TypeError, KeyError) as err:
        msg = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise bad(msg) from None
    for k, v in agent.tables.items():
        if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            raise bad(f"table {k!r} holds non-finite values")
    problem = _distribution_problem(agent.tables)
    if problem:
        raise bad(problem)
    return agent


def _umask() -> int:
    """The process's umask (read by setting it and setting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _distribution_problem(tables: Mapping[str, np.ndarray]) -> str | None:
    """Why the tables of action distributions are not distributions, or None.

    ``probabilities`` (QiRL): each row non-negative and summing to 1; ``amp_re`` and ``amp_im``
    (QiRL Grover): each row's squared magnitudes summing to 1 (both within `NORM_TOL`).
    """
    rows: np.ndarray | None = None
    what = ""
    if "probabilities" in tables:
        p = np.asarray(tables["probabilities"], dtype=np.float64)
        negative = np.argwhere(p < 0)
        if negative.size:
            s, a = (int(i) for i in negative[0])
            return (f"table 'probabilities': state {s}, action {a} holds {float(p[s, a])!r}; "
                    "probabilities must be >= 0")
        rows, what = p.sum(axis=-1), "probabilities"
    elif "amp_re" in tables and "amp_im" in tables:
        re = np.asarray(tables["amp_re"], dtype=np.float64)
        im = np.asarray(tables["amp_im"], dtype=np.float64)
        rows, what = (re * re + im * im).sum(axis=-1), "amp_re, amp_im"
    if rows is None:
        return None
    off = np.argwhere(np.abs(rows - 1.0) > NORM_TOL)
    if off.size:
        s = int(off[0][0])
        kind = "squared amplitudes" if what.startswith("amp") else "probabilities"
        return (f"table '{what}': state {s}'s {kind} sum to {float(rows[s])!r}; each state's "
                f"must sum to 1 (within {NORM_TOL:g})")
    return None
