"""Teams of UAVs through the run machinery: records, ``train``, sweeps, ``reproduce --suite multi``.

A team run's record has every key of a one-UAV record (read for the team) and the team's own
(`uavqirl.experiments.team_runs`); its figures are checked against the team planner, the
learner's own training and a replay in the team environment.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from tests.cli_errors import assert_one_error_line
from tests.test_reproduce import documented_columns
from uavqirl.agents.team import TEAM_ALGORITHMS, train_team
from uavqirl.cli import app as cli
from uavqirl.experiments.runs import RunSpec, comparable, execute, resolve_params
from uavqirl.experiments.storage.shards import decode_shard, encode_shard
from uavqirl.experiments.sweeps.sweep import load_sweep, run_specs
from uavqirl.experiments.sweeps.sweepfile import SweepError
from uavqirl.experiments.team_runs import TEAM_RECORD_KEYS, split_trajectory, team_optimum
from uavqirl.model.objectives import team_quality
from uavqirl.model.planners.team_interval import team_interval
from uavqirl.model.planners.team_planning import plan_team
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import ACTION_DELTAS
from uavqirl.model.world import maps
from uavqirl.model.world.citygen import generate_map
from uavqirl.multi import parallel_env
from uavqirl.studies.reproduce import ReproduceConfig, reproduce
from uavqirl.studies.suites import SUITES, get_suite

TEAM_TOML = """
name = "tiny-team"
[area]
x_m = [0, 80]
y_m = [0, 80]
cells = [4, 4]
[uav]
altitude_m = 10
speed_mps = 10
slot_s = 2
max_flight_s = 24
start_m = [[10, 70], [70, 70]]
destination_m = [[70, 10], [10, 10]]
[channel]
carrier_hz = 2e9
bandwidth_hz = 10e6
[[users]]
position_m = [10, 30]
power_w = 1.0
noise_w = 1.0
bandwidth_hz = 2e6
[[users]]
position_m = [70, 50]
power_w = 1.0
noise_w = 1.0
bandwidth_hz = 2e6
[[users]]
position_m = [30, 10]
power_w = 1.0
noise_w = 1.0
bandwidth_hz = 2e6
"""
"""4 x 4 cells of 20 m, two UAVs crossing (UAV 0 top left to bottom right, UAV 1 top right to
bottom left), 12 steps, three users."""


TEAM3_TOML = (TEAM_TOML.replace('name = "tiny-team"', 'name = "tiny-team3"')
              .replace("start_m = [[10, 70], [70, 70]]", "start_m = [[10, 70], [70, 70], [10, 10]]")
              .replace("destination_m = [[70, 10], [10, 10]]",
                       "destination_m = [[70, 10], [10, 10], [70, 70]]"))
"""tiny-team with a third UAV from the bottom left to the top right."""


@pytest.fixture(scope="module")
def team3_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("team3") / "tiny-team3.toml"
    path.write_text(TEAM3_TOML, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def team_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("team") / "tiny-team.toml"
    path.write_text(TEAM_TOML, encoding="utf-8")
    return path


def team() -> Scenario:
    return Scenario.from_toml(TEAM_TOML)


def spec(algorithm: str = "qlearning-egreedy", formulation: str = "arrive", seed: int = 3,
         episodes: int = 150, observation: str = "own") -> RunSpec:
    return RunSpec(algorithm=algorithm, scenario=team(), formulation=formulation, seed=seed,
                   episodes=episodes, params=resolve_params(algorithm, {}),
                   checkpoint_every=10, observation=observation)


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def replay(scenario: Scenario, formulation: str, paths: list[list[list[int]]]
           ) -> tuple[float, list[list[int]]]:
    """The team env flown along recorded paths: (team return, users served per step).

    Each UAV's action is the move between its consecutive cells; a UAV that stays in place
    tried a move that rebounds (one off the grid or into the other UAV: any rebound earns the
    same, and serves nobody).
    """
    env = parallel_env(scenario=scenario, formulation=formulation)
    env.reset(seed=0)
    moves = {d: a for a, d in enumerate(ACTION_DELTAS)}
    total, served = 0.0, []
    t = 0
    while env.agents:
        actions = {}
        for name in env.agents:
            j = int(name.split("_")[1])
            here, there = paths[j][t], paths[j][t + 1]
            d = (there[0] - here[0], there[1] - here[1])
            if d in moves:
                actions[name] = moves[d]
            else:  # stayed: a move that rebounds from here (the edge, or the other UAV)
                actions[name] = _rebounding_action(scenario, here, paths, j, t)
        _, rewards, _, _, infos = env.step(actions)
        total += sum(float(r) for r in rewards.values())
        served.append(sorted({int(k) for info in infos.values()
                              for k in info["served_users"]}))
        t += 1
    return total, served


def _rebounding_action(scenario: Scenario, here: list[int], paths: list[list[list[int]]],
                       j: int, t: int) -> int:
    n1, n2 = scenario.cells
    occupied = {tuple(p[min(t + 1, len(p) - 1)]) for i, p in enumerate(paths) if i != j
                and t + 1 < len(p)} | {tuple(p[t]) for i, p in enumerate(paths)
                                       if i != j and t < len(p) - 1}
    for a, (dx, dy) in enumerate(ACTION_DELTAS):
        x, y = here[0] + dx, here[1] + dy
        if not (0 <= x < n1 and 0 <= y < n2) or (x, y) in occupied:
            return a
    raise AssertionError("a UAV stayed in place with no move that rebounds")


# ---------------------------------------------------------------------------------------------
# A team run's record
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_a_team_record_reads_the_one_uav_keys_for_the_team(formulation: str) -> None:
    s = spec(formulation=formulation)
    record = execute(s)
    one = execute(RunSpec(algorithm=s.algorithm, scenario=team().uav_scenario(0),
                          formulation=formulation, seed=1, episodes=20, params=s.params,
                          checkpoint_every=10))
    assert set(one) <= set(record)
    assert set(record) - set(one) == set(TEAM_RECORD_KEYS)
    optimum = plan_team(team(), "return", formulation).value
    assert record["optimum_return"] == optimum == team_optimum(team(), formulation)
    failed = any(record["uav_failed"])
    assert record["quality"] == team_quality(record["final_return"], failed, optimum)
    assert record["reached_destination"] == all(record["uav_arrived"])
    assert record["greedy_esutr"] is None
    assert record["esutr_optimum"] is None
    # the learner's own training, measured the same way
    training = train_team(team(), s.algorithm, s.seed, episodes=s.episodes,
                          formulation=formulation, every=10, optimum=optimum)
    assert record["final_return"] == training.greedy_return
    assert record["curves"]["return"] == training.returns.tolist()
    assert [cp["quality"] for cp in record["checkpoints"]] == training.qualities.tolist()
    assert record["steps_total"] == int(training.lengths.sum())
    # the greedy flight: each UAV from its start, one cell a step, served users as the env
    paths = split_trajectory(record["trajectory"], record["uav_steps"])
    assert [p[0] for p in paths] == [list(c) for c in team().uav_start_cells()]
    for p in paths:
        assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) <= 1 for a, b in itertools.pairwise(p))
    serving = np.array(record["serving"])
    assert serving.shape == (max(len(p) for p in paths) - 1, len(team().users))
    total, served = replay(team(), formulation, paths)
    assert total == pytest.approx(record["final_return"], rel=1e-12)
    assert served == [sorted(np.flatnonzero(row >= 0).tolist()) for row in serving]


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_a_three_uav_run_measures_its_return_over_the_lower_bound(formulation: str) -> None:
    three = Scenario.from_toml(TEAM3_TOML)
    assert three.n_uavs == 3
    record = execute(RunSpec(algorithm="qlearning-egreedy", scenario=three,
                             formulation=formulation, seed=2, episodes=40,
                             params=resolve_params("qlearning-egreedy", {}),
                             checkpoint_every=10))
    assert record["n_uavs"] == 3
    assert record["optimum_return"] is None
    assert record["quality"] is None
    assert all(cp["quality"] is None for cp in record["checkpoints"])
    interval = team_interval(three, formulation)  # computed afresh, not through the cache
    assert record["lower_bound"] == interval.lower_bound
    failed = any(record["uav_failed"])
    expected = 0.0 if failed else max(0.0, record["final_return"] / interval.lower_bound)
    assert record["return_over_lower_bound"] == expected
    if not failed and formulation == "paper":
        assert record["return_over_lower_bound"] == record["final_return"] / interval.lower_bound
    assert record["gap"] == interval.gap
    assert 0.0 <= record["gap"] < 1.0
    assert interval.lower_bound <= interval.upper_bound


def test_a_two_uav_run_keeps_its_quality_and_adds_the_interval() -> None:
    record = execute(spec(formulation="paper", episodes=40))
    optimum = plan_team(team(), "return", "paper").value
    assert record["quality"] == team_quality(record["final_return"], any(record["uav_failed"]),
                                             optimum)
    interval = team_interval(team(), "paper", exact=False)
    assert record["lower_bound"] == interval.lower_bound <= optimum <= interval.upper_bound
    assert record["gap"] == interval.gap


def test_data_bits_count_the_users_served_at_their_uavs_cells() -> None:
    record = execute(spec(formulation="paper", episodes=80))
    s = team()
    field = s.user_rate_field()
    paths = split_trajectory(record["trajectory"], record["uav_steps"])
    bits = 0.0
    per_user = np.zeros(len(s.users))
    for t, row in enumerate(record["serving"]):
        for k, j in enumerate(row):
            if j >= 0:
                x, y = paths[j][t + 1]
                per_user[k] += field[x, y, k]
    bits = per_user.sum() * s.slot_s
    assert record["data_bits"] == pytest.approx(bits, rel=1e-12)
    steps = len(record["serving"])
    assert record["user_mean_rate_bps"] == pytest.approx((per_user / steps).tolist())


def test_team_runs_are_deterministic_and_survive_a_shard() -> None:
    a, b = execute(spec(seed=5)), execute(spec(seed=5))
    assert comparable(a) == comparable(b)
    back = decode_shard(encode_shard([a]))[0]
    assert comparable(back) == comparable(a)
    assert (split_trajectory(back["trajectory"], back["uav_steps"])
            == split_trajectory(a["trajectory"], a["uav_steps"]))


def test_the_observation_names_a_run_only_when_it_is_not_own() -> None:
    own = spec()
    assert own.run_id == RunSpec(algorithm=own.algorithm, scenario=own.scenario,
                                 formulation=own.formulation, seed=own.seed,
                                 episodes=own.episodes, params=own.params,
                                 checkpoint_every=10).run_id
    others = spec(observation="others")
    assert others.run_id != own.run_id
    assert execute(others)["observation"] == "others"
    with pytest.raises(ValueError, match="observation = 'theirs'"):
        spec(observation="theirs")


# ---------------------------------------------------------------------------------------------
# uavqirl train
# ---------------------------------------------------------------------------------------------
def test_train_a_team_prints_the_team(team_file: Path, capsys: pytest.CaptureFixture[str]
                                      ) -> None:
    code, out, err = run(capsys, "train", str(team_file), "--algorithm", "qlearning-boltzmann",
                         "--episodes", "120", "--formulation", "arrive", "--seed", "2")
    assert (code, err) == (0, "")
    assert "2 UAVs" in out
    assert "team optimum" in out
    assert "UAV 1" in out
    code, out, err = run(capsys, "train", str(team_file), "--algorithm", "qlearning-boltzmann",
                         "--episodes", "120", "--formulation", "arrive", "--seed", "2",
                         "--json")
    assert (code, err) == (0, "")
    doc = json.loads(out)
    training = train_team(team(), "qlearning-boltzmann", 2, episodes=120, formulation="arrive",
                          every=50)
    assert doc["quality"] == training.final_quality
    assert doc["episode_returns"] == training.returns.tolist()
    assert doc["optimum_return"] == plan_team(team(), "return", "arrive").value
    assert [len(t) for t in doc["greedy"]["trajectories"]] == [len(t) for t in
                                                               training.trajectories]
    assert doc["n_uavs"] == 2
    assert doc["observation"] == "own"


@pytest.mark.parametrize(("extra", "needles"), [
    (["--algorithm", "qirl-grover"], ["--algorithm qirl-grover", "team"]),
    (["--algorithm", "qirl", "--save", "p.npz"], ["--save p.npz", "2 UAVs"]),
    (["--algorithm", "qirl", "--episodes", "0"], ["--episodes 0"]),
])
def test_train_refuses_what_a_team_cannot_do(team_file: Path, extra: list[str],
                                             needles: list[str],
                                             capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["train", str(team_file), "--episodes", "5", *extra]
    code, out, err = run(capsys, *argv)
    assert_one_error_line(code, out, err, *needles)


def test_train_refuses_a_team_observation_for_one_uav(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    code, out, err = run(capsys, "train", "paper-env1", "--algorithm", "qirl", "--episodes",
                         "5", "--observation", "others")
    assert_one_error_line(code, out, err, "--observation others", "one UAV")


# ---------------------------------------------------------------------------------------------
# Sweeps
# ---------------------------------------------------------------------------------------------
def test_a_sweep_over_a_team_runs_its_runs(team_file: Path, tmp_path: Path) -> None:
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(f"""
[sweep]
episodes = 60
seeds = 2
formulations = ["paper", "arrive"]
scenarios = ["{team_file}"]
[[sweep.algorithm]]
name = "qirl"
[[sweep.algorithm]]
name = "qlearning-egreedy"
grid = {{ alpha = [0.1, 0.5] }}
""", encoding="utf-8")
    runs = load_sweep(sweep).runs()
    assert len(runs) == 2 * 2 * 3
    out = tmp_path / "out"
    summary = run_specs(runs, out, {"kind": "sweep", "source": str(sweep)}, workers=1,
                        progress=False)
    assert summary.ran == len(runs)
    from uavqirl.experiments.sweeps.sweep import results

    rows = results(out)
    assert {r["n_uavs"] for r in rows} == {2}
    assert all(0.0 <= r["quality"] <= 1.0 + 1e-12 for r in rows)
    # each run is the run `train_team` gives
    r = next(r for r in rows if r["algorithm"] == "qirl" and r["formulation"] == "arrive")
    training = train_team(team(), "qirl", r["seed"], episodes=60, formulation="arrive",
                          every=50)
    assert r["final_return"] == training.greedy_return


def test_a_sweep_refuses_a_learner_that_cannot_make_a_team(team_file: Path, tmp_path: Path
                                                           ) -> None:
    sweep = tmp_path / "bad.toml"
    sweep.write_text(f"""
[sweep]
episodes = 10
seeds = 1
scenarios = ["paper-env1", "{team_file}"]
[[sweep.algorithm]]
name = "qirl"
[[sweep.algorithm]]
name = "qirl-grover"
""", encoding="utf-8")
    with pytest.raises(SweepError, match=r"sweep\.algorithm\[1\]\.name = \"qirl-grover\": "
                                         r"cannot make a team \(tiny-team has 2 UAVs\)"):
        load_sweep(sweep)


# ---------------------------------------------------------------------------------------------
# reproduce --suite multi
# ---------------------------------------------------------------------------------------------
def test_the_multi_suite_names_teams_of_two_to_four_and_the_team_learners() -> None:
    multi = get_suite("multi")
    assert multi.scenarios == ("team-paper-env1", "team-city-16", "team3-paper-env1",
                               "team3-city-16", "team4-paper-env1", "team4-city-16")
    assert multi.algorithms == TEAM_ALGORITHMS
    assert [Scenario.load(name).n_uavs for name in multi.scenarios] == [2, 2, 3, 3, 4, 4]
    config = ReproduceConfig.make(seeds=2, suite="multi")
    assert config.algorithms == TEAM_ALGORITHMS
    assert config.episodes == 2000
    assert config.command() == "uavqirl reproduce --seeds 2 --episodes 2000 --suite multi"
    assert all(not r.save_policy for r in config.runs())
    assert "multi" in SUITES


def test_team_paper_env1_is_paper_env1_with_a_second_uav() -> None:
    a, b = Scenario.load("team-paper-env1"), Scenario.load("paper-env1")
    assert a.uav_scenario(0).to_dict() | {"name": "x"} == b.to_dict() | {"name": "x"}
    assert a.uav_start_cells() == ((0, 9), (9, 9))
    assert a.uav_destination_cells() == ((9, 0), (0, 0))


@pytest.mark.parametrize("name", ["team3-city-16", "team4-city-16"])
def test_the_larger_city_teams_are_team_city_16_with_more_uavs(name: str) -> None:
    two, more = Scenario.load("team-city-16"), Scenario.load(name)
    assert more.to_dict() | {"name": "x", "uav": {}} == two.to_dict() | {"name": "x", "uav": {}}
    starts, ends = more.uav_start_cells(), more.uav_destination_cells()
    assert starts[:2] == two.uav_start_cells()
    assert ends[:2] == two.uav_destination_cells()
    assert len(set(starts)) == len(set(ends)) == more.n_uavs == int(name[4])
    assert more.city_map is not None
    street = ~more.city_map.buildings & ~more.city_map.no_fly
    assert all(street[c] for c in (*starts, *ends))


def test_team_city_16_is_its_generated_map() -> None:
    s = Scenario.load("team-city-16")
    shipped = maps.read_png(Path(__file__).resolve().parents[1]
                            / "src/uavqirl/model/scenarios/presets/maps/team-city-16.png", (16, 16))
    generated = generate_map("manhattan", (16, 16), 4)
    assert shipped == generated
    assert s.city_map is not None
    for layer in ("buildings", "no_fly", "landing"):
        assert np.array_equal(getattr(s.city_map, layer), getattr(generated, layer))
    street = ~s.city_map.buildings & ~s.city_map.no_fly
    assert all(street[s.cell_of(u.position_m)] for u in s.users)
    assert s.uav_start_cells() == ((0, 0), (15, 15))
    assert s.uav_destination_cells() == ((15, 15), (0, 0))
    assert s.altitude_m < (s.city_map.building_height_m or 0.0)  # it flies the streets
    los = s.los()[s.free_cells()]
    assert 0.02 < los.mean() < 0.9


def test_reproduce_refuses_teams_beside_one_uav_and_learners_without_teams(team_file: Path
                                                                           ) -> None:
    with pytest.raises(ValueError, match="all teams or all one-UAV"):
        ReproduceConfig(seeds=1, episodes=5, scenarios=(str(team_file), "paper-env1"),
                        algorithms=("qirl",)).sources()
    with pytest.raises(ValueError, match="algorithms: qirl-grover cannot make a team"):
        ReproduceConfig(seeds=1, episodes=5, scenarios=(str(team_file),)).sources()


@pytest.mark.slow
def test_reproduce_writes_the_team_report(team_file: Path, tmp_path: Path) -> None:
    config = ReproduceConfig(seeds=3, episodes=80, algorithms=TEAM_ALGORITHMS,
                             scenarios=(str(team_file),), suite="multi", checkpoint_every=10)
    out = tmp_path / "multi"
    summary = reproduce(out, config, workers=1, progress=False)
    assert summary["runs"] == 3 * 3 * 2
    text = (out / "report.md").read_text(encoding="utf-8")
    for needle in ("teams of UAVs", "Team optima", "tiny-team · arrive", "C1", "Provenance"):
        assert needle in text
    verdicts = json.loads((out / "verdicts.json").read_text(encoding="utf-8"))
    assert {v["claim"] for v in _records(verdicts)} == {"C1", "C2", "C3", "C4", "C5"}
    runs = pd.read_parquet(out / "runs.parquet")
    assert set(TEAM_RECORD_KEYS) <= set(runs.columns)
    optima = pd.read_parquet(out / "optima.parquet")
    for name, frame in (("runs", runs), ("optima", optima)):
        assert list(frame.columns) == documented_columns(name, teams=True), name
    for formulation in ("paper", "arrive"):
        row = optima[optima["formulation"] == formulation].iloc[0]
        assert row["optimum_return"] == plan_team(team(), "return", formulation).value
        assert len(json.loads(row["optimum_return_trajectory"])) == 2
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert "team_optimum_tiny-team_arrive.png" in figures
    assert "team_trajectories_tiny-team_paper_qirl.png" in figures
    assert (out / "report.html").is_file()
    # the budget that ran (not the multi suite's 2000 or 300), and each median of episodes
    # to θ with a seed that never reaches it (null) as +inf, worked here by hand
    assert "Each run learned for 80 episodes, its greedy policy measured every 10 episodes" \
        in text
    for formulation in ("paper", "arrive"):
        section = text.split(f"### tiny-team · {formulation}\n", 1)[1].split("\n### ", 1)[0]
        for algorithm in TEAM_ALGORITHMS:
            mine = runs[(runs["formulation"] == formulation) & (runs["algorithm"] == algorithm)]
            cells = []
            for column in ("greedy_episodes", "behaviour_episodes"):
                e = sorted(float("inf") if pd.isna(v) else float(v) for v in mine[column])
                median = e[1]  # of 3 seeds, the middle one
                cells.append(("never" if median == float("inf") else f"{median:g}")
                             + f" ({sum(v != float('inf') for v in e)}/3 reached)")
            assert f"| {cells[0]} | {cells[1]} |" in section, (formulation, algorithm, cells)


def _records(verdicts: Any) -> list[dict[str, Any]]:
    return verdicts["verdicts"] if isinstance(verdicts, dict) else verdicts


@pytest.mark.slow
def test_a_three_uav_reproduction_reports_the_return_over_the_lower_bound(
        team3_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = ReproduceConfig(seeds=2, episodes=30, algorithms=("qlearning-egreedy",),
                             scenarios=(str(team3_file),), suite="multi", checkpoint_every=10)
    out = tmp_path / "multi3"
    reproduce(out, config, workers=1, progress=False)
    three = Scenario.from_toml(TEAM3_TOML)
    runs = pd.read_parquet(out / "runs.parquet")
    optima = pd.read_parquet(out / "optima.parquet")
    for name, frame in (("runs", runs), ("optima", optima)):
        assert list(frame.columns) == documented_columns(name, teams=True), name
    assert runs["quality"].isna().all()
    for formulation in ("paper", "arrive"):
        interval = team_interval(three, formulation)
        row = optima[optima["formulation"] == formulation].iloc[0]
        assert pd.isna(row["optimum_return"])
        assert (row["lower_bound"], row["upper_bound"], row["gap"]) == (
            interval.lower_bound, interval.upper_bound, interval.gap)
        assert json.loads(row["optimum_return_trajectory"]) == [
            [list(c) for c in t] for t in interval.trajectories]
        mine = runs[runs["formulation"] == formulation]
        for _, r in mine.iterrows():
            failed = any(json.loads(r["uav_failed"]))
            assert r["return_over_lower_bound"] == team_quality(r["final_return"], failed,
                                                                interval.lower_bound)
            assert r["gap"] == interval.gap
    text = (out / "report.md").read_text(encoding="utf-8")
    for needle in ("return / lower bound", "final return / lower bound, median [IQR]",
                   "lower bound (plan)", "upper bound", "| gap |", "not judged",
                   "best-response plan (lower bound) of tiny-team3", "tiny-team3 · arrive"):
        assert needle in text, needle
    verdicts = json.loads((out / "verdicts.json").read_text(encoding="utf-8"))
    assert _records(verdicts) == []  # no exact optimum: nothing the claims can judge
    # the results listing shows them too
    code, listing, err = run(capsys, "results", str(out))
    assert (code, err) == (0, "")
    assert "ret/lower" in listing
    assert "gap" in listing
    rows = json.loads(run(capsys, "results", str(out), "--json")[1])
    assert all(r["quality"] is None and r["return_over_lower_bound"] is not None for r in rows)
