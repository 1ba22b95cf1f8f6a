"""docs/extending.md, followed as written: every recipe's code blocks run here.

A section's ``python`` blocks run in order in one fresh namespace. A block whose info
string says ``file=NAME`` is written to a temporary folder on ``sys.path``. The reward-term
recipe is a set of ``edit=PATH before=...|after=...`` blocks: they are applied to a copy of
``swarm_env``, and a fresh interpreter checks the new term there. Whatever a recipe
registers is removed afterwards, so the other tests see the built-in tables.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "extending.md"
FENCE = re.compile(r"^```(?P<info>[^\n]*)\n(?P<code>.*?)^```\s*$", re.M | re.S)


def sections() -> dict[str, list[tuple[dict[str, str], str]]]:
    """Each ``## `` section of the page: its fenced blocks as (info options, code)."""
    out: dict[str, list[tuple[dict[str, str], str]]] = {}
    for part in re.split(r"^## ", PAGE.read_text(encoding="utf-8"), flags=re.M)[1:]:
        title, _, body = part.partition("\n")
        blocks = []
        for m in FENCE.finditer(body):
            words = shlex.split(m.group("info"))
            options = dict(w.split("=", 1) for w in words[1:] if "=" in w)
            if not words or (words[0] != "python" and "edit" not in options):
                continue  # an edit of one line is a text block: ruff would format it
            blocks.append((options, m.group("code")))
        out[title.strip()] = blocks
    return out


SECTIONS = sections()


@pytest.fixture
def on_path(tmp_path: Path) -> Iterator[Path]:
    sys.path.insert(0, str(tmp_path))
    try:
        yield tmp_path
    finally:
        sys.path.remove(str(tmp_path))


def run_section(title: str, folder: Path) -> dict[str, object]:
    """Run the section's blocks (``file=`` blocks written into ``folder``); its namespace."""
    blocks = SECTIONS[title]
    assert blocks, f"docs/extending.md has no code in {title!r}"
    namespace: dict[str, object] = {"__name__": f"extending_{title.replace(' ', '_')}"}
    for options, code in blocks:
        if "file" in options:
            (folder / options["file"]).write_text(code, encoding="utf-8")
        else:
            exec(compile(code, f"docs/extending.md ({title})", "exec"), namespace)
    return namespace


def test_every_section_but_the_map_has_a_recipe_that_is_run_here() -> None:
    assert set(SECTIONS) == {
        "The map",
        "A scenario",
        "A metric",
        "A policy",
        "A reward term",
        "A training backend",
    }


def test_the_scenario_recipe(on_path: Path) -> None:
    from swarm_env.scenarios import SCENARIOS, unregister_scenario

    try:
        run_section("A scenario", on_path)
        assert "funnel" in SCENARIOS
        with pytest.raises(ValueError, match="already registered"):
            run_section("A scenario", on_path)  # a second registration is refused
    finally:
        if "funnel" in SCENARIOS:
            unregister_scenario("funnel")
    with pytest.raises(ValueError, match="built-in"):
        unregister_scenario("fig7")


def test_the_metric_recipe_adds_a_metric_seen_in_an_evaluation_table(on_path: Path) -> None:
    """A metric registered at run time is in the evaluation's tables, with its values."""
    from swarm_env.registry import EPISODE_METRICS, unregister_metric

    try:
        ns = run_section("A metric", on_path)
        results = ns["results"]
        assert [m.key for m in results.metrics][-1] == "final_close_pairs"  # type: ignore[attr-defined]
        rows = [r for r in results.episodes if r["scenario"] == "open"]  # type: ignore[attr-defined]
        records = results.records[("rules", "open")]  # type: ignore[attr-defined]
        assert [r["final_close_pairs"] for r in rows] == [rec.close_pairs[-1] for rec in records]
    finally:
        if "final_close_pairs" in EPISODE_METRICS:
            unregister_metric("final_close_pairs")
    assert "final_close_pairs" not in EPISODE_METRICS


def test_the_policy_recipe(on_path: Path) -> None:
    from baselines.registry import POLICIES, unregister_policy
    from training.evaluation.specs import policy_from_spec

    try:
        run_section("A policy", on_path)
        assert POLICIES["half-goal"].description == "along G at half speed"
    finally:
        if "half-goal" in POLICIES:
            unregister_policy("half-goal")
    with pytest.raises(ValueError, match="unknown policy"):
        policy_from_spec("half-goal")


def apply_edit(text: str, options: dict[str, str], code: str) -> str:
    """Insert ``code`` before the line starting with ``before``, or after the line equal
    to ``after``: once, where the page says."""
    lines = text.splitlines(keepends=True)
    if "before" in options:
        at = [i for i, line in enumerate(lines) if line.startswith(options["before"])]
        insert = at[0] if len(at) == 1 else None
    else:
        at = [i for i, line in enumerate(lines) if line.rstrip("\n") == options["after"]]
        insert = at[0] + 1 if len(at) == 1 else None
    assert insert is not None, f"the page's anchor {options} is not once in {options['edit']}"
    if "before" in options:
        code = code.rstrip("\n") + "\n\n\n"  # two blank lines before the next definition
    return "".join(lines[:insert]) + code + "".join(lines[insert:])


CHECK_CROWDING = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from swarm_env import flocking_v0, rewards
    assert rewards.__file__.startswith(sys.argv[1]), rewards.__file__  # the edited copy
    assert rewards.TERMS[-1] == "crowding"
    env = flocking_v0.parallel_env(
        scenario="open", n_robots=12, max_cycles=3, reward_weights={"crowding": 1.0}
    )
    env.reset(seed=0)
    actions = {a: np.zeros(2, dtype=np.float32) for a in env.agents}
    obs, reward, _, _, infos = env.step(actions)
    layout = env.unwrapped.params.layout
    rows = []
    for a in env.agents:
        offsets = obs[a][layout.neighbors].reshape(-1, 2)
        mask = obs[a][layout.neighbor_mask] > 0.5
        d = np.hypot(offsets[:, 0], offsets[:, 1])[mask]
        terms = [infos[a][t] for t in rewards.TERMS]
        rows.append([infos[a]["crowding"], int((d < 0.8 - 1e-4).sum()),
                     int((d < 0.8 + 1e-4).sum()), reward[a], sum(terms)])
    print(json.dumps(rows))
    """
)


def test_the_reward_term_recipe_on_a_copy_of_swarm_env(tmp_path: Path) -> None:
    blocks = SECTIONS["A reward term"]
    assert len(blocks) == 3 and all("edit" in o for o, _ in blocks)
    shutil.copytree(ROOT / "swarm_env", tmp_path / "swarm_env")
    for options, code in blocks:
        path = tmp_path / options["edit"]
        path.write_text(apply_edit(path.read_text(encoding="utf-8"), options, code))
    done = subprocess.run(
        [sys.executable, "-c", CHECK_CROWDING, str(tmp_path)],
        capture_output=True,
        text=True,
        env={"PYTHONPATH": f"{tmp_path}:{ROOT}", "PATH": "/usr/bin:/bin"},
        cwd=tmp_path,  # not the repo: sys.path[0] is the working folder
        check=False,
    )
    assert done.returncode == 0, done.stderr
    rows = np.array(json.loads(done.stdout.strip().splitlines()[-1]))
    penalty, low, high, reward, total = rows.T
    assert ((-penalty >= low) & (-penalty <= high)).all()
    assert (penalty < 0).any()  # 12 robots started 0.3 d_u apart: some are crowded
    np.testing.assert_allclose(reward, total, rtol=1e-6, atol=1e-6)


def test_the_backend_recipe_trains_with_swarm_env_train(on_path: Path) -> None:
    from training.runs.backends import BACKENDS

    try:
        run_section("A training backend", on_path)
        from training.runs.backends import backend_of_checkpoint

        ckpt = on_path / "run.toy"
        ckpt.write_text("7")
        assert backend_of_checkpoint(ckpt).checkpoint_timesteps(ckpt) == 7
    finally:
        BACKENDS.pop("toy", None)
        sys.modules.pop("toy_backend", None)
    assert "toy" not in BACKENDS
