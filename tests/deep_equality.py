"""The JAX environment against `Model.step`, in float64, on every one-UAV preset.

Run by ``tests/test_deep_env.py`` in a process of its own with ``JAX_ENABLE_X64=1``
(float64 is a process-wide JAX setting):

    JAX_ENABLE_X64=1 PYTHONPATH=src python tests/deep_equality.py [--sequences N] [--steps T]

For each preset with one UAV and expected rewards and each formulation, random action
sequences run through the JAX environment (`UAVEnv.step`, vmapped over the sequences, jitted,
with its auto-reset) and through `uavqirl.model.uav.mdp.Model.step` (Python, resetting where an
episode ends). Per step it compares the new cell (``info["cell"]`` as [ix, iy]), the tabular
state, the steps left, the flags (terminated, truncated, arrived, bumped, done), the reward, the
discount, both observations (``info["final_obs"]`` before the reset and the returned one after
it) against their NumPy construction, and the episode figures of the state (the running return,
the ended episode's return, length, arrival and flag, the count of episodes). Integers, flags
and observations must be equal; rewards and returns equal to a relative 1e-12. Prints one line
per preset and formulation and a last line ``deep equality: OK ...``; fails with an
AssertionError naming the preset, formulation and field.
"""

from __future__ import annotations

import argparse
import sys
import time
import zlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import NDArray

from uavqirl.agents.deep.env import OBSERVATIONS, EnvParams, UAVEnv, make_env
from uavqirl.model.scenarios.preset_files import preset_names
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import Model

FIELDS = ("cell", "state", "steps_left", "terminated", "truncated", "arrived", "bumped", "done",
          "reward", "post_cell", "post_state", "post_left", "episode_return", "episodes",
          "last_episode_return", "last_episode_length", "last_reached", "last_terminated")
OBS_BUDGET = 4_000_000  # floats per observation array and chunk of steps
OBS_TOTAL = 16_000_000  # floats of one preset's view observations (every sequence's on none)
RTOL = 1e-12


def one_uav_presets() -> list[Scenario]:
    """The presets with one UAV and expected rewards (the JAX environment's scenarios)."""
    out = []
    for name in preset_names():
        sc = Scenario.load(name)
        if sc.n_uavs == 1 and sc.fading_rewards == "expected":
            out.append(sc)
    return out


def reference(model: Model, n_seq: int, steps: int, rng: np.random.Generator
              ) -> tuple[NDArray[np.int64], dict[str, NDArray[Any]]]:
    """(actions, per-step figures) of `Model.step` over ``n_seq`` sequences of ``steps``
    actions, starting again where an episode ends.

    Sequence i has a bias b from -0.6 to 0.6 (i = 0 to n_seq - 1): with probability |b| it
    takes the move that lowers the distance to the destination most (b > 0: arrivals on big
    maps too) or raises it most (b < 0: failures and truncations), else a uniform move.
    """
    out = {name: np.zeros((n_seq, steps), dtype=np.float64 if "return" in name or
                          name == "reward" else np.int64) for name in FIELDS}
    homeward = np.argmin(model.distance[model.next_cell], axis=1).tolist()
    away = np.argmax(model.distance[model.next_cell], axis=1).tolist()
    draws = rng.random((n_seq, steps)).tolist()
    uniform = rng.integers(0, 4, size=(n_seq, steps)).tolist()
    actions = np.zeros((n_seq, steps), dtype=np.int64)
    start, start_state = model.start, model.initial_state()
    for i in range(n_seq):
        bias = 0.6 * (2 * i / max(n_seq - 1, 1) - 1)
        greedy = homeward if bias > 0 else away
        cell, left, ret, t = start, model.max_steps, 0.0, 0
        episodes, last = 0, (0.0, 0, 0, 0)
        rows, chosen = [], []
        for u, a in zip(draws[i], uniform[i], strict=True):
            if u < abs(bias):
                a = greedy[cell]
            chosen.append(a)
            r = model.step(cell, left, a)
            ret += r.reward
            t += 1
            done = r.terminated or r.truncated
            if done:
                episodes += 1
                last = (ret, t, int(r.arrived), int(r.terminated))
                post = (start, start_state, model.max_steps)
            else:
                post = (r.cell, r.state, left - 1)
            rows.append((r.cell, r.state, left - 1, r.terminated, r.truncated, r.arrived,
                         r.bumped, done, r.reward, *post, 0.0 if done else ret, episodes, *last))
            if done:
                cell, left, ret, t = start, model.max_steps, 0.0, 0
            else:
                cell, left = r.cell, left - 1
        actions[i] = chosen
        for j, column in enumerate(zip(*rows, strict=True)):
            out[FIELDS[j]][i] = column
    return actions, out


def numpy_observation(model: Model, name: str, cell: NDArray[np.int64],
                      state: NDArray[np.int64], left: NDArray[np.int64]) -> NDArray[np.float64]:
    """The observation ``name`` of each (cell, tabular state, steps left), built in NumPy."""
    n = model.n_cells
    time_left = (left / model.max_steps)[..., None]
    if name == "onehot":
        return np.concatenate([one_hot(state, model.n_states), time_left], axis=-1)
    blocked = ~model.scenario.free_cells().reshape(n)
    rate = np.where(blocked, 0.0, model.reward_field / model.reward_scale)
    dest = np.zeros(n)
    dest[model.destination] = 1.0
    channels = np.concatenate([rate, blocked.astype(np.float64), dest])
    parts = [np.broadcast_to(channels, (*cell.shape, 3 * n)), one_hot(cell, n), time_left]
    if model.formulation == "arrive":
        parts.append((state >= n).astype(np.float64)[..., None])
    return np.concatenate(parts, axis=-1)


def one_hot(index: NDArray[np.int64], n: int) -> NDArray[np.float64]:
    """``index``'s one-hot vectors of length ``n`` (a new last axis)."""
    out = np.zeros((*index.shape, n))
    np.put_along_axis(out, index[..., None], 1.0, axis=-1)
    return out


def chunk_runner(env: UAVEnv, chunk: int, stride: int) -> Any:
    """A jitted ``(params, states, actions (chunk, n_seq)) -> (states, outputs)``; the
    observations of every ``stride``-th sequence only."""
    step = jax.vmap(env.step, in_axes=(None, 0, 0, None))
    key = jax.random.key(0)

    def run(params: EnvParams, states: Any, actions: jax.Array) -> Any:
        def one(carry: Any, a: jax.Array) -> Any:
            obs, st, reward, done, info = step(key, carry, a, params)
            info = {**info, "final_obs": info["final_obs"][::stride]}
            out = {"obs": obs[::stride], "reward": reward, "done": done, **info,
                   "post_cell": st.cell, "post_state": st.state, "post_left": st.steps_left,
                   "episode_return": st.episode_return, "episodes": st.episodes,
                   "last_episode_return": st.last_episode_return,
                   "last_episode_length": st.last_episode_length,
                   "last_reached": st.last_reached, "last_terminated": st.last_terminated}
            return st, out

        return jax.lax.scan(one, states, actions)

    return jax.jit(run)


def check(where: str, field: str, got: NDArray[Any], want: NDArray[Any], exact: bool) -> float:
    """Assert equality (or a relative 1e-12); the largest relative difference."""
    got = np.asarray(got)
    if exact:
        if np.array_equal(got, want):
            return 0.0
        bad = np.argwhere(got != want)
        assert bad.size == 0, f"{where}: {field} differs at (sequence, step) {bad[0].tolist()}: " \
            f"{got[tuple(bad[0])]!r} != {want[tuple(bad[0])]!r}"
        return 0.0
    diff = np.abs(got - want) / np.maximum(np.abs(want), np.finfo(np.float64).tiny)
    worst = float(np.max(np.where(got == want, 0.0, diff)))
    assert worst <= RTOL, f"{where}: {field} differs by a relative {worst:.3g}"
    return worst


def compare(sc: Scenario, formulation: str, sequences: int, steps: int,
            runners: dict[tuple[Any, ...], tuple[UAVEnv, Any]], seed: int
            ) -> tuple[str, float]:
    """One preset and formulation, both observations; (summary line, worst relative diff)."""
    where = f"{sc.name} {formulation}"
    n_seq = sequences
    stride = -(-n_seq // max(4, OBS_TOTAL // (steps * (4 * sc.n_cells + 2))))
    n_obs = len(range(0, n_seq, stride))
    rng = np.random.default_rng([seed, zlib.crc32(sc.name.encode()), formulation == "arrive"])
    model: Model | None = None
    ref: dict[str, NDArray[Any]] = {}
    actions = np.zeros((0, 0), dtype=np.int64)
    worst = 0.0
    for observation in OBSERVATIONS:
        env, params = make_env(sc, formulation, observation)
        if model is None:
            model = env.model
            actions, ref = reference(model, n_seq, steps, rng)
        dim = params.n_states + 1 if observation == "onehot" else 4 * model.n_cells + 2
        chunk = max(c for c in range(1, steps + 1)
                    if steps % c == 0 and (c == 1 or n_obs * c * dim <= OBS_BUDGET))
        key = (params.n1, params.n2, params.formulation, observation, chunk, stride)
        if key not in runners:  # `UAVEnv.step` reads only the parameters it is given
            runners[key] = (env, chunk_runner(env, chunk, stride))
        run_env, run = runners[key]
        _, states = jax.vmap(run_env.reset, in_axes=(0, None))(
            jax.random.split(jax.random.key(seed), n_seq), params)
        got: dict[str, list[NDArray[Any]]] = {}
        for c0 in range(0, steps, chunk):
            states, out = run(params, states, jnp.asarray(actions[:, c0:c0 + chunk].T))
            out = {k: np.swapaxes(np.asarray(v), 0, 1) for k, v in out.items()}
            sl = (slice(0, n_seq, stride), slice(c0, c0 + chunk))
            final = numpy_observation(model, observation, ref["cell"][sl], ref["state"][sl],
                                      ref["steps_left"][sl])
            check(where, f"{observation} final_obs", out.pop("final_obs"), final, exact=True)
            post = numpy_observation(model, observation, ref["post_cell"][sl],
                                     ref["post_state"][sl], ref["post_left"][sl])
            check(where, f"{observation} obs", out.pop("obs"), post, exact=True)
            for k, v in out.items():
                got.setdefault(k, []).append(v)
        res = {k: np.concatenate(v, axis=1) for k, v in got.items()}
        n2 = sc.cells[1]
        check(where, "info cell", res["cell"], np.stack(np.divmod(ref["cell"], n2), axis=-1),
              exact=True)
        check(where, "discount", res["discount"], 1.0 - ref["terminated"], exact=True)
        for field in FIELDS[1:]:
            exact = field != "reward" and "return" not in field
            worst = max(worst, check(where, field, res[field], ref[field], exact))
    assert model is not None
    counts = {k: int(ref[k].sum()) for k in ("done", "arrived", "terminated", "truncated",
                                             "bumped")}
    homebound = int((ref["state"] >= model.n_cells).sum())
    failed = counts["terminated"] - counts["arrived"]
    assert counts["arrived"] > 0, f"{where}: no arrival"
    assert counts["bumped"] > 0, f"{where}: no rebound"
    if formulation == "arrive":
        assert failed > 0, f"{where}: no failure"
        assert homebound > 0, f"{where}: no homebound state"
    else:
        assert counts["truncated"] > 0, f"{where}: no truncation"
    line = (f"{where}: {n_seq} x {steps} steps (observations of {n_obs}), "
            f"{counts['done']} episodes ended "
            f"({counts['arrived']} arrived, {failed} failed, {counts['truncated']} truncated), "
            f"{counts['bumped']} rebounds, {homebound} homebound steps")
    return line, worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=128)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    assert jax.config.jax_enable_x64, "run with JAX_ENABLE_X64=1 (float64)"
    started = time.perf_counter()
    runners: dict[tuple[Any, ...], tuple[UAVEnv, Any]] = {}
    worst, combos, names = 0.0, 0, []
    for sc in one_uav_presets():
        names.append(sc.name)
        for formulation in ("paper", "arrive"):
            try:
                line, w = compare(sc, formulation, args.sequences, args.steps, runners,
                                  args.seed)
            except ValueError as exc:  # a formulation build_model refuses
                print(f"{sc.name} {formulation}: skipped ({exc})")
                continue
            print(line, flush=True)
            worst, combos = max(worst, w), combos + 1
    print(f"deep equality: OK, {len(names)} presets, {combos} preset-formulations, "
          f"largest relative reward difference {worst:.3g}, "
          f"{time.perf_counter() - started:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
