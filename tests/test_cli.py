"""The ``swarm-env`` dispatcher and the rules every command shares (swarm_env.clitools)."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import pytest

from swarm_env import cli
from swarm_env.clitools import (
    CommandError,
    Parser,
    check_writable,
    nonnegative_int,
    output_dir,
    positive_float,
    positive_int,
)


@pytest.fixture
def fake_command(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    """A command module ``swarm-env fake`` whose main runs ``module.behaviour``."""
    module = types.ModuleType("swarm_env_fake_command")

    def main(argv: list[str]) -> int:
        return module.behaviour(argv)

    module.main = main
    monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setitem(cli.COMMANDS, "fake", (module.__name__, "a test command"))
    return module


def test_a_command_error_is_one_line_and_exit_2(
    fake_command: types.ModuleType, capsys: pytest.CaptureFixture[str]
) -> None:
    def behaviour(argv: list[str]) -> int:
        raise CommandError("--out x: not writable")

    fake_command.behaviour = behaviour
    assert cli.main(["fake"]) == 2
    err = capsys.readouterr().err
    assert err == "swarm-env fake: --out x: not writable\n"


def test_ctrl_c_outside_a_commands_own_handling_is_one_line_and_exit_130(
    fake_command: types.ModuleType, capsys: pytest.CaptureFixture[str]
) -> None:
    def behaviour(argv: list[str]) -> int:
        raise KeyboardInterrupt

    fake_command.behaviour = behaviour
    assert cli.main(["fake"]) == 130
    assert capsys.readouterr().err == "swarm-env fake: interrupted\n"


def test_an_unknown_command_suggests_the_closest(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["trian"]) == 2
    assert "did you mean 'train'?" in capsys.readouterr().err


def test_parser_errors_are_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    parser = Parser(prog="swarm-env x")
    parser.add_argument("--seeds", type=nonnegative_int, nargs="+")
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["--seeds", "-1"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'-1' is not an int >= 0" in err


@pytest.mark.parametrize(
    ("kind", "text"),
    [
        (nonnegative_int, "-1"),
        (nonnegative_int, "1.5"),
        (positive_int, "0"),
        (positive_float, "0"),
        (positive_float, "-1"),
        (positive_float, "nan"),
        (positive_float, "inf"),
        (positive_float, "abc"),
    ],
)
def test_argument_types_refuse_out_of_range_text(kind: object, text: str) -> None:
    import argparse

    with pytest.raises(argparse.ArgumentTypeError):
        kind(text)


def test_argument_types_accept_their_range() -> None:
    assert nonnegative_int("0") == 0
    assert positive_int("3") == 3
    assert positive_float("0.25") == 0.25


def test_output_dir_never_overwrites_a_folder_that_holds_files(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert output_dir(out) == out  # absent: itself, and nothing is created
    assert not out.exists()
    out.mkdir()
    assert output_dir(out) == out  # empty: itself
    (out / "metrics.json").write_text("{}")
    assert output_dir(out) == tmp_path / "run_2"
    (tmp_path / "run_2").mkdir()
    (tmp_path / "run_2" / "a").write_text("")
    assert output_dir(out) == tmp_path / "run_3"
    assert output_dir(out, overwrite=True) == out


def test_output_dir_refuses_a_file_or_a_path_under_a_file(tmp_path: Path) -> None:
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(CommandError, match="not a folder"):
        output_dir(f)
    with pytest.raises(CommandError, match="is a file"):
        output_dir(f / "sub")


def test_check_writable_finds_a_read_only_place() -> None:
    # /proc refuses new files even for root, whose permission bits are no obstacle.
    with pytest.raises(CommandError, match="not writable"):
        check_writable(Path("/proc/swarm-env-test/out"))


def test_output_dir_of_dot_puts_the_next_name_beside_the_folder_meant(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    here = tmp_path / "results"
    here.mkdir()
    (here / "report.md").write_text("")
    monkeypatch.chdir(here)
    assert output_dir(Path(".")) == tmp_path / "results_2"
    assert output_dir(Path("../results")) == Path("../results_2")
