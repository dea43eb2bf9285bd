"""Hyperparameter sets (`uavqirl.agents.hyperparameter_sets`): the file format and its reader,
and every consumer (``train --hyperparameters``, a sweep file's ``hyperparameters`` key,
``reproduce --hyperparameters``).

The expected values are written out by hand here (the learners' defaults and paper-faithful
overrides as docs/learners.md states them), not taken from the code under test.
"""

from __future__ import annotations

import datetime
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from tests.cli_errors import assert_one_error_line
from uavqirl.agents import (
    QIRL_HYPERPARAMETERS,
    SET_FORMAT,
    SET_VERSION,
    SHARES,
    HyperparameterSetError,
    get_algorithm,
    is_set_file,
    load_set,
    set_names,
    set_to_toml,
)
from uavqirl.agents import hyperparameter_sets as sets_module
from uavqirl.cli import app as cli
from uavqirl.cli.experiment_commands import reproduce_summary
from uavqirl.experiments.storage.results import results
from uavqirl.experiments.sweeps.sweep import load_sweep, run_specs, sweep_spec_info
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.studies.reproduce import ReproduceConfig, reproduce

QIRL_DEFAULTS = {"alpha": 0.000158, "alpha_schedule": "constant", "omega": 0.8, "gamma": 0.95,
                 "k": 0.01}
"""QiRL's defaults, as docs/learners.md gives them."""

SET_TEXT = """\
format = "uavqirl-hyperparameter-set"
version = 1
name = "mymap"

[hyperparameters.qirl]
alpha = 0.002
gamma = 0.9
k = 0.05

[hyperparameters.qlearning-egreedy]
alpha = 0.4
anneal_episodes = 7

[hyperparameters.qlearning-boltzmann]
alpha = 0.3

[provenance]
scenarios = ["paper-env1"]
budget_episodes = 7
"""
"""A set file as a person (or the tuner) writes it: qirl, two Q-learners, a provenance."""


def set_file(folder: Path, text: str = SET_TEXT, name: str = "mymap.toml") -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ---------------------------------------------------------------------------------------------
# The format: writing and reading back
# ---------------------------------------------------------------------------------------------
def test_a_set_file_round_trips_its_values_and_provenance(tmp_path: Path) -> None:
    text = set_to_toml(
        "city",
        {"qirl": {"alpha": np.float64(0.001), "gamma": 0.99, "k": 0.3},
         "qlearning-egreedy": {"alpha": 0.5, "anneal_episodes": np.int64(1500),
                               "schedule": "exponential"}},
        {"scenarios": ("city-manhattan-32", "city-mixed-50"), "budget_episodes": 1500,
         "objective": "mean quality", "best_value": np.float32(0.75), "dropped": None,
         "held_back": {"tuned": 0.93, "paper": 0.81, "note": None},
         "written": datetime.datetime(2026, 1, 2, 3, 4, 5)})
    assert text.startswith("#")
    header = text.split("format =", 1)[0]
    assert "--hyperparameters FILE" in header
    assert "sweep file" in header
    data = tomllib.loads(text)
    assert (data["format"], data["version"], data["name"]) == (
        "uavqirl-hyperparameter-set", 1, "city")
    assert data["hyperparameters"]["qirl"] == {"alpha": 0.001, "gamma": 0.99, "k": 0.3}
    path = set_file(tmp_path, text, "written.toml")
    loaded = load_set(str(path))
    assert loaded.values == {
        "qirl": {"alpha": 0.001, "gamma": 0.99, "k": 0.3},
        "qlearning-egreedy": {"alpha": 0.5, "anneal_episodes": 1500, "schedule": "exponential"}}
    assert isinstance(loaded.values["qlearning-egreedy"]["anneal_episodes"], int)
    # None cannot go to TOML: left out of a table
    assert loaded.provenance == {
        "scenarios": ["city-manhattan-32", "city-mixed-50"], "budget_episodes": 1500,
        "objective": "mean quality", "best_value": 0.75,
        "held_back": {"tuned": 0.93, "paper": 0.81},
        "written": datetime.datetime(2026, 1, 2, 3, 4, 5)}
    assert (loaded.name, loaded.kind, loaded.path) == ("file:city", "file", str(path.resolve()))
    # the record meta.json keeps is JSON
    record = json.loads(json.dumps(loaded.to_json_dict(), allow_nan=False))
    assert record["provenance"]["written"] == "2026-01-02T03:04:05"
    assert record["path"] == str(path.resolve())


def test_the_constants_and_the_label_of_a_file(tmp_path: Path) -> None:
    assert (SET_FORMAT, SET_VERSION) == ("uavqirl-hyperparameter-set", 1)
    assert load_set(str(set_file(tmp_path))).name == "file:mymap"
    # without a name key: the stem
    unnamed = SET_TEXT.replace('name = "mymap"\n', "")
    assert load_set(str(set_file(tmp_path, unnamed, "other.toml"))).name == "file:other"


def test_writing_refuses_what_toml_cannot_hold() -> None:
    with pytest.raises(HyperparameterSetError, match=r"provenance\.runs"):
        set_to_toml("x", {"qirl": {"alpha": 0.1}}, {"runs": [1, None]})
    with pytest.raises(HyperparameterSetError, match=r"provenance\.thing"):
        set_to_toml("x", {"qirl": {"alpha": 0.1}}, {"thing": object()})
    with pytest.raises(HyperparameterSetError, match="name"):
        set_to_toml("two words", {"qirl": {"alpha": 0.1}}, {})
    with pytest.raises(HyperparameterSetError, match=r"hyperparameters\.qirl\.alpha = 2"):
        set_to_toml("x", {"qirl": {"alpha": 2}}, {})


@pytest.mark.parametrize(("text", "is_file"), [
    ("tuned", False), ("city", False), ("city.toml", True), ("./city", True),
    ("sets/city", True), ("/abs/path/x.toml", True), ("city.TOML", False),
])
def test_a_file_ends_in_toml_or_holds_a_path_separator(text: str, is_file: bool) -> None:
    assert is_set_file(text) is is_file


def test_built_in_and_shipped_names(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert set_names()[:2] == ("tuned", "paper")
    folder = tmp_path / "sets"
    set_file(folder, SET_TEXT, "zeta.toml")
    set_file(folder, SET_TEXT, "city.toml")
    set_file(folder, SET_TEXT, "tuned.toml")  # never shadows the built-in set
    (folder / "notes.txt").write_text("not a set", encoding="utf-8")
    monkeypatch.setattr(sets_module, "_shipped_folder", lambda: folder)
    assert set_names() == ("tuned", "paper", "city", "zeta")
    city = load_set("city")
    assert (city.name, city.kind, city.path) == ("city", "file", None)
    assert city.values["qirl"] == {"alpha": 0.002, "gamma": 0.9, "k": 0.05}
    assert load_set("tuned").kind == "defaults"
    # a shipped set by its path is a file like any other
    assert load_set(str(folder / "city.toml")).name == "file:mymap"


# ---------------------------------------------------------------------------------------------
# What a set changes from the defaults
# ---------------------------------------------------------------------------------------------
def test_the_built_in_sets_anneal_over_the_run() -> None:
    tuned, paper = load_set("tuned"), load_set("paper")
    assert tuned.overrides("qirl", 300) == {}
    assert tuned.overrides("qlearning-egreedy", 300) == {"anneal_episodes": 300}
    assert paper.overrides("qirl", 300) == {"gamma": 1.0, "alpha_schedule": "constant"}
    assert paper.overrides("qlearning-egreedy", 300) == {
        "gamma": 1.0, "alpha_schedule": "constant", "epsilon_initial": 1.0,
        "epsilon_final": 0.01, "schedule": "exponential", "anneal_episodes": 300}
    assert paper.overrides("qlearning-boltzmann", 300) == {
        "gamma": 1.0, "alpha_schedule": "constant", "tau_final": 0.01,
        "schedule": "exponential", "anneal_episodes": 300}


def test_a_files_anneal_episodes_survives_and_a_missing_one_anneals_over_the_run(
        tmp_path: Path) -> None:
    s = load_set(str(set_file(tmp_path)))
    assert s.overrides("qlearning-egreedy", 300) == {"alpha": 0.4, "anneal_episodes": 7}
    assert s.overrides("qlearning-boltzmann", 300) == {"alpha": 0.3, "anneal_episodes": 300}
    assert s.overrides("qirl", 300) == {"alpha": 0.002, "gamma": 0.9, "k": 0.05}


def test_qirl_grover_falls_back_to_qirl_and_another_learner_is_refused(tmp_path: Path) -> None:
    assert dict(SHARES) == {"qirl-grover": "qirl"}
    assert get_algorithm("qirl-grover").hyperparameters is QIRL_HYPERPARAMETERS
    assert get_algorithm("qirl").hyperparameters is QIRL_HYPERPARAMETERS
    path = set_file(tmp_path, SET_TEXT.split("[hyperparameters.qlearning-egreedy]")[0]
                    + '[provenance]\nnote = "qirl only"\n')
    s = load_set(str(path))
    assert s.overrides("qirl-grover", 50) == {"alpha": 0.002, "gamma": 0.9, "k": 0.05}
    with pytest.raises(HyperparameterSetError) as info:
        s.overrides("qlearning-egreedy", 50)
    assert str(info.value) == (f"{path.resolve()}: no hyperparameters for qlearning-egreedy "
                               "(the set has: qirl)")
    # where the file gives qirl-grover its own values, they are used
    grover = SET_TEXT.replace("[provenance]", "[hyperparameters.qirl-grover]\nk = 0.7\n\n"
                              "[provenance]")
    assert load_set(str(set_file(tmp_path, grover, "g.toml"))).overrides(
        "qirl-grover", 50) == {"k": 0.7}


# ---------------------------------------------------------------------------------------------
# Bad sets: one line, exit status 2 (through train)
# ---------------------------------------------------------------------------------------------
BAD_FILES = [
    ("unknown learner", SET_TEXT.replace("[hyperparameters.qirl]", "[hyperparameters.qirl2]"),
     ["hyperparameters.qirl2 = ", "unknown learner", "qirl, qirl-grover"]),
    ("unknown hyperparameter", SET_TEXT.replace("k = 0.05", "beta = 0.05"),
     ["hyperparameters.qirl.beta = 0.05", "unknown qirl hyperparameter", "valid: alpha"]),
    ("value out of range", SET_TEXT.replace("alpha = 0.002", "alpha = 2.0"),
     ["hyperparameters.qirl.alpha = 2.0", "must be a number in (0, 1]"]),
    ("value of the wrong type", SET_TEXT.replace("alpha = 0.002", 'alpha = "fast"'),
     ['hyperparameters.qirl.alpha = "fast"', "must be a number"]),
    ("bad TOML", SET_TEXT.replace("gamma = 0.9", "gamma = "),
     ["line 7: TOML syntax error"]),
    ("wrong format", SET_TEXT.replace('"uavqirl-hyperparameter-set"', '"uavqirl-policy"'),
     ['format = "uavqirl-policy"', 'must be "uavqirl-hyperparameter-set"']),
    ("wrong version", SET_TEXT.replace("version = 1", "version = 2"),
     ["version = 2", "must be 1"]),
    ("no format", SET_TEXT.replace('format = "uavqirl-hyperparameter-set"\n', ""),
     ["missing key format"]),
    ("unknown key", "extra = 1\n" + SET_TEXT, ["extra = 1", "unknown key"]),
    ("bad name", SET_TEXT.replace('name = "mymap"', 'name = "my map"'),
     ['name = "my map"', "must be a name"]),
]


@pytest.mark.parametrize(("text", "needles"), [c[1:] for c in BAD_FILES],
                         ids=[c[0] for c in BAD_FILES])
def test_bad_set_files_are_refused_in_one_line(capsys: pytest.CaptureFixture[str],
                                               tmp_path: Path, text: str,
                                               needles: list[str]) -> None:
    path = set_file(tmp_path, text, "bad.toml")
    code, out, err = run(capsys, "train", "paper-env1", "--algorithm", "qirl", "--episodes",
                         "1", "--hyperparameters", str(path))
    assert_one_error_line(code, out, err, str(path), *needles)


@pytest.mark.parametrize(("ref", "needles"), [
    ("nope.toml", ["nope.toml: no such hyperparameter-set file"]),
    ("fast", ['hyperparameter set "fast": no such set', "sets: tuned, paper",
              "a file's name ends in .toml or holds a path"]),
])
def test_a_missing_file_or_an_unknown_name_is_refused_in_one_line(
        capsys: pytest.CaptureFixture[str], ref: str, needles: list[str]) -> None:
    code, out, err = run(capsys, "train", "paper-env1", "--algorithm", "qirl", "--episodes",
                         "1", "--hyperparameters", ref)
    assert_one_error_line(code, out, err, *needles)


def test_train_refuses_a_set_with_resume(capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path) -> None:
    code, out, err = run(capsys, "train", "--episodes", "1", "--hyperparameters", "tuned",
                         "--resume", str(tmp_path / "p.npz"))
    assert_one_error_line(code, out, err, "--hyperparameters tuned", "--resume")


def test_train_refuses_a_learner_the_file_has_not(capsys: pytest.CaptureFixture[str],
                                                  tmp_path: Path) -> None:
    path = set_file(tmp_path, SET_TEXT.split("[hyperparameters.qlearning-egreedy]")[0])
    code, out, err = run(capsys, "train", "paper-env1", "--algorithm", "qlearning-egreedy",
                         "--episodes", "1", "--hyperparameters", str(path))
    assert_one_error_line(code, out, err, "no hyperparameters for qlearning-egreedy",
                          "(the set has: qirl)")


# ---------------------------------------------------------------------------------------------
# train --hyperparameters
# ---------------------------------------------------------------------------------------------
def test_param_overrides_the_set_in_train(capsys: pytest.CaptureFixture[str],
                                          tmp_path: Path) -> None:
    path = set_file(tmp_path)
    code, out, err = run(capsys, "train", "paper-env1", "--algorithm", "qlearning-egreedy",
                         "--episodes", "5", "--hyperparameters", str(path), "--param",
                         "alpha=0.25", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["hyperparameter_set"] == "file:mymap"
    assert data["hyperparameters"] == {
        "alpha": 0.25, "alpha_schedule": "constant", "omega": 0.8, "gamma": 0.95,
        "epsilon_initial": 1.0, "epsilon_final": 0.119, "schedule": "exponential",
        "anneal_episodes": 7}
    # the readable summary names the set and where it came from
    code, out, err = run(capsys, "train", "paper-env1", "--algorithm", "qirl-grover",
                         "--episodes", "5", "--hyperparameters", str(path))
    assert code == 0, err
    words = " ".join(out.split())  # long fields wrap
    assert f"hyperparameter set file:mymap (the file {path.resolve()})" in words
    assert 'alpha=0.002, alpha_schedule="constant", omega=0.8, gamma=0.9, k=0.05' in words


def test_train_without_a_set_keeps_the_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(capsys, "train", "paper-env1", "--algorithm", "qirl", "--episodes",
                         "5", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert "hyperparameter_set" not in data
    assert data["hyperparameters"] == QIRL_DEFAULTS
    code, out, err = run(capsys, "train", "paper-env1", "--algorithm", "qlearning-boltzmann",
                         "--episodes", "5", "--hyperparameters", "tuned", "--json")
    assert code == 0, err
    assert json.loads(out)["hyperparameters"]["anneal_episodes"] == 5


# ---------------------------------------------------------------------------------------------
# A sweep on a set's base, run
# ---------------------------------------------------------------------------------------------
def test_a_sweep_runs_its_grid_on_the_sets_base(tmp_path: Path) -> None:
    set_file(tmp_path / "sets")
    sweep_path = tmp_path / "sweep.toml"
    sweep_path.write_text(
        '[sweep]\nepisodes = 5\nseeds = 1\nscenarios = ["paper-env1"]\n'
        'formulations = ["arrive"]\nhyperparameters = "sets/mymap.toml"\n'
        '[[sweep.algorithm]]\nname = "qirl"\ngrid = {k = [0.3]}\n', encoding="utf-8")
    sweep = load_sweep(sweep_path)
    run_specs(sweep.runs(), tmp_path / "out", sweep_spec_info(sweep), workers=1,
              progress=False)
    (row,) = results(tmp_path / "out")
    assert row["hyperparameters"] == {"alpha": 0.002, "alpha_schedule": "constant",
                                      "omega": 0.8, "gamma": 0.9, "k": 0.3}
    spec = json.loads((tmp_path / "out" / "spec.json").read_text(encoding="utf-8"))
    assert spec["hyperparameter_set"]["name"] == "file:mymap"
    assert spec["hyperparameter_set"]["provenance"] == {"scenarios": ["paper-env1"],
                                                        "budget_episodes": 7}


# ---------------------------------------------------------------------------------------------
# reproduce --hyperparameters tuned,FILE
# ---------------------------------------------------------------------------------------------
def test_reproduce_refuses_bad_sets_up_front(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                             ) -> None:
    with pytest.raises(ValueError, match=r"^--hyperparameters tuned,fast: hyperparameter set "
                                         r"\"fast\": no such set"):
        ReproduceConfig.make(seeds=1, episodes=10, tunings="tuned,fast")
    a = set_file(tmp_path / "a", SET_TEXT, "x.toml")
    b = set_file(tmp_path / "b", SET_TEXT, "x.toml")
    with pytest.raises(ValueError, match="two sets are labelled file:mymap"):
        ReproduceConfig.make(seeds=1, episodes=10, tunings=f"{a},{b}")
    qirl_only = set_file(tmp_path, SET_TEXT.split("[hyperparameters.qlearning-egreedy]")[0],
                         "qirl.toml")
    with pytest.raises(ValueError, match="no hyperparameters for qlearning-egreedy"):
        ReproduceConfig.make(seeds=1, episodes=10, tunings=f"tuned,{qirl_only}")
    out = tmp_path / "out"
    bad = set_file(tmp_path, SET_TEXT.replace("version = 1", "version = 9"), "bad.toml")
    code, stdout, err = run(capsys, "reproduce", "--out", str(out), "--no-progress",
                            "--hyperparameters", f"tuned,{bad}")
    assert_one_error_line(code, stdout, err, f"--hyperparameters tuned,{bad}", "version = 9")
    assert not out.exists()


def test_reproduce_pairs_each_run_with_its_sets_label(tmp_path: Path, tiny: Scenario) -> None:
    path = set_file(tmp_path)
    config = ReproduceConfig(seeds=2, episodes=30, algorithms=("qirl-grover",),
                             scenarios=(tiny,), formulations=("arrive",),
                             tunings=(str(path), "paper"))
    pairs = config.tuned_runs()
    assert [t for t, _ in pairs] == ["file:mymap"] * 2 + ["paper"] * 2
    assert {spec.hyperparameters["k"] for t, spec in pairs if t == "file:mymap"} == {0.05}
    assert {spec.hyperparameters["gamma"] for t, spec in pairs if t == "paper"} == {1.0}
    # the first set's QiRL seed 0 saves the policy: none here (qirl-grover is not qirl)
    assert config.label(str(path)) == "file:mymap"
    assert config.set_records()["paper"]["kind"] == "paper"


@pytest.mark.slow
def test_reproduce_labels_a_file_set_in_the_tables_and_records_it(tmp_path: Path,
                                                                 tiny: Scenario) -> None:
    path = set_file(tmp_path)
    config = ReproduceConfig(seeds=1, episodes=20, algorithms=("qirl", "qlearning-egreedy"),
                             scenarios=(tiny,), formulations=("arrive",),
                             tunings=("tuned", str(path)))
    assert f"--hyperparameters tuned,{path} (" in config.command()
    out = tmp_path / "r"
    summary = reproduce(out, config, workers=1, progress=False)
    runs = pd.read_parquet(out / "runs.parquet")
    assert sorted(runs["tuning"].unique()) == ["file:mymap", "tuned"]
    got = {(r["tuning"], r["algorithm"]): json.loads(r["hyperparameters"])
           for _, r in runs.iterrows()}
    assert got[("file:mymap", "qirl")] == {"alpha": 0.002, "alpha_schedule": "constant",
                                           "omega": 0.8, "gamma": 0.9, "k": 0.05}
    assert got[("file:mymap", "qlearning-egreedy")]["anneal_episodes"] == 7
    assert got[("file:mymap", "qlearning-egreedy")]["alpha"] == 0.4
    assert got[("tuned", "qirl")] == QIRL_DEFAULTS
    assert got[("tuned", "qlearning-egreedy")]["anneal_episodes"] == 20
    meta: dict[str, Any] = json.loads((out / "meta.json").read_text(encoding="utf-8"))
    assert meta["tunings"] == ["tuned", "file:mymap"]
    record = meta["hyperparameter_sets"]["file:mymap"]
    assert (record["reference"], record["path"]) == (str(path), str(path.resolve()))
    assert record["values"]["qirl"] == {"alpha": 0.002, "gamma": 0.9, "k": 0.05}
    assert record["provenance"] == {"scenarios": ["paper-env1"], "budget_episodes": 7}
    spec = json.loads((out / "spec.json").read_text(encoding="utf-8"))
    assert spec["hyperparameter_sets"]["file:mymap"]["path"] == str(path.resolve())
    report = (out / "report.md").read_text(encoding="utf-8")
    section = report.split("## Hyperparameter sets", 1)[1].split("\n## ", 1)[0]
    assert f"`file:mymap` (from the file {path.resolve()})" in section
    assert "| tuned |" in section or "| file:mymap |" in section
    assert "file:mymap" in reproduce_summary(summary)
