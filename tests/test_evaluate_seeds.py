"""``swarm-env evaluate`` over training seeds: aliases, the IQM and rliable's intervals, the
scipy bootstrap over evaluation seeds, and readable plot labels."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shared import run_evaluate as run_cli

from swarm_env.clitools import CommandError
from training import evaluation as ev
from training.evaluation import report

SMALL = {"n_robots": 6, "max_cycles": 12}
FAST_CI = 300


def _const(action: tuple[float, float]) -> ev.PolicyFactory:
    a = np.asarray(action, dtype=np.float32)

    def factory(env: Any) -> ev.Policy:
        return lambda obs: {k: a for k in obs}

    return factory


# ---- the bootstrap over evaluation seeds: scipy.stats.bootstrap ------------------------------
def _hand_written_bootstrap(x: np.ndarray, confidence: float, n_resamples: int, seed: int):
    """The bootstrap ``bootstrap_ci`` used before scipy's (kept here as the reference)."""
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), size=(n_resamples, len(x)))].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    return np.quantile(means, [alpha, 1.0 - alpha])


def test_bootstrap_ci_is_scipys_percentile_bootstrap_and_the_old_interval():
    from scipy.stats import bootstrap

    x = np.array([0.3, 1.2, 5.0, 2.2, 0.1])
    s = ev.bootstrap_ci(x, seed=0)
    # The claim on this sample: scipy gives the very interval of the old code.
    assert (s.low, s.high) == tuple(_hand_written_bootstrap(x, 0.95, 10_000, 0))
    rng = np.random.default_rng(3)
    for n in (2, 5, 17):
        x = rng.normal(size=n) * 10
        for conf, seed in ((0.95, 0), (0.5, 9)):
            s = ev.bootstrap_ci(x, confidence=conf, n_resamples=2000, seed=seed)
            ref = bootstrap(
                (x,),
                np.mean,
                n_resamples=2000,
                confidence_level=conf,
                method="percentile",
                rng=np.random.default_rng(seed),
            ).confidence_interval
            assert (s.low, s.high) == (ref.low, ref.high)
            # The same draws as the old code: equal up to rounding (its quantile vs scipy's
            # percentile of the same resample means).
            old = _hand_written_bootstrap(x, conf, 2000, seed)
            assert s.low == pytest.approx(old[0], rel=1e-12, abs=1e-12)
            assert s.high == pytest.approx(old[1], rel=1e-12, abs=1e-12)


# ---- the IQM across training seeds: rliable --------------------------------------------------
def test_iqm_is_rliables_aggregate_iqm_per_column():
    from rliable import metrics

    rng = np.random.default_rng(0)
    for n in range(1, 11):
        scores = rng.normal(size=(n, 3)) * 5
        got = ev.iqm(scores)
        for j in range(3):
            assert got[j] == pytest.approx(metrics.aggregate_iqm(scores[:, [j]]), rel=1e-12)
    assert ev.iqm([[1.0], [2.0], [9.0]])[0] == 4.0  # fewer than 4 runs: the mean
    assert ev.iqm([[0.0], [1.0], [2.0], [100.0]])[0] == 1.5  # one cut from each end


def test_iqm_ci_is_rliables_stratified_bootstrap_seeded_without_touching_the_global_rng():
    from rliable import library

    scores = np.random.default_rng(1).normal(size=(30, 2))
    # rliable draws from NumPy's legacy global generator: that is what is tested here.
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    a = ev.iqm_ci(scores, n_resamples=500, seed=4)
    assert (np.random.get_state()[1] == before).all()  # noqa: NPY002 (left as it was)
    assert a == ev.iqm_ci(scores, n_resamples=500, seed=4)
    assert a != ev.iqm_ci(scores, n_resamples=500, seed=5)
    np.random.seed(4)  # noqa: NPY002
    point, interval = library.get_interval_estimates(
        {"x": scores}, ev.iqm, method="percentile", reps=500
    )
    for j, v in enumerate(a):
        assert (v.low, v.high, v.n) == (*interval["x"][:, j], 30)
        assert v.mean == pytest.approx(point["x"][j], rel=1e-12)
        assert v.low < v.mean < v.high


def test_iqm_ci_leaves_out_runs_without_a_value_and_collapses_where_it_must():
    nan = math.nan
    scores = [[1.0, nan, 2.0, nan], [3.0, 5.0, 2.0, nan], [8.0, nan, 2.0, nan]]
    first, single, constant, empty = ev.iqm_ci(scores, n_resamples=200)
    assert first.n == 3 and first.mean == 4.0 and 1.0 <= first.low < first.high <= 8.0
    assert single == ev.MetricSummary(5.0, 5.0, 5.0, 1)
    assert constant == ev.MetricSummary(2.0, 2.0, 2.0, 3)
    assert empty.n == 0 and all(math.isnan(v) for v in empty[:3])
    with pytest.raises(ValueError, match="matrix"):
        ev.iqm_ci([1.0, 2.0])


def test_a_method_is_the_iqm_of_its_training_seeds_means():
    policies = {
        "m[a]": _const((0.2, 0.0)),
        "m[b]": _const((0.5, 0.0)),
        "m[c]": _const((1.0, 0.0)),
        "zero": ev.builtin_policy("zero"),
    }
    res = ev.evaluate_policies(
        policies,
        ["open"],
        [0, 1],
        SMALL,
        n_resamples=FAST_CI,
        progress=False,
        methods={"m": ["m[a]", "m[b]", "m[c]"]},
        labels={"m": "mine"},
    )
    assert res.columns == ["m", "zero"] and res.label("m") == "mine"
    key = "final_goal_progress"
    seeds = [res.get(p, "open", key).mean for p in ("m[a]", "m[b]", "m[c]")]
    assert seeds[0] < seeds[1] < seeds[2]
    agg = res.get("m", "open", key)
    # rliable draws one (runs x tasks) index matrix per resample, so an interval depends on
    # the other tasks bootstrapped with it: the reference is over every metric's seed means.
    members = ("m[a]", "m[b]", "m[c]")
    scores = [[res.get(p, "open", k).mean for k in tuple(ev.EPISODE_METRICS)] for p in members]
    expected = ev.iqm_ci(scores, n_resamples=FAST_CI, seed=0)[tuple(ev.EPISODE_METRICS).index(key)]
    assert agg == expected and agg.n == 3 and agg.mean == pytest.approx(np.mean(seeds))
    assert res.get("zero", "open", key).mean == 0.0  # a policy keeps its mean over episodes
    rows = res.aggregate_rows()
    assert len(rows) == len(ev.EPISODE_METRICS) and rows[0]["training_seeds"] == "m[a] m[b] m[c]"
    data = res.to_json()
    assert data["methods"] == {"m": ["m[a]", "m[b]", "m[c]"]}
    assert data["aggregate_ci"]["method"] == ev.AGGREGATE_METHOD
    text = ev.format_text(res)
    assert "m (IQM, 3 training seeds)" in text and "-- open, m per training seed" in text
    assert "3 training seeds, IQM, 95% stratified bootstrap CI (rliable" in text
    assert "mean [95% CI] over 2 evaluation seeds (0, 1)" in text


@pytest.mark.parametrize(
    ("methods", "message"),
    [
        ({"m": ["a"]}, "two or more training seeds"),
        ({"m": ["a", "nope"]}, "'nope' is not one of the policies"),
        ({"m": ["a", "b"], "n": ["b", "zero"]}, "'b' is a training seed of 'm' already"),
        ({"zero": ["a", "b"]}, "has the name of a policy"),
    ],
)
def test_bad_methods_are_refused_before_any_episode(
    no_episodes: None, methods: dict[str, list[str]], message: str
):
    policies = {n: ev.builtin_policy("zero") for n in ("a", "b", "zero")}
    with pytest.raises(ValueError, match=message):
        ev.evaluate_policies(policies, ["open"], [0], SMALL, progress=False, methods=methods)


# ---- aliases on the command line --------------------------------------------------------------
@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Three run folders, each an (untrained) PPO model of another seed: three "training
    seeds" that act differently, made in a second each."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from training.sb3.vec_env import FlockingVecEnv

    base = tmp_path_factory.mktemp("runs")
    venv = FlockingVecEnv(n_worlds=1, seed=0, scenario="open", n_robots=4, max_cycles=16)
    out = []
    for seed in range(3):
        run = base / f"attention_long_experiment_name_s{seed}"
        run.mkdir()
        model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=seed, device="cpu")
        model.save(run / "model.zip")
        (run / "config.toml").write_text(f'seed = {seed}\n[env]\nscenario = "open"\n')
        out.append(run)
    venv.close()
    return out


def test_one_name_for_several_models_reports_the_iqm_and_per_seed_rows(
    tmp_path: Path, runs: list[Path], capsys: pytest.CaptureFixture[str]
):
    out = tmp_path / "eval"
    policies = [f"attn=model:{r}" for r in runs] + ["r=rules", "zero"]
    argv = ["--policies", *policies, "--scenarios", "open", "--seeds", "0", "1"]
    argv += ["--n-robots", "6", "--max-cycles", "10", "--resamples", str(FAST_CI)]
    argv += ["--no-progress", "--out", str(out)]
    assert run_cli(argv) == 0
    printed = capsys.readouterr().out
    assert "attn (IQM, 3 training seeds)" in printed
    assert "-- open, attn per training seed" in printed and "attn[s0]" in printed

    with (out / "aggregate.csv").open() as f:
        agg = list(csv.DictReader(f))
    assert len(agg) == len(ev.EPISODE_METRICS) and {r["method"] for r in agg} == {"attn"}
    assert agg[0]["training_seeds"] == "attn[s0] attn[s1] attn[s2]"
    assert agg[0]["n_training_seeds"] == "3" and agg[0]["n_episodes_per_seed"] == "2"
    with (out / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {r["policy"] for r in rows} == {"attn[s0]", "attn[s1]", "attn[s2]", "r", "zero"}
    assert {r["method"] for r in rows if r["policy"].startswith("attn")} == {"attn"}
    md = (out / "results.md").read_text()
    assert "| metric | attn (IQM, 3 training seeds) | r | zero |" in md
    assert "### open: `attn` per training seed" in md
    assert "3 training seeds, IQM, 95% stratified bootstrap CI" in md
    assert "over 2 evaluation seeds (0, 1)" in md
    data = json.loads((out / "results.json").read_text())
    assert data["methods"]["attn"] == ["attn[s0]", "attn[s1]", "attn[s2]"]
    assert data["labels"]["r"] == "r"


def test_plot_labels_are_the_aliases_or_short_unique_run_names(
    runs: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    # Two runs of the same folder name in different places: labelled by what tells them apart.
    other = tmp_path / "elsewhere" / runs[0].name
    other.mkdir(parents=True)
    (other / "model.zip").write_bytes((runs[0] / "model.zip").read_bytes())
    plan = ev.plan_policies([f"model:{runs[0]}", str(other / "model.zip"), "fast=rules", "zero"])
    labels = [plan.labels[p.name] for p in plan.policies]
    first, second = f"{runs[0].parent.name}/{runs[0].name}", f"elsewhere/{runs[0].name}"
    assert labels == [first, second, "fast", "zero"]
    assert [p.name for p in plan.policies][2:] == ["fast", "zero"]

    res = ev.evaluate_policies(
        {p.name: ev.policy_from_spec(p.spec) for p in plan.policies},
        ["open"],
        [0],
        {"n_robots": 4, "max_cycles": 4},
        progress=False,
        labels=plan.labels,
    )
    figures: list[Any] = []
    monkeypatch.setattr(report, "save_figure", lambda fig, path, **kw: figures.append(fig) or path)
    report.plot_metrics(res, tmp_path)
    ticks = [t.get_text() for t in figures[0].axes[0].get_xticklabels()]
    assert ticks == [report.tick_label(lab) for lab in labels]
    assert all(len(line) <= 14 for t in ticks for line in t.splitlines())
    assert ticks[0].replace("\n", "") == labels[0]  # wrapped, nothing cut off


def test_tick_labels_wrap_at_separators():
    assert report.tick_label("rules") == "rules"
    assert report.tick_label("attention_long_s0") == "attention_\nlong_s0"
    assert report.tick_label("a" * 30) == "a" * 14 + "\n" + "a" * 14 + "\naa"


@pytest.mark.parametrize(
    ("policies", "message"),
    [
        (["a=rules", "a=zero"], "only model specs (training seeds of one method) can share"),
        (["rules=zero", "rules"], "the name 'rules' is given twice"),
        (["=rules"], "the name before '=' is empty"),
        (["a="], "nothing after 'a='"),
    ],
)
def test_bad_aliases_are_one_line_before_any_episode(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    no_episodes: None,
    policies: list[str],
    message: str,
):
    out = tmp_path / "eval"
    assert run_cli(["--policies", *policies, "--seeds", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_one_model_given_twice_to_a_method_is_refused(runs: list[Path]):
    with pytest.raises(CommandError, match="a training seed would weigh twice"):
        ev.plan_policies([f"a=model:{runs[0]}", f"a={runs[0] / 'model.zip'}"])


def test_a_path_holding_an_equals_sign_is_a_spec_not_an_alias():
    assert ev.split_alias("runs/lr=1e-4/model.zip") == (None, "runs/lr=1e-4/model.zip")
    assert ev.split_alias("model:./lr=1e-4.zip") == (None, "model:./lr=1e-4.zip")
    assert ev.split_alias("attn=model:runs/a=b") == ("attn", "model:runs/a=b")


def test_a_method_cell_says_how_many_training_seeds_had_a_value():
    members = ["m[a]", "m[b]", "m[c]"]
    res = ev.EvaluationResults(members, ["open"], [0, 1], {}, methods={"m": members})
    for key in tuple(ev.EPISODE_METRICS):
        partial = key == "time_to_90pct_arrival_s"
        v = ev.MetricSummary(5.0, 5.0, 5.0, 1) if partial else ev.MetricSummary(1.0, 0.0, 2.0, 3)
        res.aggregate[("m", "open", key)] = v
    header, rows = ev.table_rows(res, "open")
    assert header == ["metric", "m (IQM, 3 training seeds)"]
    by_key = dict(zip(tuple(ev.EPISODE_METRICS), rows))
    assert by_key["time_to_90pct_arrival_s"][1] == "5.00 (1 of 3 seeds)"  # no width: the mean alone
    assert by_key["time_to_90pct_arrival_s"][0] == "time to 90% arrival (s) ↓"  # no episode note
    assert by_key["final_goal_progress"][1] == "1.00 [0, 2.00]"  # swarm_env.tables: a zero is "0"
