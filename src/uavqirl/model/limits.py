"""Memory limits: what a command will allocate, estimated from the sizes alone, before it does.

Every command that allocates in proportion to its input (the MDP's arrays over the cells, the
exact planner's tables over steps x cells, the environment's transition table, a learner's
tables, the per-episode arrays of ``train`` and ``evaluate``) first estimates its peak from the
sizes alone with the functions here and refuses, with `MemoryLimitError` (a ValueError: exit
status 2 and one line at the command line), when the estimate exceeds `memory_limit`. Nothing
is allocated, run or written before the check.

The limit (docs/design.md, "Interfaces")
----------------------------------------
``UAVQIRL_MEMORY_LIMIT`` (bytes, or a number with a unit: ``512MiB``, ``8GiB``, ``2GB``, ``1.5TiB``)
when set; otherwise half the machine's physical memory (`DEFAULT_MEMORY_SHARE`): the other half
stays for the system, the other workers of a sweep and the interpreter itself. Either way the
limit is capped by the address space the process may still map under ``RLIMIT_AS`` (``ulimit
-v``), since beyond that an allocation fails whatever the setting.

The estimates are upper bounds of the peak (live arrays plus the temporaries numpy makes on the
way), checked against the real allocation of small cases (``tests/test_limits.py``: within a
factor of 2 above, never below).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from uavqirl.model.numbers import format_input, format_number

MEMORY_LIMIT_ENV = "UAVQIRL_MEMORY_LIMIT"
"""The environment variable that sets the memory limit (bytes, or a number and a unit)."""
DEFAULT_MEMORY_SHARE = 0.5
"""The share of the machine's physical memory the limit defaults to."""
FALLBACK_MEMORY_BYTES = 4 * 2**30
"""The default limit where the machine's memory cannot be read (4 GiB)."""

_UNITS = {"": 1, "b": 1, "k": 10**3, "kb": 10**3, "m": 10**6, "mb": 10**6, "g": 10**9,
          "gb": 10**9, "t": 10**12, "tb": 10**12, "kib": 2**10, "mib": 2**20, "gib": 2**30,
          "tib": 2**40}
_SIZE = re.compile(r"^\s*([0-9]+(?:\.[0-9]*)?(?:[eE][+-]?[0-9]+)?)\s*([a-zA-Z]*)\s*$")

# Bytes per unit of size, upper bounds of the peak (measured: tests/test_limits.py).
CHANNEL_BYTES_PER_CELL_USER = 64
"""The channel's rates of every user at every cell: distances, path losses, SNRs, rates."""
LOAD_BYTES_PER_CELL = 48
"""Loading a scenario besides its rate field: the cell centres (and their temporaries), the free
cells, the reward field, the rates' checks."""
DISTANCE_BYTES_PER_CELL = 17
"""`uavqirl.model.world.maps.bfs_distance`, once per UAV at load: distances, queue, free cells."""
MAP_BYTES_PER_CELL = 6
"""A city map's three layers and their copies."""
LOS_BYTES_PER_CELL = 8
"""Line of sight over a map (`uavqirl.model.world.maps.line_of_sight`): the buildings' heights."""
LOS_BYTES_PER_CELL_USER = 1
"""Line of sight over a map: one bool a link."""
CITYGEN_BYTES_PER_CELL = 40
"""``uavqirl map generate``: the layers and their copies, the connectivity check (a breadth-first
distance), then the pixels, their temporaries and Pillow's image."""
MODEL_BYTES_PER_CELL = 192
"""`uavqirl.model.uav.mdp.build_model`: its arrays over (cell, action) and their temporaries."""
SHADOWING_BYTES_PER_CELL_USER = 24
"""Each user's shadowing field over the cells: the generated fields and the scenario's copies."""
SHADOWING_BYTES_PER_EMBEDDING_CELL = 48
"""The circulant embedding (about 2 N1 x 2 N2 cells): its row, eigenvalues, square roots."""
SHADOWING_BYTES_PER_DRAWN_CELL = 56
"""One user pair's draws over the embedding: the normals, the complex field, its transform."""
SHADOWING_BLOCK_BYTES = 8 * 2**20
"""The complex working set of one block of user pairs (the generator's own bound)."""
FADING_BYTES_PER_CELL_USER = 160
"""Sampled-fading rewards' draws: the mean SNRs and P_LoS, their temporaries, the kernel copies."""
MODEL_KEPT_BYTES_PER_CELL = 96
"""A built model's own arrays, kept (its temporaries gone, the channel's rates shared)."""
PLANNER_BYTES_PER_CELL = 256
"""The exact planner's float vectors over the cells (besides its int8 steps x cells table)."""
ENV_TABLE_BYTES_PER_CELL = 1400
"""The environment's FrozenLake-style transition table ``P`` (Python objects, `paper` only)."""
AGENT_BYTES_PER_STATE = 160
"""A learner's tables, its greedy and behaviour tables and the compiled kernel's copies."""
AGENT_BYTES_PER_CELL = 48
"""The compiled kernels' scaled copy of the model's arrays."""
TRAIN_BYTES_PER_EPISODE = 17
"""``train``'s per-episode arrays: return (8), length (8), arrival (1)."""
CHECKPOINT_BYTES = 48
"""One checkpoint row of ``train`` (six float64 columns)."""
MAX_STEPS = 2**31 - 1
"""The most steps an episode may have: floor(E/T) (or floor(E / (P(V) T))) at most 2**31 - 1.

A scenario over it is refused when it is loaded
(`uavqirl.model.scenarios.energy_keys.check_budget`).
Every step count and steps-left figure (the tables, the kernels, the environment, the planners,
the team models; int64 throughout, int32 where they meet `uavqirl.model.world.maps.UNREACHABLE`) and
every memory estimate holds it; about 136 years of flight in slots of 2 s."""
MAX_SEED = 2**63 - 1
"""The largest seed (``train --seed``, ``evaluate --seed``, a sweep file's seeds, ``seed=`` of
every Python entry point): a seed is a signed 64-bit integer wherever it is stored (a run's
record, the Parquet tables, a policy file); larger ones are refused up front, not after the
runs. `seed_problem` and `check_seed` state the rule."""
MAX_RUNS = 1_000_000
"""The most runs a sweep may have (`count_runs`), unless ``UAVQIRL_MAX_RUNS`` says otherwise."""
MAX_RUNS_ENV = "UAVQIRL_MAX_RUNS"
EVALUATE_BYTES_PER_EPISODE = 56
"""``evaluate``'s per-episode arrays (return, length, arrival, rebounds, rate sum) and masks."""
TEAM_PAIR_BYTES = 16
"""A team's pair table: the two serving UAVs' rewards (two float64) for one pair of cells."""
TEAM_BYTES_PER_CELL = 64
"""A team's stacked copies of every UAV's model arrays (moves, rebounds, arrivals, distances)."""
TEAM_BYTES_PER_STATE = 112
"""A team's stacked table per state (each UAV's copy, stacked field by field: measured)."""


def seed_problem(seed: object) -> str | None:
    """What is wrong with a seed (None: nothing): it must be an integer in [0, `MAX_SEED`]."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) \
            or not 0 <= int(seed) <= MAX_SEED:
        return f"must be an integer >= 0 and <= 2**63 - 1 (= {MAX_SEED})"
    return None


def check_seed(seed: object, name: str = "seed") -> int:
    """``seed`` as an int, or `SeedError` ``name = value: must be ...`` (`seed_problem`).

    The one rule of the command line (``--seed``), sweep files and the Python entry points.
    """
    problem = seed_problem(seed)
    if problem:
        raise SeedError(f"{name} = {format_input(seed)}: {problem}")
    assert isinstance(seed, int | np.integer)
    return int(seed)


class SeedError(ValueError):
    """A seed outside [0, `MAX_SEED`] or not an integer (bad input: exit status 2)."""


class LimitError(ValueError):
    """A size over one of the limits here, or a limit's setting malformed."""


class MemoryLimitError(LimitError):
    """A command would allocate more than `memory_limit` (or the limit itself is malformed)."""


def parse_size(text: str) -> int:
    """Bytes of a size: ``"8GiB"``, ``"512 MiB"``, ``"2GB"``, ``"1e9"``; ValueError if none."""
    m = _SIZE.match(text)
    unit = m.group(2).lower() if m else ""
    if m is None or unit not in _UNITS:
        raise ValueError(f"{text!r} is not a size")
    value = float(m.group(1)) * _UNITS[unit]
    if not math.isfinite(value) or value < 1:
        raise ValueError(f"{text!r} is not a size")
    return int(value)


def size_text(n: float) -> str:
    """A byte count for people: ``12.3 GiB``, ``512.0 MiB``, ``900 B``, ``1.64e+288 TiB``."""
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            try:
                value = n / scale
            except OverflowError:  # an integer count beyond the float range
                return f"{format_number(int(n) // scale)} {unit}"
            return f"{value:.1f} {unit}" if value < 1e6 else f"{value:.3g} {unit}"
    return f"{int(n)} B"


def physical_memory() -> int | None:
    """The machine's physical memory in bytes (None where it cannot be read)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        return None


def address_space_room() -> int | None:
    """Bytes this process may still map under ``RLIMIT_AS``; None when it is unlimited."""
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return None
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return None
    used = 0
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    used = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError):  # pragma: no cover - no /proc: count the whole limit
        pass
    return max(int(soft) - used, 0)


def memory_limit() -> tuple[int, str]:
    """The memory limit in bytes and where it comes from (for messages).

    Raises `MemoryLimitError` if ``UAVQIRL_MEMORY_LIMIT`` is set but is not a size.
    """
    raw = os.environ.get(MEMORY_LIMIT_ENV)
    if raw is not None and raw.strip():
        try:
            limit = parse_size(raw)
        except ValueError:
            raise MemoryLimitError(
                f"{MEMORY_LIMIT_ENV} = {raw!r}: must be a size in bytes, or a number and a "
                "unit (e.g. 8GiB, 512MiB, 2GB)") from None
        how = f"{MEMORY_LIMIT_ENV}={raw.strip()}"
    else:
        phys = physical_memory()
        if phys is None:  # pragma: no cover - not POSIX
            limit, how = FALLBACK_MEMORY_BYTES, "the default"
        else:
            limit = int(phys * DEFAULT_MEMORY_SHARE)
            how = "half the machine's memory"
        how += f"; set {MEMORY_LIMIT_ENV}, e.g. {MEMORY_LIMIT_ENV}=16GiB, to raise it"
    room = address_space_room()
    if room is not None and room < limit:
        limit, how = room, "the address space left under ulimit -v (RLIMIT_AS)"
    return limit, how


def check_memory(estimate: float, where: str, what: str) -> None:
    """Refuse, with `MemoryLimitError`, an ``estimate`` (bytes) over `memory_limit`.

    ``where`` names the input (``"<file>: <key> = <value>"``), ``what`` what needs the memory.
    """
    limit, how = memory_limit()
    if estimate > limit:
        raise MemoryLimitError(
            f"{where}: {what} needs about {size_text(estimate)}, over the memory limit of "
            f"{size_text(limit)} ({how})")


# ---------------------------------------------------------------------------------------------
# Estimates, from the sizes alone (bytes at the peak)
# ---------------------------------------------------------------------------------------------
def rate_field_bytes(n_cells: int, n_users: int) -> int:
    """The channel's rates of every user at every cell (`Scenario.user_rate_field`)."""
    return n_cells * CHANNEL_BYTES_PER_CELL_USER * max(n_users, 1)


def scenario_bytes(cells: tuple[int, int], n_users: int, n_uavs: int = 1, *,
                   has_map: bool = False, image_bytes: int = 0,
                   shadowing: bool | None = None) -> int:
    """Loading a scenario (`uavqirl.model.scenarios.scenario.Scenario.load`), from its sizes alone.

    The rate field (`rate_field_bytes`) and its shadowing (``shadowing``: None without any,
    else whether it is correlated; `shadowing_bytes`), the cell centres, the free cells and the
    reward field, one breadth-first distance per UAV (``n_uavs``), and over a map its layers
    and line of sight; a map image is decoded first, alone (``image_bytes``, its peak:
    `uavqirl.model.world.maps.png_map_bytes`), so the larger of the two phases counts.
    """
    n = cells[0] * cells[1]
    k = max(n_users, 1)
    per_cell = LOAD_BYTES_PER_CELL + DISTANCE_BYTES_PER_CELL * max(n_uavs, 1)
    if has_map:
        per_cell += MAP_BYTES_PER_CELL + LOS_BYTES_PER_CELL + LOS_BYTES_PER_CELL_USER * k
    total = n * per_cell + rate_field_bytes(n, n_users)
    if shadowing is not None:
        total += shadowing_bytes(cells, n_users, shadowing)
    return max(total, image_bytes)


def citygen_bytes(cells: tuple[int, int]) -> int:
    """``uavqirl map generate`` over ``cells``: the layout drawn, checked and encoded."""
    return cells[0] * cells[1] * CITYGEN_BYTES_PER_CELL


def shadowing_bytes(cells: tuple[int, int], n_users: int, correlated: bool) -> int:
    """`uavqirl.model.world.shadowing.shadowing_fields` of a scenario, and the scenario's copies.

    A correlated field is drawn on a circulant embedding of about (2 N1) x (2 N2) cells (more
    where a long correlation distance needs a larger one; the generator caps its size), user
    pairs in blocks whose complex working set is at most `SHADOWING_BLOCK_BYTES`.
    """
    n1, n2 = cells
    total = n1 * n2 * SHADOWING_BYTES_PER_CELL_USER * max(n_users, 1)
    if correlated:
        embedding = (2 * n1) * (2 * n2)
        pairs = (max(n_users, 1) + 1) // 2
        block = min(pairs, max(1, SHADOWING_BLOCK_BYTES // (16 * embedding)))
        total += embedding * (SHADOWING_BYTES_PER_EMBEDDING_CELL
                              + block * SHADOWING_BYTES_PER_DRAWN_CELL)
    return total


def model_bytes(n_cells: int) -> int:
    """`uavqirl.model.uav.mdp.build_model` of a scenario: the MDP's arrays.

    The channel's rates are the scenario's, computed (and checked, `rate_field_bytes`) when it
    loads.
    """
    return n_cells * MODEL_BYTES_PER_CELL


def fading_draws_bytes(n_cells: int, n_users: int) -> int:
    """A model's sampled-fading draws, where it has them.

    The draws are a `uavqirl.model.world.fading.FadingDraws`.
    """
    return n_cells * FADING_BYTES_PER_CELL_USER * max(n_users, 1)


def model_kept_bytes(n_cells: int) -> int:
    """A second model of the same scenario, once built (``train``'s, beside the planner's)."""
    return n_cells * MODEL_KEPT_BYTES_PER_CELL


def planner_bytes(n_cells: int, max_steps: int) -> int:
    """The exact planner (`uavqirl.model.planners.planning`): its int8 table and its vectors."""
    return n_cells * (max_steps + 1 + PLANNER_BYTES_PER_CELL)


def env_bytes(n_cells: int, paper: bool) -> int:
    """The environment's own tables beyond its model (the ``P`` table under `paper`)."""
    return n_cells * ENV_TABLE_BYTES_PER_CELL if paper else 0


def agent_bytes(n_cells: int, n_states: int) -> int:
    """A learner on a model: its tables and the compiled kernels' copies."""
    return n_states * AGENT_BYTES_PER_STATE + n_cells * AGENT_BYTES_PER_CELL


def train_episode_bytes(episodes: int, checkpoint_every: int, max_steps: int) -> int:
    """``train``'s per-episode arrays, checkpoint rows and last rollout's cells."""
    rows = episodes // checkpoint_every + 2 if checkpoint_every else 1
    return episodes * TRAIN_BYTES_PER_EPISODE + rows * CHECKPOINT_BYTES + 8 * (max_steps + 1)


def team_model_bytes(n_uavs: int, n_cells: int, n_users: int, pair_table: bool,
                     sampled: bool) -> int:
    """A team model: a model per UAV, the users' rates, the pair table.

    The model is `uavqirl.model.teams.team.build_team_model`'s.
    ``pair_table``: whether the team keeps the two serving UAVs' rewards of every cell pair;
    ``sampled``: sampled-fading rewards (each UAV's model then holds its fading draws).
    """
    per_uav = (model_bytes(n_cells) + TEAM_BYTES_PER_CELL * n_cells
               + (fading_draws_bytes(n_cells, n_users) if sampled else 0))
    return (n_uavs * per_uav + 8 * n_cells * max(n_users, 1)
            + (TEAM_PAIR_BYTES * n_cells**2 if pair_table else 0))


def team_learner_bytes(n_uavs: int, own_states: int, copies: int, n_cells: int, n_users: int,
                       episodes: int, every: int, max_steps: int) -> int:
    """`uavqirl.agents.team.train_team`'s learners and arrays, beside the team model.

    Every UAV's own learner (``own_states`` states: `agent_bytes`) and its part of the team's
    stacked tables (``own_states x copies`` states: ``copies`` is N1 N2 + 1 under the
    ``others`` observation, else 1), the per-episode arrays, the checkpoint rows (one every
    ``every`` episodes and after the last) and the recorded greedy rollout.
    """
    rows = episodes // every + 1 if every > 0 else 1
    return (n_uavs * (own_states * copies * TEAM_BYTES_PER_STATE
                      + agent_bytes(n_cells, own_states))
            + episodes * TRAIN_BYTES_PER_EPISODE + rows * CHECKPOINT_BYTES
            + 8 * (max_steps + 1) * (n_uavs + 1) + 8 * max_steps * max(n_users, 1))


def evaluate_episode_bytes(episodes: int) -> int:
    """``evaluate``'s per-episode arrays."""
    return episodes * EVALUATE_BYTES_PER_EPISODE


# ---------------------------------------------------------------------------------------------
# Runs of a sweep
# ---------------------------------------------------------------------------------------------
def max_runs() -> int:
    """`MAX_RUNS`, or the integer in ``UAVQIRL_MAX_RUNS``; `LimitError` if that is not one."""
    raw = os.environ.get(MAX_RUNS_ENV, "").strip()
    if not raw:
        return MAX_RUNS
    try:
        value = int(raw)
    except ValueError:
        value = 0
    if value < 1:
        raise LimitError(f"{MAX_RUNS_ENV} = {raw!r}: must be an integer >= 1")
    return value


def _length(raw: Any) -> int:
    """A count in a sweep file's raw data: a list's length, a positive integer, else 1."""
    if isinstance(raw, list):
        return max(len(raw), 1)
    return raw if isinstance(raw, int) and not isinstance(raw, bool) and raw > 1 else 1


def count_runs(sw: Mapping[str, Any]) -> tuple[int, str]:
    """The runs of a raw ``[sweep]`` table, counted arithmetically (nothing is expanded).

    Scenarios (a random-layouts table counts its ``random``) x formulations x the settings
    of every algorithm (a grid's product of list lengths, a random table's ``samples``) x
    seeds: an upper bound (a setting two tables share runs once). Malformed parts count 1
    (validation reports them). Returns the count and its factors, as text.
    """
    scenarios = sw.get("scenarios")
    n_scen = sum(_length(item.get("random")) if isinstance(item, dict) else 1
                 for item in scenarios) if isinstance(scenarios, list) else 1
    n_forms = _length(sw.get("formulations"))
    n_settings = 0
    algorithms = sw.get("algorithm")
    for alg in algorithms if isinstance(algorithms, list) else [{}]:
        n = 1
        if isinstance(alg, dict) and isinstance(alg.get("grid"), dict):
            n = math.prod(_length(v) if isinstance(v, list) else 1 for v in alg["grid"].values())
        elif isinstance(alg, dict) and isinstance(alg.get("random"), dict):
            n = _length(alg["random"].get("samples"))
        n_settings += n
    n_seeds = _length(sw.get("seeds"))
    factors = (f"{n_scen} scenarios x {n_forms} formulations x {max(n_settings, 1)} "
               f"hyperparameter settings x {n_seeds} seeds")
    return n_scen * n_forms * max(n_settings, 1) * n_seeds, factors


__all__ = [
    "DEFAULT_MEMORY_SHARE",
    "MAX_RUNS",
    "MAX_RUNS_ENV",
    "MAX_SEED",
    "MAX_STEPS",
    "MEMORY_LIMIT_ENV",
    "LimitError",
    "MemoryLimitError",
    "SeedError",
    "agent_bytes",
    "check_memory",
    "check_seed",
    "citygen_bytes",
    "count_runs",
    "env_bytes",
    "evaluate_episode_bytes",
    "fading_draws_bytes",
    "grid_where",
    "max_runs",
    "memory_limit",
    "model_bytes",
    "model_kept_bytes",
    "parse_size",
    "planner_bytes",
    "scenario_bytes",
    "seed_problem",
    "shadowing_bytes",
    "size_text",
    "team_learner_bytes",
    "team_model_bytes",
    "train_episode_bytes",
]


def grid_where(source: str, cells: tuple[int, int], max_steps: int | None = None) -> str:
    """The ``<file>: <key> = <value>`` of a scenario's sizes, for `check_memory`."""
    where = f"{source}: area.cells = [{cells[0]}, {cells[1]}]"
    if max_steps is not None:
        where += f" with floor(E/T) = {max_steps} steps"
    return where
