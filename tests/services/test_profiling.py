"""services/cli/profiling.py: ``--profile`` on the benchmark commands (bench paths, loop, load)."""

from __future__ import annotations

import argparse
import json
import pstats

import pytest

from services.cli import CLIError, build_parser, main
from services.cli.profiling import add_profile_args, profiled


def _busy() -> int:
    return sum(i * i for i in range(2000))


def test_profiled_is_a_no_op_without_the_flag(capsys) -> None:
    p = argparse.ArgumentParser()
    add_profile_args(p)
    with profiled(p.parse_args([])):
        _busy()
    assert capsys.readouterr().err == ""


def test_profile_to_stderr_and_files(tmp_path, capsys) -> None:
    p = argparse.ArgumentParser()
    add_profile_args(p)
    out = tmp_path / "run.prof"
    with profiled(p.parse_args(["--profile", str(out), "--profile-top", "5"])):
        _busy()
    err = capsys.readouterr().err
    assert "_busy" in err and "cumulative" in err
    assert "_busy" in (tmp_path / "run.prof.txt").read_text()
    assert any("_busy" in fn for _, _, fn in pstats.Stats(str(out)).stats)  # a loadable pstats file


def test_bad_profile_arguments_are_user_errors(tmp_path) -> None:
    p = argparse.ArgumentParser()
    add_profile_args(p)
    with pytest.raises(CLIError, match="does not exist"), profiled(p.parse_args(["--profile", str(tmp_path / "no" / "x.prof")])):
        _busy()
    with pytest.raises(CLIError, match="profile-top"), profiled(p.parse_args(["--profile", "--profile-top", "0"])):
        _busy()


def test_bench_paths_profile_keeps_json_last_on_stdout(capsys) -> None:
    assert main(["bench", "paths", "--map", "cross", "--count", "12", "--workers", "1", "--json", "--profile",
                 "--profile-top", "5"]) == 0  # fmt: skip
    cap = capsys.readouterr()
    res = json.loads(cap.out.strip().splitlines()[-1])
    assert res["paths"] == 12
    assert "generate_cross_paths" in cap.err  # the generation itself is in the profile


@pytest.mark.parametrize("bench", ["paths", "loop", "load"])
def test_every_profiled_bench_has_the_flag(bench: str) -> None:
    args = build_parser().parse_args(["bench", bench, "--profile", "x.prof", "--profile-top", "7"])
    assert (args.profile, args.profile_top) == ("x.prof", 7)
