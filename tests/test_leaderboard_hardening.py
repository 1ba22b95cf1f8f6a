"""``swarm-env leaderboard``: its files and its plan's values (issue 23, classes 5 and 6).

- Outputs are checked before the first episode: a ``page`` that is a folder or cannot be
  made, an ``out`` that is a file, an episodes file or a plot that is a folder, a page that
  would overwrite one of the ``out`` files: one line, exit 2, nothing run or written.
- Every row of ``episodes.jsonl`` is validated on read (file and line named) before any
  plot or the page is written; non-UTF-8 bytes are named by file and line.
- Rows are appended whole (one ``os.write`` of a full line); a partial last line, left by
  a process killed mid-append, is left out and said, and removed by the next run.
- The plan's values go through ``swarm_env.checks``: a wrong type, NaN, a bool for a
  number, a negative threshold: one line naming the key.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest

from swarm_env.cli import main as cli_main
from swarm_env.registry import EPISODE_METRICS
from training import leaderboard as lb
from training.commands import leaderboard as lb_command
from training.evaluation.harness import SpecFactory
from training.evaluation.specs import policy_from_spec
from training.leaderboard import episodes as lb_episodes

ENV = {"n_robots": 6, "max_cycles": 12}


def plan_dict(tmp_path: Path, **extra: object) -> dict:
    """A tiny plan: one scenario, two controllers, two seeds, a two-level curve, a claim."""
    plan: dict = {
        "page": str(tmp_path / "docs" / "board.md"),
        "out": str(tmp_path / "docs" / "board"),
        "scenarios": ["open"],
        "seeds": [1, 2],
        "record_every": 4,
        "metrics": ["final_distance_matrix_error", "final_one_swarm"],
        "curve_metrics": ["final_distance_matrix_error"],
        "env": dict(ENV),
        "controller": [
            {"name": "zero", "specs": ["zero"]},
            {"name": "goal", "specs": ["goal"]},
        ],
        "robustness": [
            {"option": "obs_noise", "levels": [0.0, 0.1], "scenario": "open", "env": dict(ENV)}
        ],
        "claim": [{"text": "robust", "controller": "zero", "option": "obs_noise"}],
    }
    plan.update(extra)
    return plan


def _toml_value(v: object) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and v != v:
        return "nan"
    return json.dumps(v)


def write_plan(tmp_path: Path, plan: dict) -> Path:
    """``plan`` as a TOML file (top-level keys, then arrays of tables)."""
    tables = ("controller", "robustness", "claim")
    lines = [f"{k} = {_toml_value(v)}" for k, v in plan.items() if k not in tables]
    for name in tables:
        for entry in plan.get(name, []):
            lines += [f"[[{name}]]", *(f"{k} = {_toml_value(v)}" for k, v in entry.items())]
    path = tmp_path / "plan.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def fake_rows(plan: lb.Plan) -> list[str]:
    """One episodes.jsonl line per episode of the plan, every metric 0.5."""
    rows = []
    for scenario, env, seeds in plan.cells():
        for c in plan.controllers:
            for spec in c.specs:
                for seed in seeds:
                    key = lb.episode_key(spec, scenario, env, seed, plan.record_every)
                    metrics = {m.key: 0.5 for m in EPISODE_METRICS.values()}
                    rows.append(json.dumps({"key": key, "spec": spec, "metrics": metrics}))
    return list(dict.fromkeys(rows))  # the level 0 of the curve is the main table's cell


@pytest.fixture
def no_episodes(monkeypatch):
    """Any episode run fails the test."""

    def refuse(*args, **kwargs):
        raise AssertionError("an episode ran")

    monkeypatch.setattr(lb_command, "run_pending", refuse)
    monkeypatch.setattr(lb_episodes, "leaderboard_episode", refuse)


def run_cli(config: Path, *flags: str) -> int:
    return cli_main(["leaderboard", "--config", str(config), "--no-progress", *flags])


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.count("\n") == 1, err
    return err


# ---- class 5: the outputs, checked before the first episode ---------------------------------
def _page_is_a_folder(plan: dict) -> str:
    Path(plan["page"]).mkdir(parents=True)
    return "page"


def _page_parent_is_a_file(plan: dict) -> str:
    parent = Path(plan["page"]).parent
    parent.parent.mkdir(parents=True, exist_ok=True)
    parent.write_text("a file")
    plan["out"] = str(parent.parent / "elsewhere")
    return "page"


def _page_grandparent_is_a_file(plan: dict) -> str:
    page = Path(plan["page"])
    page.parent.parent.mkdir(parents=True, exist_ok=True)
    (page.parent.parent / "x").write_text("a file")
    plan["page"] = str(page.parent.parent / "x" / "deeper" / "board.md")
    return "page"


def _out_is_a_file(plan: dict) -> str:
    out = Path(plan["out"])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("a file")
    return "out"


def _out_parent_is_a_file(plan: dict) -> str:
    out = Path(plan["out"])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("a file")
    plan["out"] = str(out / "inner")
    return "out"


def _episodes_is_a_folder(plan: dict) -> str:
    (Path(plan["out"]) / lb.EPISODES_FILE).mkdir(parents=True)
    return lb.EPISODES_FILE


def _plot_is_a_folder(plan: dict) -> str:
    (Path(plan["out"]) / "robustness_obs_noise.png").mkdir(parents=True)
    return "robustness_obs_noise.png"


def _page_is_the_episodes_file(plan: dict) -> str:
    plan["page"] = str(Path(plan["out"]) / lb.EPISODES_FILE)
    return "page"


def _page_is_a_plot(plan: dict) -> str:
    plan["page"] = str(Path(plan["out"]) / "robustness_obs_noise.png")
    return "page"


def _page_is_out(plan: dict) -> str:
    plan["page"] = plan["out"]
    return "page"


def _page_is_the_plan(plan: dict) -> str:
    plan["page"] = str(Path(plan["page"]).parents[1] / "plan.toml")  # write_plan's file
    return "plan itself"


@pytest.mark.parametrize(
    "make",
    [
        _page_is_the_plan,
        _page_is_a_folder,
        _page_parent_is_a_file,
        _page_grandparent_is_a_file,
        _out_is_a_file,
        _out_parent_is_a_file,
        _episodes_is_a_folder,
        _plot_is_a_folder,
        _page_is_the_episodes_file,
        _page_is_a_plot,
        _page_is_out,
    ],
)
@pytest.mark.parametrize("mode", [(), ("--page-only",), ("--fresh",)])
def test_bad_outputs_are_one_line_before_any_episode(tmp_path, capsys, no_episodes, make, mode):
    plan = plan_dict(tmp_path)
    named = make(plan)
    config = write_plan(tmp_path, plan)
    before = sorted(p for p in tmp_path.rglob("*"))
    assert run_cli(config, *mode) == 2
    err = one_line_error(capsys)
    assert err.startswith("swarm-env leaderboard: ")
    assert named in err and str(config) in err
    assert sorted(p for p in tmp_path.rglob("*")) == before  # nothing written


# ---- class 5: every row validated on read ---------------------------------------------------
def _drop_metric(row: dict) -> dict:
    del row["metrics"]["final_one_swarm"]
    return row


def _set_metric(value: object):
    def change(row: dict) -> dict:
        row["metrics"]["final_distance_matrix_error"] = value
        return row

    return change


def _set(field: str, value: object):
    def change(row: dict) -> dict:
        row[field] = value
        return row

    return change


BAD_ROWS = [
    (_drop_metric, "'final_one_swarm'"),
    (_set_metric("0.5"), "'final_distance_matrix_error'"),
    (_set_metric("abc"), "'final_distance_matrix_error'"),
    (_set_metric(True), "'final_distance_matrix_error'"),
    (_set_metric([0.5]), "'final_distance_matrix_error'"),
    (_set_metric({"a": 1}), "'final_distance_matrix_error'"),
    (_set("metrics", [0.5]), "metrics"),
    (_set("metrics", None), "metrics"),
    (_set("key", 5), "key"),
    (_set("key", ["rules"]), "key"),
    (_set("spec", 5), "spec"),
    (_set("fingerprint", 5), "fingerprint"),
    (_set("commit", ["abc"]), "commit"),
]


@pytest.mark.parametrize(("change", "named"), BAD_ROWS)
def test_a_bad_row_is_refused_naming_file_and_line_before_any_plot(
    tmp_path, capsys, no_episodes, change, named
):
    config = write_plan(tmp_path, plan_dict(tmp_path))
    plan = lb.load_plan(config)
    rows = fake_rows(plan)
    rows[2] = json.dumps(change(json.loads(rows[2])))
    path = plan.out / lb.EPISODES_FILE
    path.parent.mkdir(parents=True)
    path.write_text("\n".join(rows) + "\n")
    plot = plan.out / "robustness_obs_noise.png"
    plot.write_bytes(b"the old plot")
    for flags in ((), ("--page-only",), ("--dry-run",)):
        assert run_cli(config, *flags) == 2
        err = one_line_error(capsys)
        assert f"{path}:3: " in err and named in err
        assert plot.read_bytes() == b"the old plot"
        assert not plan.page.exists()
    with pytest.raises(ValueError, match=f"{path}:3: .*{named}"):
        lb.read_episodes(path, required=lb.page_metrics(plan))


@pytest.mark.parametrize("text", ["NaN", "Infinity", "-Infinity"])
def test_a_non_finite_metric_is_refused(tmp_path, text):
    path = tmp_path / lb.EPISODES_FILE
    good, bad = '{"key": "a", "metrics": {"m": 1.0}}', '{"key": "b", "metrics": {"m": X}}'
    path.write_text(good + "\n" + bad.replace("X", text) + "\n")
    with pytest.raises(ValueError, match=rf"{path}:2: .*'m'"):
        lb.read_episodes(path)
    path.write_text('{"key": "a", "metrics": {"m": null}}\n')  # null is a NaN on file
    assert lb.read_episodes(path)["a"]["metrics"] == {"m": None}


def test_a_row_that_is_no_object_is_refused(tmp_path):
    path = tmp_path / lb.EPISODES_FILE
    for text in ("[1, 2]", "5", '"row"', "null"):
        path.write_text('{"key": "a", "metrics": {}}\n' + text + "\n")
        with pytest.raises(ValueError, match=rf"{path}:2: not an episode row"):
            lb.read_episodes(path)


def test_non_utf8_bytes_name_the_file_and_line(tmp_path, capsys, no_episodes):
    config = write_plan(tmp_path, plan_dict(tmp_path))
    plan = lb.load_plan(config)
    rows = fake_rows(plan)
    path = plan.out / lb.EPISODES_FILE
    path.parent.mkdir(parents=True)
    data = ("\n".join(rows) + "\n").encode()
    second = data.index(b"\n") + 1
    path.write_bytes(data[: second + 5] + b"\xff\xfe" + data[second + 5 :])
    assert run_cli(config, "--page-only") == 2
    err = one_line_error(capsys)
    assert f"{path}:2: " in err and "UTF-8" in err
    assert not plan.page.exists()


def test_a_non_utf8_plan_names_the_file(tmp_path, capsys):
    config = write_plan(tmp_path, plan_dict(tmp_path))
    config.write_bytes(config.read_bytes().replace(b'"robust"', b'"rob\xe9st"'))
    assert run_cli(config, "--dry-run") == 2
    err = one_line_error(capsys)
    assert re.search(rf"{re.escape(str(config))}:\d+: not UTF-8", err), err


def test_a_plan_that_is_a_folder_is_one_line(tmp_path, capsys):
    assert run_cli(tmp_path, "--dry-run") == 2
    assert str(tmp_path) in one_line_error(capsys)


# ---- class 5: appends are whole lines; a partial last line is repaired ----------------------
def _small_plan(tmp_path: Path) -> dict:
    return plan_dict(tmp_path, robustness=[], claim=[], seeds=[1])


def test_a_partial_last_line_is_left_out_said_and_then_removed(tmp_path, capsys):
    config = write_plan(tmp_path, _small_plan(tmp_path))
    plan = lb.load_plan(config)
    rows = fake_rows(plan)  # zero and goal on open, seed 1
    path = plan.out / lb.EPISODES_FILE
    path.parent.mkdir(parents=True)
    partial = rows[1][: len(rows[1]) // 2]  # a process killed while writing the second row
    path.write_text(rows[0] + "\n" + partial)
    assert set(lb.read_episodes(path)) == {json.loads(rows[0])["key"]}

    # --page-only and --dry-run write nothing to the file, and say what they left out.
    for flags in (("--dry-run",), ("--page-only",)):
        assert run_cli(config, *flags) == 0
        out = capsys.readouterr().out
        assert f"{path}:2: " in out and "partial" in out
        assert "1 on file, 1 to run" in out
        assert path.read_text() == rows[0] + "\n" + partial
    # A run removes it (saying so) and appends the episode whole.
    assert run_cli(config) == 0
    out = capsys.readouterr().out
    assert f"{path}:2: " in out and "removed" in out
    lines = path.read_text().splitlines()
    assert len(lines) == 2 and lines[0] == rows[0]
    assert json.loads(lines[1])["key"] == json.loads(rows[1])["key"]
    assert path.read_text().endswith("\n")
    assert run_cli(config) == 0
    assert "2 on file, 0 to run" in capsys.readouterr().out


def test_a_whole_last_row_without_its_newline_is_kept(tmp_path, capsys):
    config = write_plan(tmp_path, _small_plan(tmp_path))
    plan = lb.load_plan(config)
    rows = fake_rows(plan)
    path = plan.out / lb.EPISODES_FILE
    path.parent.mkdir(parents=True)
    path.write_text(rows[0])  # no newline at the end (an editor's save)
    assert run_cli(config) == 0
    assert "1 on file, 1 to run" in capsys.readouterr().out
    lines = path.read_text().splitlines()
    assert len(lines) == 2 and lines[0] == rows[0]  # not glued to the new row
    assert {json.loads(x)["key"] for x in lines} == {json.loads(r)["key"] for r in rows}


def test_a_partial_line_inside_the_file_is_refused(tmp_path):
    path = tmp_path / lb.EPISODES_FILE
    path.write_text('{"key": "a", "metrics": {}}\n{"key": "b", "met\n{"key": "c", "metrics": {}}\n')
    with pytest.raises(ValueError, match=rf"{path}:2: not an episode row"):
        lb.read_episodes(path)


def test_each_row_is_appended_by_one_write_of_a_whole_line(tmp_path, monkeypatch):
    config = write_plan(tmp_path, _small_plan(tmp_path))
    plan = lb.load_plan(config)
    path = plan.out / lb.EPISODES_FILE
    factories = {s: SpecFactory(s, policy_from_spec(s)) for s in ("zero", "goal")}
    pending = lb.pending_episodes(plan, {}, factories)
    writes: list[bytes] = []
    real_write = os.write

    def spy(fd: int, data: bytes) -> int:
        writes.append(bytes(data))
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", spy)
    lb.run_pending(pending, path, jobs=1, ray_address=None, progress=False)
    assert len(writes) == 2
    assert all(w.endswith(b"\n") and w.count(b"\n") == 1 for w in writes)
    assert b"".join(writes) == path.read_bytes()


# ---- class 6: the plan's values --------------------------------------------------------------
def _claim(**kw: object) -> dict:
    return {"claim": [{"controller": "zero", "option": "obs_noise", **kw}]}


def _axis(**kw: object) -> dict:
    return {"robustness": [{"option": "obs_noise", "levels": [0.0, 0.1], **kw}], "claim": []}


def _controller(**kw: object) -> dict:
    return {"controller": [{"name": "zero", "specs": ["zero"], **kw}], "claim": []}


NAN = float("nan")
BAD_VALUES = [
    (_claim(max_dm_error="abc"), "max_dm_error"),
    (_claim(max_dm_error=NAN), "max_dm_error"),
    (_claim(max_dm_error=float("inf")), "max_dm_error"),
    (_claim(max_dm_error=-0.1), "max_dm_error"),
    (_claim(max_dm_error=True), "max_dm_error"),
    (_claim(max_dm_error=[0.1]), "max_dm_error"),
    (_claim(max_one_swarm_drop=-0.5), "max_one_swarm_drop"),
    (_claim(max_one_swarm_drop=1.5), "max_one_swarm_drop"),
    (_claim(max_one_swarm_drop=False), "max_one_swarm_drop"),
    (_claim(max_one_swarm_drop=NAN), "max_one_swarm_drop"),
    (_claim(max_one_swarm_drop="a third"), "max_one_swarm_drop"),
    (_claim(text=5), "text"),
    (_claim(text="two\nlines"), "text"),
    ({"claim": [{"controller": ["zero"], "option": "obs_noise"}]}, "controller"),
    ({"claim": [{"controller": {"a": 1}, "option": "obs_noise"}]}, "controller"),
    ({"claim": [{"controller": "zero", "option": {"a": 1}}]}, "option"),
    ({"claim": [{"option": "obs_noise"}]}, "controller"),
    ({"page": 5}, "page"),
    ({"page": ""}, "page"),
    ({"page": ["a.md"]}, "page"),
    ({"out": 5}, "out"),
    ({"out": ""}, "out"),
    ({"out": True}, "out"),
    ({"scenarios": [{"a": 1}]}, "scenarios"),
    ({"scenarios": "open"}, "scenarios"),
    ({"scenarios": [5]}, "scenarios"),
    ({"metrics": [{"a": 1}]}, "metrics"),
    ({"metrics": "final_one_swarm"}, "metrics"),
    ({"metrics": ["final_one_swarm", "final_one_swarm"]}, "metrics"),
    ({"curve_metrics": [5]}, "curve_metrics"),
    ({"curve_metrics": []}, "curve_metrics"),
    ({"record_every": True}, "record_every"),
    ({"record_every": 1.5}, "record_every"),
    ({"record_every": NAN}, "record_every"),
    ({"record_every": "4"}, "record_every"),
    ({"seeds": [True]}, "seeds"),
    ({"seeds": [1.0]}, "seeds"),
    ({"seeds": "1"}, "seeds"),
    ({"seeds": [{"a": 1}]}, "seeds"),
    ({"env": 5}, "env"),
    ({"env": [1]}, "env"),
    (_controller(label=5), "label"),
    (_controller(label=""), "label"),
    (_controller(label="a | b"), "label"),
    (_controller(name=5), "name"),
    (_controller(name={"a": 1}), "name"),
    (_controller(specs="zero"), "specs"),
    (_controller(specs=[5]), "specs"),
    (_controller(specs=[""]), "specs"),
    ({"controller": {"name": "zero", "specs": ["zero"]}, "claim": []}, "controller"),
    ({"controller": "zero", "claim": []}, "controller"),
    ({"controller": [{"specs": ["zero"]}], "claim": []}, "name"),
    ({"controller": [5], "claim": []}, "controller 1"),
    (_axis(label=5), "label"),
    (_axis(scenario={"a": 1}), "scenario"),
    (_axis(scenario=5), "scenario"),
    (_axis(seeds=[-1]), "seeds"),
    (_axis(seeds=[True]), "seeds"),
    (_axis(env=5), "env"),
    (_axis(levels=[True, 0.1]), "level"),
    (_axis(levels=[NAN, 0.1]), "level"),
    (_axis(levels="0.1"), "levels"),
    ({"robustness": [{"option": 5, "levels": [0.0, 0.1]}], "claim": []}, "option"),
    ({"robustness": [{"option": "scenario", "levels": [0.0, 0.1]}], "claim": []}, "option"),
    ({"robustness": [{"option": "render_mode", "levels": [0.0, 0.1]}], "claim": []}, "option"),
    ({"robustness": [{"option": "obs_nois", "levels": [0.0, 0.1]}], "claim": []}, "obs_nois"),
    ({"robustness": [{"levels": [0.0, 0.1]}], "claim": []}, "option"),
    ({"robustness": {"option": "obs_noise", "levels": [0.0, 0.1]}, "claim": []}, "robustness"),
    ({"claim": {"controller": "zero", "option": "obs_noise"}}, "claim"),
]


@pytest.mark.parametrize(("change", "key"), BAD_VALUES)
def test_a_bad_plan_value_is_one_line_naming_the_key(tmp_path, change, key):
    with pytest.raises(ValueError) as info:
        lb.plan_from_dict(plan_dict(tmp_path, **change), "plan.toml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("plan.toml: ")
    assert key in message


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ('max_dm_error = "abc"', "max_dm_error"),
        ("max_dm_error = nan", "max_dm_error"),
        ("max_dm_error = -0.05", "max_dm_error"),
        ("max_one_swarm_drop = true", "max_one_swarm_drop"),
        ("max_one_swarm_drop = inf", "max_one_swarm_drop"),
    ],
)
def test_a_bad_claim_value_in_the_toml_is_one_line_and_exit_2(tmp_path, capsys, text, key):
    plan = plan_dict(tmp_path)
    config = write_plan(tmp_path, plan)
    config.write_text(config.read_text() + text + "\n")  # the last table is the [[claim]]
    assert run_cli(config, "--dry-run") == 2
    err = one_line_error(capsys)
    assert str(config) in err and "claim 1" in err and key in err


@pytest.mark.parametrize(
    ("text", "key"), [("page = 5", "page"), ("scenarios = [{a = 1}]", "scenarios")]
)
def test_a_bad_top_level_value_in_the_toml_is_one_line_and_exit_2(tmp_path, capsys, text, key):
    plan = plan_dict(tmp_path)
    del plan[key]
    config = write_plan(tmp_path, plan)
    config.write_text(text + "\n" + config.read_text())
    assert run_cli(config, "--dry-run") == 2
    err = one_line_error(capsys)
    assert str(config) in err and key in err


def test_good_values_keep_their_types_and_defaults(tmp_path):
    """Levels stay as written (an int level is an int in the episode key); thresholds are
    floats; the defaults hold."""
    plan = lb.plan_from_dict(
        plan_dict(
            tmp_path,
            robustness=[{"option": "n_robots", "levels": [6, 8], "env": {"max_cycles": 12}}],
            claim=[{"controller": "zero", "option": "n_robots", "max_dm_error": 1}],
        )
    )
    assert plan.axes[0].levels == (6, 8) and all(type(v) is int for v in plan.axes[0].levels)
    assert plan.axes[0].seeds == (1, 2) and plan.axes[0].scenario == "fig7"
    assert plan.axes[0].label == "n_robots"
    claim = plan.claims[0]
    assert type(claim.max_dm_error) is float and claim.max_dm_error == 1.0
    assert claim.max_one_swarm_drop == 1 / 3 and claim.text == ""
    assert plan.controllers[1].label == "goal"
    plan = lb.plan_from_dict({"controller": [{"name": "z", "specs": ["zero"]}]})
    assert plan.page == Path("docs/leaderboard.md") and plan.out == Path("docs/leaderboard")
    assert plan.scenarios == ("open", "fig7", "fig9", "corridor")
    assert plan.seeds == (101, 202, 303) and plan.record_every == 10
    assert [m.key for m in plan.metrics] == list(EPISODE_METRICS)
