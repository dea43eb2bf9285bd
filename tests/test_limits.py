"""Sizes checked before memory is taken (`uavqirl.model.limits`).

Oversized commands are run in a subprocess under an address-space limit (``RLIMIT_AS``): they
must refuse (exit status 2, one line naming the estimate and the limit) instead of raising
MemoryError or being killed, while a command that fits still runs. The estimates are checked
against the real allocation of small cases (tracemalloc): never below it, at most twice it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tests.cli_errors import assert_one_error_line
from tests.shared import traced_peak
from uavqirl.model import limits
from uavqirl.model.scenarios.scenario import Scenario

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_AS and /proc: Linux")

HEADROOM = 768 * 2**20
"""Address space the child may map beyond what it holds once its modules are imported."""

CHILD = textwrap.dedent("""
    import os, resource, sys
    import numpy
    import uavqirl.agents.training, uavqirl.cli.app, uavqirl.experiments.sweeps.sweepfile
    import uavqirl.model.uav.env, uavqirl.model.planners.planning, uavqirl.studies.reproduce
    def vm_size():
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (vm_size() + int(sys.argv[1]), hard))
    if sys.argv[2] == "-c":
        exec(sys.argv[3])
    else:
        from uavqirl.cli.app import main
        sys.exit(main(sys.argv[2:]))
""")


def run_limited(*args: str, env: dict[str, str] | None = None, timeout: float = 120
                ) -> subprocess.CompletedProcess[str]:
    """``uavqirl ARGS`` (or ``-c CODE``) in a child whose address space is capped."""
    child_env = {k: v for k, v in os.environ.items()
                 if k not in (limits.MEMORY_LIMIT_ENV, "UAVQIRL_MAX_RUNS")}
    child_env.update({"MALLOC_ARENA_MAX": "2", "OPENBLAS_NUM_THREADS": "1",
                      "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", **(env or {})})
    return subprocess.run([sys.executable, "-c", CHILD, str(HEADROOM), *args],
                          capture_output=True, text=True, env=child_env, timeout=timeout,
                          cwd=Path(__file__).resolve().parents[1])


def grid_scenario(tmp_path: Path, n: int, steps: int, users: int = 5,
                  formulation: str = "paper") -> Path:
    """An n x n copy of paper-env1 (cell side V*T) with floor(E/T) = ``steps``."""
    side = 20 * n
    text = textwrap.dedent(f"""
        name = "grid{n}"
        [area]
        x_m = [0, {side}]
        y_m = [0, {side}]
        cells = [{n}, {n}]
        [uav]
        altitude_m = 100
        speed_mps = 10
        slot_s = 2
        max_flight_s = {2 * steps}
        start_m = [10, {side - 10}]
        destination_m = [{side - 10}, 10]
        [channel]
        carrier_hz = 2e9
        bandwidth_hz = 10e6
        [rewards]
        destination_factor = 10.0
        [mdp]
        formulation = "{formulation}"
    """)
    for i in range(users):
        text += (f"[[users]]\nposition_m = [{(37 * i) % side}, {(53 * i) % side}]\n"
                 "power_w = 1.0\nnoise_w = 1.0\nbandwidth_hz = 1e5\n")
    path = tmp_path / f"grid{n}-{steps}-{users}-{formulation}.toml"
    path.write_text(text)
    return path


def assert_refused(res: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert "MemoryError" not in res.stderr, res.stderr
    assert_one_error_line(res.returncode, res.stdout, res.stderr, *needles)


# ---------------------------------------------------------------------------------------------
# Refused under an address-space limit, before the allocation
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_plan_of_a_huge_grid_is_refused(tmp_path: Path) -> None:
    # The rate field of 2000 x 2000 cells is refused when the scenario loads, before the planner.
    big = grid_scenario(tmp_path, 2000, 4000)
    res = run_limited("plan", str(big), "--objective", "return")
    assert_refused(res, str(big), "area.cells = [2000, 2000]", "the rate field of 4000000 cells",
                   "needs about", "GiB", "memory limit", "RLIMIT_AS")
    # 500 x 500 cells load and build their MDP; the planner's tables over 4000 steps do not fit.
    large = grid_scenario(tmp_path, 500, 4000)
    res = run_limited("plan", str(large), "--objective", "return")
    assert_refused(res, str(large), "area.cells = [500, 500]", "floor(E/T) = 4000",
                   "needs about", "GiB", "memory limit", "RLIMIT_AS")


@pytest.mark.slow
@pytest.mark.parametrize(("n", "env"), [(20000, {}), (5000, {limits.MEMORY_LIMIT_ENV: "100MB"})])
def test_a_huge_grid_is_refused_before_its_distances(tmp_path: Path, n: int,
                                                     env: dict[str, str]) -> None:
    # The distances through free cells (and the map) come before the rate field at load: the
    # estimate of the whole load is checked before either, with room for neither in the child.
    big = grid_scenario(tmp_path, n, 4 * n, users=1)
    code = textwrap.dedent(f"""
        import resource
        from uavqirl.model.limits import MemoryLimitError
        from uavqirl.model.scenarios.scenario import Scenario
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        try:
            Scenario.load({str(big)!r})
        except MemoryLimitError as err:
            grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
            print("refused", grown, err)
            sys.exit(3)
    """)
    res = run_limited("-c", code, env=env)
    assert res.returncode == 3, res.stderr
    assert f"area.cells = [{n}, {n}]" in res.stdout
    assert "loading the scenario" in res.stdout
    assert int(res.stdout.split()[1]) < 64 * 1024  # kB: nothing large was allocated
    validate = run_limited("scenario", "validate", str(big), env=env)
    assert_refused(validate, str(big), f"area.cells = [{n}, {n}]", "memory limit")


def test_a_raised_limit_is_still_capped_by_the_address_space(tmp_path: Path) -> None:
    big = grid_scenario(tmp_path, 2000, 4000)
    res = run_limited("plan", str(big), "--objective", "esutr",
                      env={limits.MEMORY_LIMIT_ENV: "1TiB"})
    assert_refused(res, "area.cells = [2000, 2000]", "RLIMIT_AS")


def test_train_on_a_huge_grid_is_refused(tmp_path: Path) -> None:
    # 500 x 500 cells load (2000 x 2000 would be refused at load: the rate field)
    big = grid_scenario(tmp_path, 500, 4000)
    res = run_limited("train", str(big), "--algorithm", "qirl", "--episodes", "10")
    assert_refused(res, "area.cells = [500, 500]", "training", "memory limit")


def test_train_with_1e11_episodes_is_refused() -> None:
    res = run_limited("train", "paper-env1", "--algorithm", "qirl", "--episodes",
                      "100000000000")
    assert_refused(res, "episodes = 100000000000", "TiB", "memory limit")


@pytest.mark.slow
def test_evaluate_with_1e11_episodes_is_refused(tmp_path: Path) -> None:
    policy = tmp_path / "p.npz"
    saved = run_limited("train", "paper-env1", "--algorithm", "qirl", "--episodes", "5",
                        "--save", str(policy))
    assert saved.returncode == 0, saved.stderr
    res = run_limited("evaluate", str(policy), "--episodes", "100000000000")
    assert_refused(res, "episodes = 100000000000", "memory limit")


@pytest.mark.slow
def test_gym_make_of_a_huge_grid_is_refused(tmp_path: Path) -> None:
    # 1000 x 1000 cells load (their rate field fits); the environment's table does not
    big = grid_scenario(tmp_path, 1000, 4000)
    code = textwrap.dedent(f"""
        import gymnasium as gym
        from uavqirl.model.limits import MemoryLimitError
        from uavqirl.model.uav.env import register_envs
        register_envs()
        try:
            gym.make("uavqirl/UAVUplink-v0", scenario={str(big)!r})
        except MemoryLimitError as err:
            print("refused:", err)
            sys.exit(3)
    """)
    res = run_limited("-c", code)
    assert res.returncode == 3, res.stderr
    assert "area.cells = [1000, 1000]" in res.stdout
    assert "transition table" in res.stdout


def test_reproduce_with_1e12_seeds_is_refused(tmp_path: Path) -> None:
    res = run_limited("reproduce", "--seeds", "1000000000000", "--out", str(tmp_path / "r"),
                      timeout=60)
    assert_refused(res, "--seeds 1000000000000", "runs, at most 1000000")
    assert not (tmp_path / "r").exists()


def test_reproduce_with_1e11_episodes_is_refused(tmp_path: Path) -> None:
    res = run_limited("reproduce", "--episodes", "100000000000", "--out",
                      str(tmp_path / "r"), timeout=60)
    assert_refused(res, "--episodes 100000000000", "memory limit")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(("body", "count"), [
    ('seeds = 1000000000000\n', "1000000000000 runs"),
    ('seeds = 1\n[sweep.algorithm.random]\nsamples = 10000000\n', "10000000 runs"),
    ('seeds = 10\n[sweep.algorithm.grid]\nalpha = [' + ", ".join(["0.1"] * 400) + ']\n'
     'gamma = [' + ", ".join(["0.9"] * 400) + ']\n', "1600000 runs"),
])
@pytest.mark.slow
def test_a_sweep_of_too_many_runs_is_refused_before_expansion(tmp_path: Path, body: str,
                                                               count: str) -> None:
    sweep = tmp_path / "big.toml"
    head, _, rest = body.partition("\n")
    sweep.write_text(f'[sweep]\nepisodes = 10\nscenarios = ["paper-env1"]\n{head}\n'
                     f'[[sweep.algorithm]]\nname = "qirl"\n{rest}')
    res = run_limited("sweep", str(sweep), "--out", str(tmp_path / "out"), timeout=60)
    assert_refused(res, str(sweep), "sweep:", count, "at most 1000000 runs",
                   "UAVQIRL_MAX_RUNS")
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------
# Just under the limit: runs
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_plan_that_fits_the_address_space_runs(tmp_path: Path) -> None:
    sc_path = grid_scenario(tmp_path, 250, 520, users=90)
    sc = Scenario.load(sc_path)
    estimate = (limits.planner_bytes(sc.n_cells, sc.max_steps)
                + limits.model_bytes(sc.n_cells)
                + limits.rate_field_bytes(sc.n_cells, len(sc.users)))  # at load
    assert HEADROOM / 3 < estimate < HEADROOM  # a real share of the room, under it
    res = run_limited("plan", str(sc_path), "--objective", "return", "--json")
    assert res.returncode == 0, res.stderr
    assert '"steps"' in res.stdout


def test_the_limit_is_a_sharp_threshold(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                        ) -> None:
    from uavqirl.model.planners.planning import plan

    sc = Scenario.load(grid_scenario(tmp_path, 20, 100))
    estimate = (limits.planner_bytes(sc.n_cells, sc.max_steps)
                + limits.model_bytes(sc.n_cells))
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, str(estimate))
    assert plan(sc, "return").steps > 0
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, str(estimate - 1))
    with pytest.raises(limits.MemoryLimitError, match=r"UAVQIRL_MEMORY_LIMIT="):
        plan(sc, "return")


# ---------------------------------------------------------------------------------------------
# The limit's setting
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("text", "value"), [
    ("123", 123), ("8GiB", 8 * 2**30), ("512 MiB", 512 * 2**20), ("2GB", 2 * 10**9),
    ("1.5TiB", int(1.5 * 2**40)), ("1e9", 10**9), ("4k", 4000),
])
def test_parse_size(text: str, value: int) -> None:
    assert limits.parse_size(text) == value


@pytest.mark.parametrize("text", ["", "lots", "-1GiB", "0", "8 parsecs", "nan", "1e999"])
def test_parse_size_refuses(text: str) -> None:
    with pytest.raises(ValueError, match="is not a size"):
        limits.parse_size(text)


def test_a_bad_memory_limit_is_one_line() -> None:
    res = run_limited("plan", "paper-env1", "--objective", "return",
                      env={limits.MEMORY_LIMIT_ENV: "lots"})
    assert_one_error_line(res.returncode, res.stdout, res.stderr,
                          "UAVQIRL_MEMORY_LIMIT = 'lots'", "8GiB")


def test_a_bad_max_runs_is_one_line(tmp_path: Path) -> None:
    sweep = tmp_path / "s.toml"
    sweep.write_text('[sweep]\nepisodes = 1\nseeds = 1\nscenarios = ["paper-env1"]\n'
                     '[[sweep.algorithm]]\nname = "qirl"\n')
    res = run_limited("sweep", str(sweep), "--out", str(tmp_path / "o"),
                      env={"UAVQIRL_MAX_RUNS": "many"})
    assert_one_error_line(res.returncode, res.stdout, res.stderr, "UAVQIRL_MAX_RUNS = 'many'")


def test_default_limit_is_half_the_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(limits.MEMORY_LIMIT_ENV, raising=False)
    phys = limits.physical_memory()
    assert phys is not None
    limit, how = limits.memory_limit()
    room = limits.address_space_room()
    assert limit == min(int(phys * limits.DEFAULT_MEMORY_SHARE), room or limit)
    assert "UAVQIRL_MEMORY_LIMIT" in how or "RLIMIT_AS" in how


def test_count_runs_is_arithmetic() -> None:
    from uavqirl.model.limits import count_runs

    sw = {"seeds": [0, 5, 7], "formulations": ["paper", "arrive"],
          "scenarios": ["paper-env1", {"random": 4, "users": 3, "seed": 0}],
          "algorithm": [{"name": "qirl", "grid": {"alpha": [0.1, 0.2], "k": 3}},
                        {"name": "qlearning-egreedy", "random": {"samples": 6}},
                        {"name": "qirl-grover"}]}
    count, factors = count_runs(sw)
    assert count == 5 * 2 * (2 + 6 + 1) * 3
    assert factors == ("5 scenarios x 2 formulations x 9 hyperparameter settings x 3 seeds")
    assert count_runs({"seeds": 10**12})[0] == 10**12


# ---------------------------------------------------------------------------------------------
# The estimates are honest: never below the real peak, at most twice it
# ---------------------------------------------------------------------------------------------
FACTOR = 2.0


def _warm(tmp_path: Path) -> None:
    """First calls import and cache what later calls reuse: keep that out of the peaks."""
    from uavqirl.agents import BUILT_IN
    from uavqirl.agents.training import train
    from uavqirl.model.planners.planning import plan_model
    from uavqirl.model.uav.env import UAVUplinkEnv
    from uavqirl.model.uav.mdp import build_model

    small = Scenario.load(grid_scenario(tmp_path, 5, 20))
    for objective in ("return", "esutr"):
        plan_model(build_model(small), objective)
    UAVUplinkEnv(small)
    for algorithm in BUILT_IN:  # compiling a kernel allocates too
        train(small, algorithm, 3)


@pytest.mark.parametrize(("n", "users"), [(60, 1), (60, 5), (40, 20)])
def test_model_estimate(tmp_path: Path, n: int, users: int) -> None:
    from uavqirl.model.uav.mdp import build_model

    _warm(tmp_path)
    sc = Scenario.load(grid_scenario(tmp_path, n, 4 * n, users))
    ratio = limits.model_bytes(sc.n_cells) / traced_peak(lambda: build_model(sc))
    assert 1.0 <= ratio <= FACTOR, ratio


@pytest.mark.parametrize("objective", ["return", "esutr"])
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
@pytest.mark.parametrize("steps", [120, 600])
def test_planner_estimate(tmp_path: Path, objective: str, formulation: str, steps: int
                          ) -> None:
    from uavqirl.model.planners.planning import plan_model
    from uavqirl.model.uav.mdp import build_model

    _warm(tmp_path)
    model = build_model(Scenario.load(grid_scenario(tmp_path, 50, steps,
                                                    formulation=formulation)))
    ratio = (limits.planner_bytes(model.n_cells, model.max_steps)
             / traced_peak(lambda: plan_model(model, objective)))
    assert 1.0 <= ratio <= FACTOR, ratio


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_env_estimate(tmp_path: Path, formulation: str) -> None:
    from uavqirl.model.uav.env import UAVUplinkEnv

    _warm(tmp_path)
    sc = Scenario.load(grid_scenario(tmp_path, 60, 240, formulation=formulation))
    estimate = (limits.model_bytes(sc.n_cells)
                + limits.env_bytes(sc.n_cells, formulation == "paper"))
    ratio = estimate / traced_peak(lambda: UAVUplinkEnv(sc))
    assert 1.0 <= ratio <= FACTOR, ratio


TRAIN_CASES = [("qirl", 200_000), ("qlearning-egreedy", 200_000), ("qirl-grover", 20_000),
               ("qlearning-boltzmann", 500)]


@pytest.mark.slow
@pytest.mark.parametrize(("algorithm", "episodes"), TRAIN_CASES)
def test_train_estimate(tmp_path: Path, algorithm: str, episodes: int) -> None:
    from uavqirl.agents.training import train

    _warm(tmp_path)
    # A scenario of its own: the model and the planner's optimum are cached per scenario.
    steps = 240 + 2 * [a for a, _ in TRAIN_CASES].index(algorithm)
    sc = Scenario.load(grid_scenario(tmp_path, 60, steps))
    n, m = sc.n_cells, sc.max_steps
    estimate = (limits.train_episode_bytes(episodes, 50, m) + limits.agent_bytes(n, n)
                + limits.planner_bytes(n, m) + limits.model_bytes(n)
                + limits.model_kept_bytes(n))
    ratio = estimate / traced_peak(lambda: train(sc, algorithm, episodes))
    assert 1.0 <= ratio <= FACTOR, ratio


def _map_scenario(tmp_path: Path, n: int, users: int, image: bool) -> Path:
    """An n x n grid over a generated city (its image or its cell lists), Al-Hourani "urban"
    (line of sight from the map: los = "map")."""
    from uavqirl.model.scenarios.map_keys import map_table
    from uavqirl.model.world.citygen import generate_map
    from uavqirl.model.world.maps import png_bytes

    city = generate_map("mixed", (n, n), 1)
    text = grid_scenario(tmp_path, n, 4 * n, users).read_text().replace(
        "carrier_hz = 2e9", 'model = "al-hourani"\nenvironment = "urban"\ncarrier_hz = 2e9')
    text = text.replace(f"start_m = [10, {20 * n - 10}]", "start_m = [10, 10]").replace(
        f"destination_m = [{20 * n - 10}, 10]", f"destination_m = [{20 * n - 10}, {20 * n - 10}]")
    if image:
        (tmp_path / "city.png").write_bytes(png_bytes(city))
        text += '[map]\nimage = "city.png"\nbuilding_height_m = 40\n'
    else:
        cells = map_table(city)
        text += "[map]\nbuilding_height_m = 40\n" + "".join(
            f"{k} = {v}\n" for k, v in cells.items())
    path = tmp_path / f"city-{n}-{users}-{image}.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(("n", "users", "city"), [(200, 1, None), (150, 10, None),
                                                  (200, 1, "image"), (150, 8, "lists")])
def test_load_estimate(tmp_path: Path, n: int, users: int, city: str | None) -> None:
    from uavqirl.model.world.maps import png_header, png_map_bytes

    path = (grid_scenario(tmp_path, n, 4 * n, users) if city is None
            else _map_scenario(tmp_path, n, users, city == "image"))
    import tomllib

    data = tomllib.loads(path.read_text())  # parsed outside: the text's size, not the grid's
    Scenario.from_dict(data, source=str(path))  # warm: imports, compiled kernels
    image = png_map_bytes(png_header(tmp_path / "city.png", (n, n))) if city == "image" else 0
    estimate = limits.scenario_bytes((n, n), users, has_map=city is not None,
                                     image_bytes=image)
    ratio = estimate / traced_peak(lambda: Scenario.from_dict(data, source=str(path)))
    assert 1.0 <= ratio <= FACTOR, ratio


@pytest.mark.parametrize(("n", "users", "correlation_m"),
                         [(40, 3, 0.0), (40, 3, 50.0), (30, 20, 30.0), (90, 2, 100.0)])
def test_shadowing_estimate(n: int, users: int, correlation_m: float) -> None:
    from uavqirl.model.world.shadowing import shadowing_fields

    shadowing_fields((n, n), (10.0, 10.0), 4.0, correlation_m, 1, users)  # warm: imports, FFT plans

    def generate_and_copy() -> None:
        fields = shadowing_fields((n, n), (10.0, 10.0), 4.0, correlation_m, 1, users)
        np.ascontiguousarray(fields.reshape(users, -1).T)  # the scenario's per-cell copy

    estimate = limits.shadowing_bytes((n, n), users, correlation_m > 0)
    ratio = estimate / traced_peak(generate_and_copy)
    assert 1.0 <= ratio <= FACTOR, ratio
