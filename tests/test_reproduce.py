"""Tests of `uavqirl reproduce` (uavqirl.studies.reproduce): the real pipeline, tiny settings.

One reproduction of every algorithm on both presets under both formulations, 2 seeds x 60
episodes (32 runs), is made once for the module; the tests check what it wrote against
references computed here: the exact optima from `uavqirl.plan`, returns and ESUTRs summed from
the scenario's reward field, statistics with numpy and scipy.stats, the columns typed in
docs/outputs.md. An interrupted command-line run (killed with SIGKILL) is resumed and compared
with the uninterrupted one.
"""

from __future__ import annotations

import base64
import hashlib
import itertools
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from scipy import stats

import uavqirl
from tests.shared import ALGORITHMS, FORMULATIONS, PRESETS
from uavqirl import Scenario, plan
from uavqirl.cli.app import main
from uavqirl.experiments.runs import comparable, resolve_params
from uavqirl.experiments.storage.store import (
    StoreError,
    count_finished,
    finished_ids,
    finished_runs,
    is_complete_shard,
)
from uavqirl.model.scenarios.scenario import preset_text
from uavqirl.reporting.documents.report import ReportData
from uavqirl.reporting.figures import plots
from uavqirl.studies.readme_figures import readme_figures
from uavqirl.studies.reproduce import ReproduceConfig, reproduce

pytestmark = pytest.mark.slow  # whole reproductions: `make test-fast` leaves them out

ROOT = Path(__file__).resolve().parents[1]
SEEDS, EPISODES = 2, 60
CONFIG = ReproduceConfig.make(seeds=SEEDS, episodes=EPISODES)  # the CLI's --seeds 2 --episodes 60
CLI_ARGS = ["--seeds", str(SEEDS), "--episodes", str(EPISODES)]
N_RUNS = len(ALGORITHMS) * len(PRESETS) * len(FORMULATIONS) * SEEDS
CHECKPOINTS = [10, 20, 30, 40, 50, 60]  # every 10 episodes (reproduce's default), the last
TABLES = ("episodes", "checkpoints", "runs", "optima")
LABELS = {plots.algorithm_label(a): a for a in ALGORITHMS}

# A 4 x 4 grid of 20 m cells, 20 steps: for the --force test (a Scenario object, not a preset).
TINY_TOML = """
name = "tiny4"
[area]
x_m = [0, 80]
y_m = [0, 80]
cells = [4, 4]
[uav]
altitude_m = 10
speed_mps = 10
slot_s = 2
max_flight_s = 40
start_m = [10, 70]
destination_m = [70, 10]
[channel]
carrier_hz = 2e9
bandwidth_hz = 10e6
[[users]]
position_m = [30, 30]
power_w = 1.0
noise_w = 1.0
bandwidth_hz = 2e6
"""


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """The uninterrupted reproduction (Python API, two workers, no progress bar)."""
    out = tmp_path_factory.mktemp("reproduce") / "out"
    summary = reproduce(out, CONFIG, workers=2, progress=False)
    return out, summary


def table(out: Path, name: str) -> pd.DataFrame:
    return pd.read_parquet(out / f"{name}.parquet")


def documented_columns(name: str, teams: bool = False) -> list[str]:
    """The columns docs/outputs.md lists for a table, in its order (a team reproduction's
    tables: ``teams``, with the rows whose meaning says "teams only")."""
    text = (ROOT / "docs" / "outputs.md").read_text(encoding="utf-8")
    section = text.split(f"### {name}\n", 1)[1].split("\n### ", 1)[0]
    columns: list[str] = []
    for line in section.splitlines():
        if not line.startswith("| ") or line.startswith("| column"):
            continue
        if line.split("|")[-2].strip().startswith("teams only") and not teams:
            continue
        first = line.split("|")[1].strip()
        columns += [c.strip() for c in first.split(",")]
    return columns


def temporary_files(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.startswith(".") and p.name.endswith(".tmp")]


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in folder.rglob("*") if p.is_file() and p.name != "lock"}


def trajectory_return(scenario: Scenario, cells: list[tuple[int, int]],
                      formulation: str = "paper") -> float:
    """A trajectory's return from the reward field: R of each cell moved into, the bonus
    instead of the destination's rate, the boundary reward for a rebound (a repeated cell);
    under ``arrive`` a trajectory that ends elsewhere than at the destination ended in a
    mission failure, whose step earns -bonus instead (docs/formulations.md)."""
    field = scenario.reward_field()
    bonus = scenario.destination_factor * field.max()
    rewards = []
    for a, b in itertools.pairwise(cells):
        if a == b:
            rewards.append(scenario.boundary)
        elif b == scenario.destination_cell:
            rewards.append(bonus)
        else:
            rewards.append(field[b])
    if formulation == "arrive" and cells[-1] != scenario.destination_cell:
        rewards[-1] = -bonus
    return float(sum(rewards))


def cells_of(value: Any) -> list[tuple[int, int]]:
    return [(int(c[0]), int(c[1])) for c in json.loads(value)]


# ---------------------------------------------------------------------------------------------
# What a reproduction writes
# ---------------------------------------------------------------------------------------------
def test_summary_and_files(base: tuple[Path, dict[str, Any]]) -> None:
    out, summary = base
    assert (summary["runs"], summary["ran"], summary["skipped"]) == (N_RUNS, N_RUNS, 0)
    assert 0 < summary["learning_wall_s"] < summary["total_wall_s"]
    assert summary["outputs_wall_s"] > 0
    assert Path(summary["report_md"]) == out / "report.md"
    for name in ("episodes.parquet", "checkpoints.parquet", "runs.parquet", "optima.parquet",
                 "meta.json", "report.md", "report.html", "spec.json", "state.json"):
        assert (out / name).is_file(), name
    figures = {"fig3a_returns", "greedy_quality"} | {
        f"{kind}_{s}_{f}" for kind in ("fig3_trajectories", "qirl_policy")
        for s in PRESETS for f in FORMULATIONS}
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted(
        f"{name}.{ext}" for name in figures for ext in ("png", "svg"))
    for name in figures:
        assert (out / "figures" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / "figures" / f"{name}.svg").read_text(encoding="utf-8").lstrip() \
            .startswith("<?xml")
    assert sorted(p.name for p in (out / "scenarios").iterdir()) == [f"{s}.toml"
                                                                     for s in PRESETS]
    assert len(finished_ids(out)) == N_RUNS
    assert count_finished(out) == N_RUNS
    assert len(list((out / "policies").glob("*.npz"))) == len(PRESETS) * len(FORMULATIONS)
    assert temporary_files(out) == []
    assert json.loads((out / "state.json").read_text())["finished"] is True


def test_tables_have_the_documented_rows_and_columns(base: tuple[Path, dict[str, Any]]
                                                     ) -> None:
    out, _ = base
    frames = {name: table(out, name) for name in TABLES}
    for name, frame in frames.items():
        assert list(frame.columns) == documented_columns(name), name
    ep, cp, runs, opt = (frames[n] for n in TABLES)
    assert len(ep) == N_RUNS * EPISODES
    assert len(cp) == N_RUNS * len(CHECKPOINTS)
    assert len(runs) == N_RUNS
    assert len(opt) == len(PRESETS) * len(FORMULATIONS)
    keys = ["algorithm", "scenario", "formulation", "seed"]
    expected = {(a, s, f, seed) for a in ALGORITHMS for s in PRESETS for f in FORMULATIONS
                for seed in range(SEEDS)}
    assert set(runs[keys].itertuples(index=False, name=None)) == expected
    assert not runs.duplicated(keys).any()
    for frame in (ep, cp, runs):
        for column in ("algorithm", "scenario", "formulation"):
            assert pd.api.types.is_string_dtype(frame[column])
        assert pd.api.types.is_integer_dtype(frame["seed"])
        assert pd.api.types.is_bool_dtype(frame["reached"])
    assert pd.api.types.is_integer_dtype(ep["episode"])
    assert pd.api.types.is_integer_dtype(
        ep["length"])
    assert pd.api.types.is_float_dtype(ep["return"])
    for column in ("final_return", "optimum_return", "quality", "greedy_esutr", "esutr_optimum",
                   "wall_s", "data_bits"):
        assert pd.api.types.is_float_dtype(runs[column]), column
    assert pd.api.types.is_integer_dtype(runs["episodes_to_threshold"])
    assert (runs["episodes"] == EPISODES).all()
    for value in runs["hyperparameters"]:
        assert isinstance(json.loads(value), dict)
    # nullable columns hold null where undefined: ESUTR unless the rollout arrives
    assert runs.loc[~runs["reached"], "greedy_esutr"].isna().all()
    assert cp.loc[~cp["reached"], "greedy_esutr"].isna().all()


def test_episodes_count_from_one_and_never_beat_the_exact_optimum(
        base: tuple[Path, dict[str, Any]]) -> None:
    out, _ = base
    ep = table(out, "episodes")
    for (scenario_name, formulation), rows in ep.groupby(["scenario", "formulation"]):
        scenario = Scenario.load(scenario_name)
        optimum = plan(scenario, "return", formulation).value
        assert rows["return"].max() <= optimum * (1 + 1e-12)
        assert (rows["length"] >= 1).all()
        assert (rows["length"] <= scenario.max_steps).all()
        if formulation == "paper":  # an episode that does not arrive runs out of steps
            assert (rows.loc[~rows["reached"], "length"] == scenario.max_steps).all()
    for _, rows in ep.groupby(["algorithm", "scenario", "formulation", "seed"]):
        assert rows["episode"].tolist() == list(range(1, EPISODES + 1))


def test_optima_are_the_planners_and_their_trajectories_attain_them(
        base: tuple[Path, dict[str, Any]]) -> None:
    out, _ = base
    for _, o in table(out, "optima").iterrows():
        scenario = Scenario.load(o["scenario"])
        assert o["optimum_return"] == plan(scenario, "return", o["formulation"]).value
        assert o["esutr_optimum"] == plan(scenario, "esutr").value
        best = cells_of(o["optimum_return_trajectory"])
        assert best[0] == scenario.start_cell
        assert best[-1] == scenario.destination_cell
        assert trajectory_return(scenario, best) == pytest.approx(o["optimum_return"],
                                                                  rel=1e-12)
        esutr = cells_of(o["esutr_trajectory"])
        field = scenario.reward_field()
        assert esutr[-1] == scenario.destination_cell
        assert np.mean([field[c] for c in esutr[1:]]) == pytest.approx(o["esutr_optimum"],
                                                                        rel=1e-12)
        assert 0 < o["shortest_path_esutr"] <= o["esutr_optimum"]


def test_quality_is_recomputed_from_the_greedy_rollouts(base: tuple[Path, dict[str, Any]]
                                                        ) -> None:
    out, _ = base
    cp = table(out, "checkpoints")
    refs = {(s, f): (plan(Scenario.load(s), "return", f).value,
                     plan(Scenario.load(s), "esutr").value)
            for s in PRESETS for f in FORMULATIONS}
    for _, c in cp.iterrows():
        ret, esutr = refs[(c["scenario"], c["formulation"])]
        if c["formulation"] == "paper":
            expected = max(0.0, c["greedy_return"] / ret)
        else:
            expected = 0.0 if pd.isna(c["greedy_esutr"]) else c["greedy_esutr"] / esutr
        assert c["quality"] == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert 0.0 <= c["quality"] <= 1.0
    keys = ["algorithm", "scenario", "formulation", "tuning", "seed"]
    assert sorted(cp["episode"].unique()) == CHECKPOINTS
    runs = table(out, "runs")
    last = cp[cp["episode"] == EPISODES].set_index(keys)
    for _, r in runs.iterrows():
        key = tuple(r[k] for k in keys)
        scenario = Scenario.load(r["scenario"])
        assert r["quality"] == last.loc[key, "quality"]
        assert r["final_return"] == last.loc[key, "greedy_return"]
        assert bool(r["reached"]) == bool(last.loc[key, "reached"])
        hits = cp[(cp[keys] == pd.Series(dict(zip(keys, key, strict=True)))).all(axis=1)
                  & (cp["quality"] >= 0.9)]["episode"]
        assert (None if hits.empty else int(hits.min())) == (
            None if pd.isna(r["episodes_to_threshold"]) else int(r["episodes_to_threshold"]))
        cells = cells_of(r["trajectory"])
        assert cells[0] == scenario.start_cell
        assert len(cells) - 1 <= scenario.max_steps
        assert trajectory_return(scenario, cells, r["formulation"]) == pytest.approx(
            r["final_return"], rel=1e-12)
        assert bool(r["reached"]) == (cells[-1] == scenario.destination_cell)
        field = scenario.reward_field()
        steps = [field[c] for c in cells[1:]]
        assert r["data_bits"] == pytest.approx(sum(steps) * scenario.slot_s, rel=1e-12)
        user_rates = json.loads(r["user_mean_rate_bps"])
        assert len(user_rates) == len(scenario.users)
        assert sum(user_rates) == pytest.approx(np.mean(steps), rel=1e-12)


def test_meta_records_the_scenario_files_and_the_settings(base: tuple[Path, dict[str, Any]]
                                                          ) -> None:
    out, _ = base
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert list(meta)[:6] == ["package_version", "date", "machine", "seeds", "episodes",
                              "hyperparameters"]
    assert meta["package_version"] == uavqirl.__version__
    assert meta["seeds"] == list(range(SEEDS))
    assert meta["episodes"] == EPISODES
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d.*", meta["date"])
    assert meta["machine"]
    for algorithm in ALGORITHMS:
        expected = dict(resolve_params(algorithm, {}))
        if "anneal_episodes" in expected:  # Q-learning anneals over the run
            expected["anneal_episodes"] = EPISODES
        assert meta["hyperparameters"][algorithm] == expected
    assert set(meta["scenario_files"]) == set(PRESETS)
    for name, entry in meta["scenario_files"].items():
        assert entry["source"] == f"preset:{name}"
        assert entry["toml"] == preset_text(name)  # the file as shipped
        assert (out / entry["file"]).read_text(encoding="utf-8") == entry["toml"]
        assert entry["sha256"] == hashlib.sha256(entry["toml"].encode()).hexdigest()
        assert Scenario.from_toml(entry["toml"]) == Scenario.load(name)


# ---------------------------------------------------------------------------------------------
# The report and the figures show the data
# ---------------------------------------------------------------------------------------------
def report_tables(markdown: str) -> dict[str, list[dict[str, str]]]:
    """Every '### SCENARIO · FORMULATION' section's table, as rows of header -> cell."""
    out = {}
    for section in markdown.split("\n### ")[1:]:
        title, _, body = section.partition("\n")
        lines = [ln for ln in body.splitlines() if ln.startswith("|")]
        if " · " not in title or not lines:
            continue
        split = [[c.strip() for c in ln.strip().strip("|").split(" | ")] for ln in lines]
        out[title] = [dict(zip(split[0], row, strict=True)) for row in split[2:]]
    return out


def close(text: str, value: float, digits: int = 4) -> bool:
    """``text`` shows ``value`` to ``digits`` significant digits."""
    return math.isclose(float(text), value, rel_tol=0.6 * 10 ** (1 - digits), abs_tol=1e-300)


def test_report_tables_are_the_data(base: tuple[Path, dict[str, Any]]) -> None:
    out, _ = base
    tables = report_tables((out / "report.md").read_text(encoding="utf-8"))
    runs, cp = table(out, "runs"), table(out, "checkpoints")
    opt = table(out, "optima").set_index(["scenario", "formulation"])
    assert sorted(tables) == sorted(f"{s} · {f}" for s in PRESETS for f in FORMULATIONS)
    checked = 0
    for title, rows in tables.items():
        scenario, formulation = title.split(" · ")
        assert sorted(LABELS[r["algorithm"]] for r in rows) == sorted(ALGORITHMS)
        for row in rows:
            algorithm = LABELS[row["algorithm"]]
            mine = runs[(runs["scenario"] == scenario) & (runs["formulation"] == formulation)
                        & (runs["algorithm"] == algorithm)]
            n = len(mine)
            assert row["seeds"] == str(n) == str(SEEDS)
            # episodes to threshold, from the checkpoints: +inf for a seed that never gets there
            per_seed = []
            for seed in mine["seed"]:
                c = cp[(cp["scenario"] == scenario) & (cp["formulation"] == formulation)
                       & (cp["algorithm"] == algorithm) & (cp["seed"] == seed)]
                hit = c.loc[c["quality"] >= 0.9, "episode"]
                per_seed.append(float(hit.min()) if not hit.empty else math.inf)
            median = float(np.median(per_seed))
            cell = row["episodes to q ≥ 0.9 (median; seeds reached)"]
            assert cell == ("never" if math.isinf(median) else f"{median:g}") \
                + f" ({sum(map(math.isfinite, per_seed))}/{n} reached)"
            final = mine["final_return"].to_numpy()
            half = stats.t.ppf(0.975, n - 1) * final.std(ddof=1) / math.sqrt(n)
            mean_text, half_text = row["final return (mean ± 95% CI)"].split(" ± ")
            assert close(mean_text, final.mean())
            assert half_text == "0" if half == 0 else close(half_text, half)
            q = mine["quality"].to_numpy()
            assert row["quality (median [min, max])"] == \
                f"{np.median(q):.3f} [{q.min():.3f}, {q.max():.3f}]"
            esutr = mine["greedy_esutr"].dropna().to_numpy(dtype=float)
            esutr_cell = row["greedy ESUTR (bit/s, median; seeds defined)"]
            assert esutr_cell.endswith(f"({esutr.size}/{n})")
            pct = row["ESUTR / optimum (%)"]
            if esutr.size:
                assert close(esutr_cell.split(" ")[0], float(np.median(esutr)))
                ratio = np.median(esutr) / opt.loc[(scenario, formulation), "esutr_optimum"]
                assert float(pct) == pytest.approx(100 * ratio, abs=0.051)
            else:
                assert esutr_cell.startswith("—")
                assert pct == "—"
            assert row["arrives (seeds)"] == f"{int(mine['reached'].sum())}/{n}"
            assert close(row["data (bit, mean)"], mine["data_bits"].mean())
            rates = np.mean([json.loads(v) for v in mine["user_mean_rate_bps"]], axis=0)
            shown = row["user mean rates (bit/s, mean)"].split("; ")
            assert len(shown) == rates.size
            assert all(close(s, v) for s, v in zip(shown, rates, strict=True))
            assert close(row["wall time (s, mean)"], mine["wall_s"].mean())
            checked += 1
    assert checked == len(ALGORITHMS) * len(PRESETS) * len(FORMULATIONS)


def test_report_html_is_self_contained(base: tuple[Path, dict[str, Any]]) -> None:
    out, _ = base
    page = (out / "report.html").read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>")
    assert "<style>" in page
    assert not re.search(r"<link|<script|src=\"(?!data:)|href=\"http|url\(", page)
    images = re.findall(r'<img [^>]*src="data:image/png;base64,([^"]+)"', page)
    embedded = sorted(base64.b64decode(data) for data in images)
    assert embedded == sorted(p.read_bytes() for p in (out / "figures").glob("*.png"))
    markdown = (out / "report.md").read_text(encoding="utf-8")
    for section in ("## Verdicts", "## Results", "## What the paper's MDP rewards",
                    "## Definitions", "## Provenance"):
        assert section in markdown
    links = re.findall(r"!\[[^]]*\]\((figures/[^)]+)\)", markdown)
    assert sorted(links) == sorted(f"figures/{p.name}" for p in (out / "figures").glob("*.png"))


def with_gid(ax: Any, gid: str) -> list[Any]:
    return [a for a in ax.get_children() if a.get_gid() == gid]


def moving_mean(values: np.ndarray, window: int) -> np.ndarray:
    return np.array([values[max(0, i - window + 1): i + 1].mean() for i in range(values.size)])


def test_figures_of_the_data(base: tuple[Path, dict[str, Any]]) -> None:
    """The figures drawn from the reproduction's tables hold its lines, bands and paths."""
    out, _ = base
    ep, runs, opt = table(out, "episodes"), table(out, "runs"), table(out, "optima")
    fig = plots.fig3a_returns(ep, opt)
    for s in PRESETS:
        for f in FORMULATIONS:
            (ax,) = [a for a in fig.axes if a.get_title() == f"{s}, {f}"]
            (optimum,) = with_gid(ax, "optimum")
            assert np.allclose(optimum.get_ydata(), 1.0)  # returns are over the optimum
            best = plan(Scenario.load(s), "return", f).value
            for algorithm in ALGORITHMS:
                rows = ep[(ep["scenario"] == s) & (ep["formulation"] == f)
                          & (ep["algorithm"] == algorithm)]
                curves = np.array([moving_mean(g.sort_values("episode")["return"].to_numpy(),
                                               20) for _, g in rows.groupby("seed")]) / best
                (mean,) = with_gid(ax, f"mean:{algorithm}")
                assert np.allclose(mean.get_ydata(), curves.mean(axis=0))
                assert with_gid(ax, f"band:{algorithm}")
    for s in PRESETS:
        scenario = Scenario.load(s)
        for f in FORMULATIONS:
            mine = runs[(runs["scenario"] == s) & (runs["formulation"] == f)]
            o = opt[(opt["scenario"] == s) & (opt["formulation"] == f)].iloc[0]
            fig = plots.fig3_trajectories(scenario, mine, o["optimum_return_trajectory"])
            for algorithm in ALGORITHMS:
                rows = mine[mine["algorithm"] == algorithm].sort_values(["quality", "seed"])
                cells = cells_of(rows.iloc[0]["trajectory"])  # the lower median of two seeds
                (ax,) = [a for a in fig.axes for c in a.get_children()
                         if c.get_gid() == f"trajectory:{algorithm}"]
                (line,) = with_gid(ax, f"trajectory:{algorithm}")
                centres = np.array([scenario.cell_centre_m(c) for c in cells])
                assert np.allclose(line.get_xydata(), centres)
                for gid in ("reward-field", "users", "start", "destination"):
                    assert with_gid(ax, gid), gid
                # every repeated cell is labelled, or inside a loop box
                repeated = {c for c, k in Counter(cells).items() if k > 1}
                covered = set()
                for text in with_gid(ax, "visits"):
                    covered.add(scenario.cell_of(text.get_position()))
                for box in with_gid(ax, "loop"):
                    x0, y0 = box.get_xy()
                    x1, y1 = x0 + box.get_width(), y0 + box.get_height()
                    covered |= {r for r in repeated
                                if x0 < scenario.cell_centre_m(r)[0] < x1
                                and y0 < scenario.cell_centre_m(r)[1] < y1}
                assert covered == repeated


# ---------------------------------------------------------------------------------------------
# An existing folder, --force, --resume
# ---------------------------------------------------------------------------------------------
def test_cli_refuses_an_existing_folder(base: tuple[Path, dict[str, Any]],
                                        capsys: pytest.CaptureFixture[str]) -> None:
    out, _ = base
    before = snapshot(out)
    assert main(["reproduce", "--out", str(out), *CLI_ARGS, "--no-progress"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert str(out) in lines[0]
    assert "--resume" in lines[0]
    assert "--force" in lines[0]
    assert snapshot(out) == before  # nothing touched


def run_files(out: Path) -> set[str]:
    """The ids of the finished runs (in the shards)."""
    return finished_ids(out) if (out / "runs").is_dir() else set()


def test_interrupted_cli_run_resumes_to_the_uninterrupted_results(
        base: tuple[Path, dict[str, Any]], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    reference, _ = base
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "uavqirl", "reproduce", "--out", str(out), *CLI_ARGS]
    with open(tmp_path / "stderr1", "wb") as err:
        proc = subprocess.Popen([*command, "--workers", "1"], stdout=subprocess.DEVNULL,
                                stderr=err, start_new_session=True)
        try:
            deadline = time.monotonic() + 120
            while len(run_files(out)) < 2 and proc.poll() is None:
                assert time.monotonic() < deadline, "no run finished in 120 s"
                time.sleep(0.02)
            os.killpg(proc.pid, signal.SIGKILL)  # the command, its pool and their helpers
        finally:
            proc.wait()
    done = run_files(out)
    assert proc.returncode == -signal.SIGKILL
    assert 2 <= len(done) < N_RUNS, "the run finished before it could be interrupted"
    for p in (out / "runs").iterdir():  # every shard is whole, no temporary file is read
        assert p.name.startswith(".") or is_complete_shard(p)
    assert not (out / "runs.parquet").exists()
    assert not (out / "report.md").exists()

    # without --resume (or --force) an interrupted folder is refused, and left as it is
    before = snapshot(out)
    assert main(["reproduce", "--out", str(out), *CLI_ARGS, "--no-progress"]) == 2
    message = capsys.readouterr().err.strip()
    assert "interrupted" in message
    assert "--resume" in message
    assert "\n" not in message
    assert snapshot(out) == before

    resumed = subprocess.run([*command, "--resume"], capture_output=True, text=True,
                             timeout=300, check=False)
    assert resumed.returncode == 0, resumed.stderr
    # the summary table, and the progress bar (runs done, elapsed, ETA) on stderr
    assert "quality (median)" in resumed.stdout
    assert "greedy q>=0.9 (episodes)" in resumed.stdout
    assert re.search(rf"{N_RUNS} runs \({N_RUNS - len(done)} run now, {len(done)} already "
                     r"done\)", resumed.stdout)
    assert f"runs: {N_RUNS}/{N_RUNS}" in resumed.stderr
    assert "elapsed" in resumed.stderr
    assert "ETA" in resumed.stderr
    assert temporary_files(out) == []
    assert json.loads((out / "state.json").read_text())["finished"] is True

    # the same results as the uninterrupted reproduction, bitwise, timings aside
    for name in TABLES:
        mine, theirs = table(out, name), table(reference, name)
        if name == "runs":
            mine, theirs = mine.drop(columns="wall_s"), theirs.drop(columns="wall_s")
        pd.testing.assert_frame_equal(mine, theirs, check_exact=True)
    a, b = finished_runs(out), finished_runs(reference)
    assert a.keys() == b.keys()
    assert all(comparable(a[k]) == comparable(b[k]) for k in a)


def test_force_replaces_and_a_different_folder_is_refused(
        base: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    out = tmp_path / "copy"
    shutil.copytree(base[0], out)
    tiny = Scenario.from_toml(TINY_TOML)
    other = ReproduceConfig(seeds=1, episodes=20, algorithms=("qirl", "qlearning-egreedy"),
                            scenarios=(tiny,), formulations=("arrive",))
    before = snapshot(out)
    with pytest.raises(StoreError, match=r"different reproduce.*--force"):
        reproduce(out, other, workers=1, progress=False)
    assert snapshot(out) == before
    summary = reproduce(out, other, force=True, workers=1, progress=False)
    assert (summary["runs"], summary["ran"]) == (2, 2)
    runs = table(out, "runs")
    assert sorted(runs["algorithm"]) == ["qirl", "qlearning-egreedy"]
    assert set(runs["scenario"]) == {"tiny4"}
    assert set(runs["formulation"]) == {"arrive"}
    assert set(table(out, "episodes")["scenario"]) == {"tiny4"}
    assert len(run_files(out)) == 2
    assert len(list((out / "policies").glob("*.npz"))) == 1
    # nothing of the reproduction it replaced is left to be mistaken for this one's
    assert sorted(p.name for p in (out / "figures").iterdir()) == sorted(
        f"{name}.{ext}" for name in ("fig3a_returns", "greedy_quality",
                                     "fig3_trajectories_tiny4_arrive", "qirl_policy_tiny4_arrive")
        for ext in ("png", "svg"))
    assert [p.name for p in (out / "scenarios").iterdir()] == ["tiny4.toml"]
    meta = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert meta["seeds"] == [0]
    assert meta["episodes"] == 20
    assert meta["scenario_files"]["tiny4"]["source"] == "<memory>"
    assert Scenario.from_toml(meta["scenario_files"]["tiny4"]["toml"]) == tiny
    assert temporary_files(out) == []


def test_readme_figures_are_redrawn_smaller(base: tuple[Path, dict[str, Any]],
                                            tmp_path: Path) -> None:
    out, _ = base
    chosen = (("fig3a", "", ""), ("trajectories", "paper-env2", "arrive"),
              ("policy", "paper-env1", "paper"))
    paths = readme_figures(out, tmp_path / "docs", dpi=100, figures=chosen)
    assert [p.name for p in paths] == ["fig3a_returns.png",
                                       "fig3_trajectories_paper-env2_arrive.png",
                                       "qirl_policy_paper-env1_paper.png"]
    for p in paths:
        data = p.read_bytes()
        width = int.from_bytes(data[16:20], "big")
        # at 100 dpi: 3.5 in, the trajectories beside their visit maps 7.16 in
        inches = (plots.DOUBLE_COLUMN_WIDTH_IN if p.name.startswith("fig3_trajectories")
                  else plots.COLUMN_WIDTH_IN)
        assert width == round(inches * 100)
        assert len(data) < (out / "figures" / p.name).stat().st_size  # the report's: 300 dpi
    assert temporary_files(tmp_path) == []
    with pytest.raises(ValueError, match="figure kind"):
        readme_figures(out, tmp_path / "docs", figures=(("map", "paper-env1", "paper"),))


def test_a_policy_file_without_its_seed_is_read(base: tuple[Path, dict[str, Any]],
                                                tmp_path: Path) -> None:
    """A policy file whose metadata's seed is null (unknown) is read, after those of known
    seed: the report keeps the lowest known seed of a setting."""
    out = tmp_path / "copy"
    shutil.copytree(base[0], out)
    known = {}
    for p in sorted((out / "policies").glob("*.npz")):
        with np.load(p, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        info = json.loads(str(arrays["metadata"][()]))
        known[(Scenario.from_toml(info["scenario_toml"]).name, info["formulation"])] = (
            info["seed"], arrays["table/probabilities"])
        if info["formulation"] == "paper":  # the same policy, as a file of unknown seed
            info["seed"] = None
            arrays["metadata"] = np.array(json.dumps(info))
            with open(out / "policies" / f"unknown-{p.name}", "wb") as fh:
                np.savez(fh, **arrays)
    data = ReportData.from_dir(out)
    assert set(data.policies) == set(known)
    assert len(known) == 4
    for key, policy in data.policies.items():
        assert policy.seed == known[key][0] == 0
        assert np.array_equal(policy.probabilities, known[key][1])
    for p in (out / "policies").glob("*.npz"):
        if not p.name.startswith("unknown-"):
            p.unlink()
    data = ReportData.from_dir(out)  # only the files of unknown seed are left for `paper`
    assert {k: v.seed for k, v in data.policies.items()} == {
        (s, "paper"): None for s in PRESETS}


def test_a_reproduction_runs_the_built_in_learners_unless_told(monkeypatch: pytest.MonkeyPatch
                                                                ) -> None:
    from uavqirl.agents import ALGORITHMS as REGISTRY
    from uavqirl.agents import QiRL

    class Extra(QiRL):
        name = "extra-qirl"

    monkeypatch.setitem(REGISTRY, Extra.name, Extra)
    assert ReproduceConfig().algorithms == ALGORITHMS
    assert ReproduceConfig(algorithms=(*ALGORITHMS, Extra.name)).runs()[-1].algorithm == Extra.name
