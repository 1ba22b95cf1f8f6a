"""`swarm-env bench`: how PPO repeats are pooled, the ratios it prints, and a tiny real run.

No timing is asserted (the machine is shared): only that the figures are computed from the
measurements as documented.
"""

from __future__ import annotations

import importlib.util
import json
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm_env import cli
from training.bench import measure, timing
from training.bench import report as bench_report
from training.commands import bench


def ppo_row(kind: str, wall: float, rollout: float, timesteps: int = 20480) -> dict:
    return {
        "bench": kind,
        "n_robots": 10,
        "sb3_timesteps": timesteps,
        "wall_s": [wall],
        "rollout_s": [rollout],
        "timesteps_per_s": timesteps / wall,
        "rollout_timesteps_per_s": timesteps / rollout,
    }


def test_ppo_repeats_are_pooled_in_the_order_run() -> None:
    rows = [
        {"bench": "env_step", "n_robots": 10},
        ppo_row("ppo", 8.0, 1.5),
        ppo_row("peer_ppo", 12.0, 5.0),
        ppo_row("ppo", 7.0, 1.0),
        ppo_row("peer_ppo", 10.0, 4.0),
        ppo_row("ppo", 9.0, 2.0),
        ppo_row("peer_ppo", 9.0, 6.0),
    ]
    merged = {r["bench"]: r for r in bench.merge_ppo_repeats(rows)}
    assert set(merged) == {"env_step", "ppo", "peer_ppo"}
    ours, peer = merged["ppo"], merged["peer_ppo"]
    assert ours["wall_s"] == [8.0, 7.0, 9.0]
    assert ours["merged_from"] == 3
    assert ours["timesteps_per_s"] == pytest.approx(20480 / 8.0, abs=0.1)
    assert ours["rollout_timesteps_per_s"] == pytest.approx(20480 / 1.5, abs=0.1)
    assert peer["timesteps_per_s"] == pytest.approx(20480 / 10.0, abs=0.1)
    # Each pair: the peer's wall time over ours, pair by pair (not sorted).
    assert ours["pair_ratios"] == [1.5, round(10 / 7, 3), 1.0]

    lines = "\n".join(bench_report.ratio_lines(list(merged.values())))
    assert "**1.25×**" in lines  # ratio of the medians: (20480/8) / (20480/10)
    assert "1.50, 1.43, 1.00" in lines


def test_ppo_runs_with_other_hyper_parameters_are_not_compared() -> None:
    ours = {**ppo_row("ppo", 8.0, 1.5), "n_steps": 512, "batch_size": 1024}
    peer = {**ppo_row("peer_ppo", 12.0, 5.0), "n_steps": 2048, "batch_size": 64}
    merged = bench.merge_ppo_repeats([ours, peer])
    assert all("pair_ratios" not in r for r in merged)
    assert any("not compared" in line for line in bench_report.ratio_lines(merged))


def test_ppo_runs_of_different_lengths_are_refused() -> None:
    rows = [ppo_row("ppo", 8.0, 1.5), ppo_row("ppo", 8.0, 1.5, timesteps=4096)]
    with pytest.raises(ValueError, match="timestep count"):
        bench.merge_ppo_repeats(rows)


def test_failed_runs_are_kept_as_errors_not_pooled() -> None:
    rows = [ppo_row("ppo", 8.0, 1.5), {"bench": "ppo", "error": "boom", "spec": {}}]
    merged = bench.merge_ppo_repeats(rows)
    assert [r.get("error") for r in merged] == ["boom", None]
    assert merged[1]["merged_from"] == 1
    assert "not measured" in bench_report.markdown_report(
        merged,
        {"machine": "x", "cores": 2, "python": "3", "numpy": "2", "repeats": 1, "target_s": 1.0},
        "swarm-env bench",
    )


def test_vecenv_ratio_pairs_the_two_routes_by_world_count() -> None:
    rows = [
        {
            "bench": "vecenv",
            "route": "native",
            "n_worlds": 4,
            "n_robots": 20,
            "robot_steps_per_s": 90_000.0,
        },
        {
            "bench": "vecenv",
            "route": "supersuit",
            "n_worlds": 4,
            "n_robots": 20,
            "robot_steps_per_s": 45_000.0,
        },
        {
            "bench": "vecenv",
            "route": "native",
            "n_worlds": 1,
            "n_robots": 20,
            "robot_steps_per_s": 70_000.0,
        },
    ]
    lines = bench_report.ratio_lines(rows)
    assert any("4 × 20 robots" in line and "**2.00×**" in line for line in lines)
    assert not any("1 × 20" in line for line in lines)  # no SuperSuit row to pair with


def test_unknown_vecenv_route_is_an_error() -> None:
    with pytest.raises(ValueError, match="route"):
        measure.bench_vecenv(1, 5, target_s=0.01, repeats=1, route="gym")


def test_a_tiny_run_times_both_vecenv_routes(tmp_path) -> None:
    out = tmp_path / "b"
    code = bench.main(
        [
            "--only",
            "vecenv",
            "--worlds",
            "1",
            "--target-s",
            "0.05",
            "--repeats",
            "1",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    rows = [json.loads(line) for line in (out / "bench.jsonl").read_text().splitlines()]
    assert rows[0]["bench"] == "meta"
    vec = [r for r in rows if r.get("bench") == "vecenv"]
    assert sorted(r["route"] for r in vec) == ["native", "supersuit"]
    for r in vec:
        assert "error" not in r
        assert r["num_envs"] == 20
        # robot-steps/s is num_envs over the median step time, as documented.
        per = statistics.median(r["repeat_s"]) / r["steps_per_repeat"]
        assert r["robot_steps_per_s"] == pytest.approx(20 / per, rel=5e-3)  # repeat_s is rounded
    report = (out / "bench.md").read_text()
    assert "FlockingVecEnv" in report and "SuperSuit (tutorial route)" in report
    assert "the SuperSuit route over the same env" in report
    assert not (out / "scaling.png").exists()  # no step() rows, so no scaling plot


@pytest.mark.parametrize("route", ["native", "supersuit"])
def test_step_wait_timer_counts_the_steps_sb3_makes(route: str) -> None:
    import numpy as np

    if route == "native":
        from training.sb3.vec_env import FlockingVecEnv

        venv = FlockingVecEnv(n_worlds=1, seed=0, n_robots=4, scenario="open", max_cycles=5)
    else:
        from training.sb3.supersuit_route import make_supersuit_vec_env

        venv = make_supersuit_vec_env(1, n_robots=4, scenario="open", max_cycles=5)
    calls = []
    inner = venv.step_wait
    venv.step_wait = lambda: calls.append(1) or inner()
    total = timing.time_step_wait(venv)
    venv.reset()
    done_at = []
    for t in range(1, 8):  # across the auto-reset after step 5
        obs, _, dones, _ = venv.step(np.zeros((4, 2), np.float32))
        if dones.all():
            done_at.append(t)
    assert done_at == [5]
    assert len(calls) == 7  # every step went through the timed wrapper, once
    assert total[0] > 0.0
    assert obs.shape == (4, venv.observation_space.shape[0])


def test_split_parts_and_the_rest_add_up_to_the_step() -> None:
    row = measure.bench_split(6, "fig7", target_s=0.02, repeats=1)
    parts = ("sensing_ms", "dynamics_ms", "reward_ms", "adapter_ms")
    assert all(row[k] > 0 for k in (*parts, "metrics_ms", "step_ms"))
    assert row["other_ms"] == pytest.approx(row["step_ms"] - sum(row[k] for k in parts), abs=2e-4)


# ---- bad inputs, failed configurations, output folders ---------------------------------------
TINY = ["--only", "policy", "--n", "4", "--scenarios", "open", "--target-s", "0.01"]
TINY += ["--repeats", "1"]


def run_cli(argv: list[str]) -> int:
    """``swarm-env bench ARGV`` as the console script runs it: its exit status."""
    try:
        return cli.main(["bench", *argv])
    except SystemExit as e:  # argparse's errors
        return int(e.code or 0)


@pytest.fixture
def no_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if a configuration is measured: bad inputs must be found first."""

    def in_subprocess(spec: dict[str, Any], python: str | None = None) -> dict[str, Any]:
        raise AssertionError(f"{spec} ran before the bad input was found")

    monkeypatch.setattr(bench, "in_subprocess", in_subprocess)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--n", "0"], "--n: '0' is not an int >= 1"),
        (["--n", "10", "-5"], "--n: '-5' is not an int >= 1"),
        (["--scenarios", "nowhere"], "--scenarios: unknown scenario 'nowhere'"),
        (["--scenarios", "fig8"], "(did you mean 'fig9'?)"),
        (["--repeats", "0"], "--repeats: '0' is not an int >= 1"),
        (["--target-s", "-1"], "--target-s: '-1' is not a finite number > 0"),
        (["--target-s", "0"], "--target-s"),
        (["--target-s", "inf"], "--target-s"),
        (["--only", "vecenv", "--worlds", "0"], "--worlds"),
        (["--only", "vecenv", "--worlds"], "nothing to measure"),
        (["--only", "peers"], "nothing to measure"),
        (["--only", "ppo", "--ppo-timesteps", "0"], "nothing to measure"),
        (["--ppo-timesteps", "-1"], "--ppo-timesteps"),
        (["--ppo-batch-size", "1"], "--ppo-batch-size: '1' is not an int >= 2"),
        (["--peers", "--peers-python", "/nonexistent/python"], "no such executable"),
        (["--policies", "greedy"], "--policies"),
        (["--only", "adapters", "--adapter-shapes", "16"], "'16' is not WxN"),
        (["--only", "adapters", "--adapter-shapes", "0x20"], "'0x20' is not WxN"),
        (["--only", "adapters", "--adapters", "jax"], "--adapters"),
        (["--only", "adapters", "--adapter-shapes", "--rllib-runners"], "nothing to measure"),
    ],
)
def test_bad_arguments_exit_2_before_any_measurement(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_runs: None,
    extra: list[str],
    message: str,
) -> None:
    out = tmp_path / "b"
    assert run_cli([*TINY, "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert len(err.strip().splitlines()) == 1, err  # one line, no traceback
    assert not out.exists()  # nothing written


def _fake_runs(monkeypatch: pytest.MonkeyPatch, fail: set[int]) -> list[dict[str, Any]]:
    """Make the k-th configuration fail for k in ``fail``; the others measure instantly."""
    seen: list[dict[str, Any]] = []

    def in_subprocess(spec: dict[str, Any], python: str | None = None) -> dict[str, Any]:
        seen.append(spec)
        if len(seen) - 1 in fail:
            return {"bench": spec["kind"], "error": "MemoryError", "spec": spec}
        return {
            "bench": "policy",
            "scenario": spec["scenario"],
            "n_robots": spec["n_robots"],
            "ms_per_act": 0.5,
            "repeat_s": [0.01],
        }

    monkeypatch.setattr(bench, "in_subprocess", in_subprocess)
    return seen


def test_a_run_where_every_configuration_failed_is_not_green(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    seen = _fake_runs(monkeypatch, fail={0, 1})
    out = tmp_path / "b"
    assert run_cli([*TINY, "--n", "4", "8", "--out", str(out)]) == 1
    assert len(seen) == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]  # after the progress bar
    assert last == (
        f"swarm-env bench: 2 of 2 configurations were not measured (listed in {out / 'bench.md'})"
    )
    report = (out / "bench.md").read_text()
    assert "**Incomplete: 2 of 2 configurations not measured**" in report
    assert report.count("- not measured:") == 2 and "MemoryError" in report
    assert "### The rule policy's own cost" not in report  # no table of nothing


def test_a_run_with_some_failed_configurations_writes_a_marked_report_and_exits_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _fake_runs(monkeypatch, fail={1})
    out = tmp_path / "b"
    assert run_cli([*TINY, "--n", "4", "8", "--out", str(out)]) == 1
    assert "1 of 2 configurations were not measured" in capsys.readouterr().err
    report = (out / "bench.md").read_text()
    assert "**Incomplete: 1 of 2 configurations not measured**" in report
    assert "| open | 4 | 0.500 |" in report  # the measured row is still reported
    rows = [json.loads(line) for line in (out / "bench.jsonl").read_text().splitlines()]
    assert [("error" in r) for r in rows[1:]] == [False, True]


def test_a_complete_run_is_green_and_unmarked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _fake_runs(monkeypatch, fail=set())
    out = tmp_path / "b"
    assert run_cli([*TINY, "--out", str(out)]) == 0
    assert "Incomplete" not in (out / "bench.md").read_text()


def test_skipped_peers_count_as_not_measured() -> None:
    rows = [{"bench": "peer", "peer": "vmas_flocking", "n_robots": 10, "skipped": "no vmas"}]
    meta = {"machine": "x", "cores": 2, "python": "3", "numpy": "2", "repeats": 1, "target_s": 1}
    report = bench_report.markdown_report(rows, meta, "swarm-env bench --peers")
    assert "**Incomplete: 1 of 1 configurations not measured**" in report
    assert "no vmas" in report


def test_output_folder_is_never_overwritten_silently(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _fake_runs(monkeypatch, fail=set())
    out = tmp_path / "b"
    out.mkdir()
    (out / "bench.md").write_text("an earlier run")
    assert run_cli([*TINY, "--out", str(out)]) == 0
    assert (out / "bench.md").read_text() == "an earlier run"
    assert (tmp_path / "b_2" / "bench.md").is_file()
    assert f"wrote {tmp_path / 'b_2'}/" in capsys.readouterr().out
    assert run_cli([*TINY, "--out", str(out), "--overwrite"]) == 0
    assert (out / "bench.md").read_text() != "an earlier run"


def test_out_that_is_a_file_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_runs: None
) -> None:
    a_file = tmp_path / "taken"
    a_file.write_text("keep")
    assert run_cli([*TINY, "--out", str(a_file)]) == 2
    assert capsys.readouterr().err.startswith(f"swarm-env bench: --out {a_file}")
    assert a_file.read_text() == "keep"


def test_peers_run_in_an_interpreter_without_this_project(tmp_path: Path) -> None:
    # A bare venv: no numpy, no swarm_env, no install of this project. The peer timer must
    # still import (it finds training through PYTHONPATH) and report the peer as missing.
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = str(venv / "bin" / "python")
    spec = {"kind": "peer", "peer": "mpe2_simple_spread", "n": 2, "repeats": 1, "target_s": 0.01}
    row = measure.in_subprocess(spec, python)
    assert "error" not in row, row.get("error")
    assert row["skipped"] == "No module named 'mpe2'"


def test_overwrite_checks_the_files_it_will_write_before_any_measurement(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_runs: None
) -> None:
    out = tmp_path / "b"
    (out / "bench.md").mkdir(parents=True)  # a folder where the report goes
    assert run_cli([*TINY, "--out", str(out), "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bench.md is a folder, where a file goes" in err
    assert sorted(p.name for p in out.iterdir()) == ["bench.md"]


# ---- the adapters part -------------------------------------------------------------------------
ADAPTERS_TINY = ["--only", "adapters", "--target-s", "0.01", "--repeats", "1"]


def test_adapter_specs_put_each_shape_side_by_side_then_rllib_per_runner_count() -> None:
    args = bench.build_parser().parse_args([*ADAPTERS_TINY, "--adapter-shapes", "2x5", "1x7"])
    got = [
        (s["adapter"], s["n_worlds"], s["n_robots"], s.get("num_env_runners"))
        for s in bench.adapter_specs(args)
    ]
    assert got == [
        ("vecenv", 2, 5, None),
        ("torchrl", 2, 5, None),
        ("pettingzoo", 2, 5, None),
        ("vecenv", 1, 7, None),
        ("torchrl", 1, 7, None),
        ("pettingzoo", 1, 7, None),
        ("rllib", 1, 20, 1),
        ("rllib", 2, 20, 2),
    ]
    assert bench.adapter_specs(bench.build_parser().parse_args(TINY)) == []  # not by default


def test_a_missing_adapter_extra_is_one_line_before_any_measurement(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_runs: None,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name: None if name == "ray" else real(name)
    )
    out = tmp_path / "b"
    assert run_cli([*ADAPTERS_TINY, "--adapters", "rllib", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err == 'swarm-env bench: --adapters rllib: ray is not installed (pip install -e ".[rllib]")'
    )
    assert not out.exists()


def test_the_adapters_run_side_by_side_in_one_report(tmp_path: Path) -> None:
    """The raw VecEnv and PettingZoo's dicts measured for real; the report's table has both,
    each in robot-steps/s at its own shape."""
    out = tmp_path / "b"
    argv = [*ADAPTERS_TINY, "--adapters", "vecenv", "pettingzoo", "--adapter-shapes", "2x4"]
    assert run_cli([*argv, "--rllib-runners", "--out", str(out)]) == 0
    rows = [json.loads(line) for line in (out / "bench.jsonl").read_text().splitlines()][1:]
    assert [(r["bench"], r["adapter"], r["n_worlds"], r["n_robots"]) for r in rows] == [
        ("adapter", "vecenv", 2, 4),
        ("adapter", "pettingzoo", 1, 4),
    ]
    for r in rows:
        assert r["robot_steps_per_s"] == pytest.approx(
            r["n_worlds"] * r["n_robots"] * 1e3 / r["ms_per_step"], rel=1e-3
        )
    report = (out / "bench.md").read_text()
    assert "### Adapters (random actions, fig7" in report
    assert "| SB3 FlockingVecEnv (raw) | 2 | 4 |" in report
    assert "| PettingZoo dicts (one world) | 1 | 4 |" in report


def test_the_ratio_line_compares_the_batched_torchrl_env_with_the_raw_vecenv() -> None:
    def row(adapter: str, rate: float) -> dict[str, Any]:
        return {
            "bench": "adapter",
            "adapter": adapter,
            "n_worlds": 4,
            "n_robots": 100,
            "ms_per_step": 1.0,
            "robot_steps_per_s": rate,
        }

    meta = {"machine": "x", "cores": 2, "python": "3", "numpy": "2", "repeats": 1, "target_s": 1}
    rows = [row("vecenv", 400_000.0), row("torchrl", 300_000.0)]
    report = bench_report.markdown_report(rows, meta, "swarm-env bench --only adapters")
    assert "- Adapters, 4 × 100 robots: the batched TorchRL env **0.75×** the raw" in report


def test_the_timed_adapter_builds_the_dicts_of_every_robot() -> None:
    """The adapter part of the split times what step does: dicts over all N agents (it once
    passed live=False, which built them over none)."""
    from swarm_env import flocking_v0

    env = flocking_v0.parallel_env(n_robots=7, scenario="fig7", max_cycles=50)
    env.reset(seed=0)
    raw = env.unwrapped
    actions = np.zeros((7, 2))
    result = raw.world.step(actions)
    obs, rewards, terminations, truncations, infos = measure.adapt(
        raw, dict(zip(env.agents, actions)), result
    )
    for d in (obs, rewards, terminations, truncations, infos):
        assert list(d) == env.agents
    np.testing.assert_array_equal(np.stack(list(obs.values())), result.observations)
