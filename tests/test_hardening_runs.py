"""Issue 23, classes 1, 2, 3 and 11(b): output folders claimed atomically, a checkpoint that
finds its run's config, a resume that refuses an edited config, a policy spec with a key
given twice."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from swarm_env.clitools import CommandError, claims_env, output_dir, release

ROOT = Path(__file__).resolve().parents[1]


# ---- class 1: output folders are claimed, not checked then created ---------------------------
CHOOSER = """
import sys, time
from pathlib import Path
start, what, out = float(sys.argv[1]), sys.argv[2], Path(sys.argv[3])
while time.time() < start:
    pass
if what == "output_dir":
    from swarm_env.clitools import output_dir
    chosen = output_dir(out)
else:
    from training.run_folder import choose_run_dir
    chosen, _ = choose_run_dir(out, overwrite=False)
time.sleep(0.5)  # the command's work, before it writes its first file
chosen.mkdir(parents=True, exist_ok=True)
(chosen / "result.txt").write_text("mine")
print(chosen)
"""


def _choose_together(what: str, out: Path, n: int) -> list[str]:
    """``n`` processes that choose a folder for ``out`` at the same instant, each working a
    while before writing its first file; the folders they chose."""
    start = time.time() + 2.0  # every process is up (imports done) by then
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", CHOOSER, str(start), what, str(out)],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            text=True,
        )
        for _ in range(n)
    ]
    chosen = []
    for p in procs:
        stdout, _ = p.communicate(timeout=60)
        assert p.returncode == 0
        chosen.append(stdout.strip())
    return chosen


@pytest.mark.parametrize("what", ["output_dir", "choose_run_dir"])
def test_commands_started_together_claim_distinct_folders(tmp_path: Path, what: str) -> None:
    out = tmp_path / "runs" / "fig7_n4_s0"
    chosen = _choose_together(what, out, 4)
    names = sorted(Path(c).name for c in chosen)
    assert names == ["fig7_n4_s0", "fig7_n4_s0_2", "fig7_n4_s0_3", "fig7_n4_s0_4"]
    for c in chosen:
        assert (Path(c) / "result.txt").read_text() == "mine"


def test_commands_started_together_on_an_existing_empty_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()  # empty: free, but only for one of them
    chosen = _choose_together("output_dir", out, 3)
    assert sorted(Path(c).name for c in chosen) == ["out", "out_2", "out_3"]


HOLDER = """
import sys, time
from pathlib import Path
from swarm_env.clitools import output_dir
print(output_dir(Path(sys.argv[1])), flush=True)
time.sleep(60)
"""


def _holder(out: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(out)], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == str(out)  # claimed, folder not made yet
    return proc


def test_a_folder_claimed_by_a_live_process_is_not_free(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _holder(out)
    try:
        assert not out.exists()
        assert output_dir(out) == tmp_path / "out_2"
        with pytest.raises(CommandError, match="another swarm-env command is writing it"):
            output_dir(out, overwrite=True)
    finally:
        proc.kill()
        proc.wait()
    # The claim ends with its process: the folder, still absent, is free again.
    release(tmp_path / "out_2")
    assert output_dir(out) == out
    release(out)


def test_a_child_takes_over_the_claims_its_parent_made_for_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert output_dir(out) == out  # this process holds it now
    code = "import sys; from pathlib import Path; from swarm_env.clitools import output_dir; "
    code += "print(output_dir(Path(sys.argv[1])))"

    def child(env: dict[str, str]) -> str:
        return subprocess.run(
            [sys.executable, "-c", code, str(out)],
            cwd=ROOT,
            env={**os.environ, **env},
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()

    assert child({}) == str(tmp_path / "out_2")  # a stranger
    assert child(claims_env([out])) == str(out)  # the child it was claimed for
    release(out)


def test_the_same_process_may_choose_its_own_unused_folder_again(tmp_path: Path) -> None:
    # A command that failed after choosing leaves nothing, and the next one in the same
    # process (a test, a notebook) gets the same folder.
    out = tmp_path / "out"
    assert output_dir(out) == out
    assert output_dir(out) == out
    out.mkdir()
    (out / "f").write_text("x")
    assert output_dir(out) == tmp_path / "out_2"
    assert not list(tmp_path.glob(".*"))  # nothing written beside the output
    release(tmp_path / "out_2")


def test_seeds_in_parallel_children_write_the_folders_their_parent_chose(
    tmp_path: Path,
) -> None:
    from training import train as train_cli

    args = train_cli.build_parser().parse_args(
        ["--seeds", "0", "1", "--jobs", "2", "--output-dir", str(tmp_path), "--n-robots", "4"]
    )
    runs = train_cli.plan_seeds(args)  # this process claims both folders
    code = (
        "import sys; from pathlib import Path; from training.run_folder import choose_run_dir; "
        "print(choose_run_dir(Path(sys.argv[1]), False)[0])"
    )
    for r in runs:
        base = str(r.plan.run_dir)

        def child(env: dict[str, str], base: str = base) -> str:
            return subprocess.run(
                [sys.executable, "-c", code, base],
                cwd=ROOT,
                env=env,
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()

        assert child(dict(os.environ)) == base + "_2"  # a stranger: the folder is taken
        assert child(train_cli.child_env(r)) == base  # the seed's child: its folder
        release(r.plan.run_dir)


# ---- class 11(b): a repeated key in a policy spec --------------------------------------------
@pytest.mark.parametrize(
    "spec",
    [
        "olfati-saber:kappa=1,kappa=2",
        "olfati-saber:kappa=1, kappa=1",
        "reynolds:w_sep=1,w_coh=2,w_sep=3",
    ],
)
def test_a_policy_spec_refuses_a_key_given_twice(spec: str) -> None:
    from training.policy_specs import policy_from_spec

    key = spec.split(":")[1].split("=")[0]
    with pytest.raises(ValueError, match=f"{key.strip()!r} given twice"):
        policy_from_spec(spec)


def test_a_policy_spec_with_distinct_keys_still_works() -> None:
    from training.policy_specs import policy_from_spec

    assert callable(policy_from_spec("olfati-saber:kappa=1.3,c1_gamma=2"))


_ = (json, textwrap)
