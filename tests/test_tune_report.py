"""The tuning report (`uavqirl.studies.tuning.report`): files, figures, numbers, edge cases."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import optuna
import pytest
from PIL import Image

from uavqirl.experiments.storage.atomic import is_temporary
from uavqirl.studies.tuning.report import REPORT_NAME, figure_names, write_report
from uavqirl.studies.tuning.report_figures import slice_figure

optuna.logging.set_verbosity(optuna.logging.WARNING)

QIRL_SPACE = {
    "alpha": {"scale": "log", "low": 1e-3, "high": 1.0, "values": []},
    "epsilon": {"scale": "logit", "low": 1e-3, "high": 0.999, "values": []},
    "k": {"scale": "categorical", "low": None, "high": None, "values": [1, 2, 4]},
}
QL_SPACE = {"alpha": {"scale": "linear", "low": 0.0, "high": 1.0, "values": []}}


def _qirl_study(complete: int = 6, pruned: int = 2, failed: int = 1) -> optuna.Study:
    """A QiRL study: alpha on a log scale, epsilon searched in log10-odds, k categorical."""
    study = optuna.create_study(study_name="qirl-study", direction="maximize",
                                sampler=optuna.samplers.RandomSampler(seed=0))
    plan = ["complete"] * complete + ["pruned"] * pruned + ["failed"] * failed
    order = plan[::3] + plan[1::3] + plan[2::3]  # the states interleaved
    for i, state in enumerate(order):
        trial = study.ask()
        alpha = trial.suggest_float("alpha", 1e-3, 1.0, log=True)
        odds = trial.suggest_float("epsilon", -3.0, 3.0)
        k = trial.suggest_categorical("k", [1, 2, 4])
        epsilon = 1 / (1 + 10**-odds)
        trial.set_user_attr("searched", {"alpha": alpha, "epsilon": epsilon, "k": k})
        trial.set_user_attr("wall_s", 1.5 + i)
        quality = 0.5 + 0.1 * math.log10(alpha) / 3 + 0.3 * epsilon + 0.02 * k
        trial.set_user_attr("speed", None if i % 4 == 0 else 100.0 + i)
        trial.report(quality / 2, 100)
        if state == "complete":
            trial.report(quality * 0.9, 200)
            study.tell(trial, quality)
        elif state == "pruned":
            study.tell(trial, state=optuna.trial.TrialState.PRUNED)
        else:
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
    return study


def _ql_study(complete: int = 1) -> optuna.Study:
    """A Q-learning study of one searched hyperparameter: few trials."""
    study = optuna.create_study(study_name="ql-study", direction="maximize",
                                sampler=optuna.samplers.RandomSampler(seed=0))
    for i in range(complete + 2):
        trial = study.ask()
        alpha = trial.suggest_float("alpha", 0.0, 1.0)
        trial.set_user_attr("searched", {"alpha": alpha})
        trial.set_user_attr("wall_s", 2.0)
        trial.set_user_attr("speed", 250.0)
        trial.report(0.3, 100)
        if i < complete:
            study.tell(trial, 0.4 + 0.1 * alpha)
        elif i == complete:
            study.tell(trial, state=optuna.trial.TrialState.PRUNED)
        else:
            study.tell(trial, state=optuna.trial.TrialState.FAIL)
    return study


EXTRA: dict[str, dict[str, Any]] = {
    "qirl": {
        "defaults": {"alpha": 0.119, "epsilon": 0.3, "k": 2, "gamma": 0.9},
        "defaults_value": 0.6123,
        "heldout": {"seeds": [100, 101, 102, 103], "scenarios": ["env3"], "tuned": 0.8456,
                    "defaults": 0.7012, "difference": 0.1444, "interval": [0.0321, 0.2567],
                    "verdict": "tuned better than the defaults",
                    "rule": "better where the interval's lower bound is above 0"}},
    "qlearning-egreedy": {"defaults": {"alpha": 0.5}, "defaults_value": None, "heldout": None},
}
"""Each learner's defaults and held-back comparison in the summary."""


def _best(study: optuna.Study) -> dict[str, Any]:
    t = study.best_trial
    return {"trial": t.number, "value": t.value, "speed": t.user_attrs["speed"],
            "hyperparameters": dict(t.user_attrs["searched"])}


def _summary(studies: dict[str, optuna.Study]) -> dict[str, Any]:
    learners: dict[str, Any] = {}
    for name, study in studies.items():
        states = [t.state for t in study.trials]
        learners[name] = {
            "study": study.study_name,
            "trials": {"complete": states.count(optuna.trial.TrialState.COMPLETE),
                       "pruned": states.count(optuna.trial.TrialState.PRUNED),
                       "failed": states.count(optuna.trial.TrialState.FAIL)},
            "wall_s": 123.456, "best": _best(study),
        }
        learners[name] |= EXTRA[name]
    return {
        "command": "uavqirl tune --trials 9 --report out", "package_version": "9.8.7",
        "scenarios": ["env1", "env2"], "holdout_scenarios": ["env3"],
        "formulations": ["paper", "normalised"], "sampler": "TPESampler(seed=7)",
        "pruner": "MedianPruner(n_warmup_steps=100)",
        "objective": "the median greedy quality over the runs, last 10 episodes",
        "budget": {"trials": 9, "scenarios": 2, "formulations": 2, "seeds": 3,
                   "episodes": 200, "runs_per_trial": 12},
        "space": {"qirl": QIRL_SPACE, "qlearning-egreedy": QL_SPACE},
        "learners": learners,
    }


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path], str]:
    studies = {"qirl": _qirl_study(), "qlearning-egreedy": _ql_study()}
    folder = tmp_path_factory.mktemp("tune") / "report"  # not there yet: created
    paths = write_report(folder, studies, _summary(studies))
    return folder, paths, (folder / REPORT_NAME).read_text(encoding="utf-8")


def test_every_file_is_written_and_nothing_else(written: tuple[Path, list[Path], str]) -> None:
    folder, paths, _ = written
    expected = ["history-qirl.png", "importances-qirl.png", "slice-qirl.png",
                "history-qlearning-egreedy.png", "slice-qlearning-egreedy.png", REPORT_NAME]
    assert [p.name for p in paths] == expected
    assert all(p.parent == folder and p.is_file() for p in paths)
    assert sorted(p.name for p in folder.iterdir()) == sorted(expected)
    assert not [p for p in folder.iterdir() if is_temporary(p)]


def test_figures_open_with_a_sensible_size(written: tuple[Path, list[Path], str]) -> None:
    _, paths, _ = written
    for path in paths:
        if path.suffix != ".png":
            continue
        with Image.open(path) as image:
            image.verify()
        with Image.open(path) as image:
            width, height = image.size
            assert image.format == "PNG"
            assert 500 <= width <= 2000, (path.name, image.size)
            assert 300 <= height <= 2000, (path.name, image.size)
            # not blank: the figure has dark (text, marks) and light (background) pixels
            grey = image.convert("L")
            low, high = grey.getextrema()
            assert low < 100
            assert high > 240


def test_report_gives_the_summarys_numbers(written: tuple[Path, list[Path], str]) -> None:
    _, _, text = written
    for fragment in (
        "`uavqirl tune --trials 9 --report out`", "9.8.7", "`env1`, `env2`", "`env3`",
        "`paper`, `normalised`", "TPESampler(seed=7)", "MedianPruner(n_warmup_steps=100)",
        "the median greedy quality over the runs, last 10 episodes",
        "9 trials", "12 runs", "200 episodes",
        "| 0.846 | 0.701 | +0.144 | [0.032, 0.257] | tuned better than the defaults |",
        "Verdict rule: better where the interval's lower bound is above 0",
        "123.5 s", "0.612", "`qirl-study`", "`ql-study`", "not compared",
    ):
        assert fragment in text, fragment
    for study in (_qirl_study(), _ql_study()):  # the same trials again (seeded)
        best = study.best_trial
        speed = best.user_attrs["speed"]
        assert (f"| {best.value:.3f} (trial {best.number}) | "
                f"{'never' if speed is None else repr(speed)} |") in text


def test_hyperparameters_beside_the_defaults(written: tuple[Path, list[Path], str]) -> None:
    _, _, text = written
    best = _qirl_study().best_trial.user_attrs["searched"]
    assert f"| QiRL | `alpha` | log [0.001, 1.0] | 0.119 | {best['alpha']!r} |" in text
    assert f"| QiRL | `epsilon` | logit [0.001, 0.999] | 0.3 | {best['epsilon']!r} |" in text
    assert f"| QiRL | `k` | one of 1, 2, 4 | 2 | {best['k']!r} |" in text
    assert "| QiRL | `gamma` | not searched | 0.9 | - |" in text
    assert "`alpha` | linear [0.0, 1.0] | 0.5 |" in text
    # Optuna's own coordinates (epsilon in log10-odds) are never shown
    odds = _qirl_study().best_trial.params["epsilon"]
    assert repr(odds) not in text


def test_figures_are_embedded_and_missing_ones_stated(
        written: tuple[Path, list[Path], str]) -> None:
    _, _, text = written
    for name in ("history-qirl.png", "importances-qirl.png", "slice-qirl.png",
                 "history-qlearning-egreedy.png", "slice-qlearning-egreedy.png"):
        assert f"]({name})" in text
    assert "importances-qlearning-egreedy.png" not in text
    assert "No importances figure: 1 complete trial(s); importances need at least 2." in text
    assert "the defaults' value dashed." in text  # QiRL's figure has the line


def test_a_single_searched_hyperparameter_is_stated(tmp_path: Path) -> None:
    studies = {"qlearning-egreedy": _ql_study(complete=3)}
    summary = _summary({"qirl": _qirl_study(complete=1, pruned=0, failed=0), **studies})
    stale = tmp_path / "importances-qlearning-egreedy.png"
    stale.write_bytes(b"an older figure")
    paths = write_report(tmp_path, studies, summary)
    text = (tmp_path / REPORT_NAME).read_text(encoding="utf-8")
    assert "No importances figure: a single hyperparameter (`alpha`) was searched" in text
    assert not stale.exists()  # no stale figure beside the report that says there is none
    assert {p.name for p in paths} == {"history-qlearning-egreedy.png",
                                       "slice-qlearning-egreedy.png", REPORT_NAME}
    assert "QiRL" not in text  # the summary's other learner has no study: not reported


def test_a_study_without_trials_is_stated(tmp_path: Path) -> None:
    empty = optuna.create_study(study_name="empty", direction="maximize")
    studies = {"qirl": empty}
    summary = _summary({"qirl": _qirl_study()})
    summary["learners"]["qirl"] |= {"best": None, "trials": {"complete": 0, "pruned": 0,
                                                             "failed": 0}}
    paths = write_report(tmp_path, studies, summary)
    assert [p.name for p in paths] == [REPORT_NAME]
    text = paths[0].read_text(encoding="utf-8")
    assert "No history figure: no trial has a value" in text
    assert "No importances figure: 0 complete trial(s)" in text
    assert "No slice figure: no complete trial" in text
    assert "| QiRL | `alpha` | log [0.001, 1.0] | 0.119 | - |" in text


def test_slice_axes_follow_each_scale() -> None:
    study = _qirl_study()
    fig = slice_figure("qirl", study, QIRL_SPACE, {"alpha": 0.119, "epsilon": 0.3, "k": 2},
                       study.best_trial.number)
    assert fig is not None
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.axison]
    assert [ax.get_xscale() for ax in axes] == ["log", "logit", "linear"]
    assert [t.get_text() for t in axes[2].get_xticklabels()] == ["1", "2", "4"]
    assert [ax.get_xlabel() for ax in axes] == ["alpha (log)", "epsilon (logit)",
                                                "k (categorical)"]
    low, high = axes[0].get_xlim()
    assert low < 1e-3
    assert high > 1.0


def test_bad_input_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no study"):
        write_report(tmp_path, {}, _summary({}))
    with pytest.raises(ValueError, match="no entry for learner"):
        write_report(tmp_path, {"qirl": _qirl_study()}, _summary({}) | {"learners": {}})
    with pytest.raises(ValueError, match="cannot name a file"):
        figure_names("../x")


def test_optunas_warning_of_equal_importances_is_stated_not_raised(tmp_path: Path) -> None:
    study = optuna.create_study(study_name="ties", direction="maximize",
                                sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(4):  # every trial the same value: Optuna cannot rank the hyperparameters
        trial = study.ask()
        values = {"alpha": trial.suggest_float("alpha", 1e-3, 1.0, log=True),
                  "k": trial.suggest_categorical("k", [1, 2, 4])}
        trial.set_user_attr("searched", values)
        trial.set_user_attr("speed", None)
        trial.set_user_attr("wall_s", 1.0)
        study.tell(trial, 0.5)
    summary = _summary({"qirl": study})
    summary["space"]["qirl"] = {k: QIRL_SPACE[k] for k in ("alpha", "k")}
    paths = write_report(tmp_path, {"qirl": study}, summary)  # pytest: a warning would fail
    assert "importances-qirl.png" in [p.name for p in paths]
    text = (tmp_path / REPORT_NAME).read_text(encoding="utf-8")
    assert "Optuna warned: " in text
    assert "importances will be equal" in text


def test_a_learner_tuned_without_the_pruner_is_named_with_its_own() -> None:
    from uavqirl.studies.tuning.report import other_pruners

    median = "median (after 10 finished trials, from episode 150 of 300)"
    summary = {"pruner": median, "learners": {"qirl": {"pruner": median},
                                              "ppo": {"pruner": "none"}}}
    assert other_pruners(summary) == (" (PPO: none: a deep learner's trial trains each setting in "
                                  "one compiled call)")
    del summary["learners"]["ppo"]  # type: ignore[attr-defined]
    assert other_pruners(summary) == ""
