"""experiments.common: the shared command line (ExperimentCLI, flag), output folder and tables."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pytest

from experiments import common


@dataclass(frozen=True)
class _Config:
    names: tuple[str, ...] = common.flag(("a", "b"), "names to use", names=("--name",))
    count: int = common.flag(3, "how many")
    scale: float | None = common.flag(None, "a scale (default: none)")
    mode: Literal["fast", "slow"] = common.flag("fast", "speed")
    check: bool = common.flag(True, "check the result")
    hidden: float = 2.0  # not on the command line

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ValueError(f"count must be >= 1, got {self.count}")


def _cli(runs: list[tuple[_Config, int]] | None = None) -> common.ExperimentCLI:
    def run(config: _Config, seed: int) -> dict[str, object]:
        if runs is not None:
            runs.append((config, seed))
        return {"count": config.count}

    def write(result: dict[str, object], out: Path) -> dict[str, Path]:
        return common.write_files(out, {"table_csv": ("t.csv", [result])})

    return common.ExperimentCLI(
        "Doc line.\n\nMore.", _Config(), _Config(count=1), Path("out"), run, write, str
    )


def _config(argv: list[str]) -> _Config:
    cli = _cli()
    parser = cli.parser()
    return cli.config(parser, parser.parse_args(argv))


def test_flags_follow_the_config_fields() -> None:
    assert _config([]) == _Config()
    assert _config(["--quick"]) == _Config(count=1)
    assert _config(["--quick", "--count", "5"]) == _Config(count=5)
    assert _config(["--scale", "0.5", "--mode", "slow", "--no-check"]) == _Config(
        scale=0.5, mode="slow", check=False
    )
    # tuples: one or more values, repeatable, duplicates dropped, under the field's own option names
    assert _config(["--name", "x", "y", "--name", "x", "z"]).names == ("x", "y", "z")
    help_text = _cli().parser().format_help()
    assert "--name NAMES" in help_text and "--names" not in help_text and "--hidden" not in help_text
    assert "how many (default 3; --quick 1)" in help_text and "a scale (default: none)" in help_text
    assert "a small run: count 1" in help_text


@pytest.mark.parametrize("argv", [["--count", "0"], ["--mode", "medium"], ["--count", "x"]])
def test_values_the_config_or_the_parser_reject_are_usage_errors(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        _config(argv)
    assert exit_info.value.code == 2


def test_main_runs_writes_and_reports(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    runs: list[tuple[_Config, int]] = []
    assert _cli(runs).main(["--seed", "4", "--count", "2", "--out", str(tmp_path / "o")]) == 0
    assert runs == [(_Config(count=2), 4)]
    with (tmp_path / "o" / "t.csv").open() as fh:
        assert list(csv.DictReader(fh)) == [{"count": "2"}]
    out = capsys.readouterr().out
    assert out.splitlines() == ["{'count': 2}", f"wrote {tmp_path / 'o' / 't.csv'}"]


def test_write_files_by_content(tmp_path: Path) -> None:
    written: list[Path] = []
    paths = common.write_files(
        tmp_path / "new",
        {
            "md": ("a.md", "| a |\n"),
            "csv": ("b.csv", [{"x": 1, "y": 2}, {"y": 3, "z": 4}]),
            "png": ("c.png", written.append),
        },
    )
    assert paths == {
        "md": tmp_path / "new" / "a.md",
        "csv": tmp_path / "new" / "b.csv",
        "png": tmp_path / "new" / "c.png",
    }
    assert paths["md"].read_text() == "| a |\n"
    assert paths["csv"].read_text() == "x,y,z\n1,2,\n,3,4\n"
    assert written == [paths["png"]]


def test_history_rows_label_every_generation() -> None:
    @dataclass
    class _Record:
        generation: int
        evaluations: int = 10
        best_loss: float = 1.0
        median_loss: float = 2.0
        mean_loss: float = 1.5
        best_so_far: float = 1.0
        sigma: float = 0.5

    rows = common.history_rows(
        [({"style": "a"}, [_Record(0), _Record(1)]), ({"style": "b"}, [_Record(0)])], ("sigma",)
    )
    assert [(r["style"], r["generation"]) for r in rows] == [("a", 0), ("a", 1), ("b", 0)]
    assert list(rows[0]) == ["style", *common.HISTORY_COLUMNS, "sigma"]
