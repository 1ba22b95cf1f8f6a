"""``swarm-env run``, the quick start's main job, end to end on a small swarm."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from swarm_env.cli import main
from swarm_env.episode import to_jsonable


def test_run_writes_its_figures_video_and_a_loadable_metrics_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    argv = ["run", "--n-robots", "12", "--max-cycles", "30", "--out", str(out)]
    assert main([*argv, "--video", "gif", "--frame-every", "10", "--no-progress"]) == 0
    for name in ("episode.gif", "fig8_neighbors_at_du.png", "swarms.png", "metrics.json"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "metrics.json").read_text())
    series = doc["series"]
    assert series["n_robots"] == 12
    assert len(series["final_positions"]) == 12  # (N, 2) array, as a list of pairs
    assert all(len(p) == 2 and all(math.isfinite(v) for v in p) for p in series["final_positions"])
    summary = doc["summary"]
    assert summary["steps"] == 30 and summary["n_robots"] == 12
    assert summary["final_n_components"] >= 1
    assert sum(summary["final_neighbor_histogram"]) == 12
    printed = capsys.readouterr().out
    assert "Lee-Chong rule policy" in printed and "metrics.json" in printed


def test_to_jsonable_turns_arrays_and_numpy_scalars_into_plain_json() -> None:
    doc = {
        "a": np.array([[1.0, np.nan], [np.inf, 2.5]]),
        "b": (np.int64(3), np.float32(0.5), np.bool_(True)),
        "c": [np.arange(2)],
    }
    plain = to_jsonable(doc)
    assert plain == {"a": [[1.0, None], [None, 2.5]], "b": [3, 0.5, True], "c": [[0, 1]]}
    json.dumps(plain, allow_nan=False)  # strict JSON: no NaN or inf left


@pytest.mark.slow
def test_reproduce_quick_writes_the_report_and_its_figures(tmp_path: Path) -> None:
    # One seed, 300 steps of every §5 experiment (about 15 s).
    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--no-progress"]) == 0
    report = (tmp_path / "reproduction.md").read_text()
    assert "Fig. 11" in report and "**yes**" in report
    figures = sorted(p.name for p in (tmp_path / "figures").iterdir())
    assert "fig8_neighbors_n80_100_120.png" in figures and "fig7_n100.gif" in figures
    for name in figures:
        assert (tmp_path / "figures" / name).stat().st_size > 0, name
