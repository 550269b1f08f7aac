"""``wallfollow bench``: the benchmark's own options reach it, and the list of benchmarks is shown."""

from __future__ import annotations

import pytest

from wallfollow import cli


def test_bench_help_is_the_benchmarks_own(capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        cli.main(["bench", "wake", "--help"])
    assert exit_.value.code == 0
    assert "--gap" in capsys.readouterr().out  # an option of bench/wake.py, not of `wallfollow bench`


def test_bench_without_a_name_lists_the_benchmarks(capsys) -> None:
    assert cli.main(["bench", "--help"]) == 0
    out = capsys.readouterr().out
    assert "latency" in out and "wake" in out and "_util" not in out
    assert cli.main(["bench"]) == 2


def test_an_unknown_benchmark_is_refused_with_the_known_ones() -> None:
    with pytest.raises(SystemExit, match="unknown benchmark 'nope'; known: .*latency"):
        cli.main(["bench", "nope"])
