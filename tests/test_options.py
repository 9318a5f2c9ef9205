"""Options declared once (dlmioc_ros.options): checks, CLI flags, and the configs that use them."""

from __future__ import annotations

import argparse

import pytest

from dlmioc_ros.learning import LearningError
from dlmioc_ros.options import OptionError, OptionSpec, add_arguments, values_from_arguments
from dlmioc_ros.training import TRAINING_OPTIONS, TrainingConfig

SPECS = (
    OptionSpec("rate", 2.0, "a rate", 0.5, 10.0),
    OptionSpec("count", 3, "a count", 1, 5),
    OptionSpec("mode", "a", "a mode", choices=("a", "b")),
    OptionSpec("box", [0.0, 1.0], "a box", length=2),
    OptionSpec("paths", [], "some paths", items=str),
    OptionSpec("flag", False, "a flag"),
)


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("rate", 0.4, r"rate must be in \[0.5, 10.0\], got 0.4"),
        ("rate", float("nan"), "rate must be finite"),
        ("count", 6, r"count must be in \[1, 5\], got 6"),
        ("mode", "c", r"mode must be one of \['a', 'b'\], got 'c'"),
        ("box", [0.0], "box must have 2 values, got 1"),
        ("box", [0.0, float("inf")], "box must be finite"),
    ],
)
def test_a_value_outside_its_option_is_rejected_naming_it(name: str, value: object, match: str) -> None:
    spec = next(s for s in SPECS if s.name == name)
    with pytest.raises(OptionError, match=match):
        spec.check(value)


def test_values_inside_pass_unchanged() -> None:
    assert [s.check(v) for s, v in zip(SPECS, (0.5, 5, "b", [2.0, 3.0], ["x", "y"], True))] == [
        0.5,
        5,
        "b",
        [2.0, 3.0],
        ["x", "y"],
        True,
    ]


def test_cli_flags_carry_the_defaults_and_parse_every_kind() -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser, SPECS)
    defaults = values_from_arguments(parser.parse_args([]), SPECS)
    assert defaults == {"rate": 2.0, "count": 3, "mode": "a", "box": [0.0, 1.0], "paths": [], "flag": False}
    parsed = values_from_arguments(
        parser.parse_args(
            ["--rate", "4", "--count", "2", "--mode", "b", "--box", "1", "2", "--paths", "p", "q", "--flag"]
        ),
        SPECS,
    )
    assert parsed == {
        "rate": 4.0,
        "count": 2,
        "mode": "b",
        "box": [1.0, 2.0],
        "paths": ["p", "q"],
        "flag": True,
    }
    with pytest.raises(SystemExit):
        parser.parse_args(["--mode", "c"])


def test_training_config_takes_its_defaults_and_ranges_from_the_options() -> None:
    config = TrainingConfig()
    for spec in TRAINING_OPTIONS:
        want = tuple(spec.default) if isinstance(spec.default, list) else spec.default
        assert getattr(config, spec.name) == want, spec.name
    with pytest.raises(
        LearningError, match=r"TrainingConfig.test_fraction must be in \[0.0, 0.9\], got 0.95"
    ):
        TrainingConfig(test_fraction=0.95)
    with pytest.raises(LearningError, match="restarts must be one of"):
        TrainingConfig(restarts="sometimes")
    with pytest.raises(LearningError, match="low < high"):
        TrainingConfig(domain=(5.0, 1.0))
