"""Options declared once: default, range and description of a setting, for every front end.

An ``OptionSpec`` is the one place a setting is described.  The config dataclasses validate with
it (``OptionSpec.check``), the nodes declare their ROS parameters from it
(``dlmioc_ros.nodes.common.declare_option``) and the command-line tools derive their flags from it
(``add_arguments``), so the name, default, range and meaning cannot drift apart.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from dlmioc_ros.errors import DlmiocError

__all__ = ["OptionError", "OptionSpec", "add_arguments", "check_all", "values_from_arguments"]


class OptionError(DlmiocError, ValueError):
    """A value outside its option's range or choices."""


@dataclass(frozen=True)
class OptionSpec:
    """One setting.

    Attributes:
        name: the ROS parameter name (``snake_case``); the CLI flag is ``--name-with-dashes``.
        default: bool, int, float, str or a list of floats (its type is the option's type).
        description: one line for humans (parameter descriptor, ``--help``, README tables).
        low, high: inclusive numeric range (``None``: unbounded on that side).
        choices: allowed strings.
        constraints: free text for what the range cannot say (e.g. "2 values, low < high").
        read_only: fixed at start (``False``: a node may change it at run time).
        length: required length of a list option (``None``: any).
        items: element type of a list option (``float`` or ``str``).
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    constraints: str = ""
    read_only: bool = True
    length: int | None = None
    items: type = float

    @property
    def kind(self) -> type:
        return list if isinstance(self.default, (list, tuple)) else type(self.default)

    def check(self, value: Any) -> Any:
        """``value`` if it is acceptable (numbers finite and in range, choices, lengths), else
        ``OptionError`` naming the option."""
        if self.kind is list:
            values = list(value)
            if self.length is not None and len(values) != self.length:
                raise OptionError(f"{self.name} must have {self.length} values, got {len(values)}")
            if self.items is float:
                for v in values:
                    self._check_number(float(v))
            return value
        if self.kind in (int, float) and not isinstance(value, bool):
            self._check_number(float(value))
        if self.choices and value not in self.choices:
            raise OptionError(f"{self.name} must be one of {list(self.choices)}, got {value!r}")
        return value

    def _check_number(self, value: float) -> None:
        if not math.isfinite(value):
            raise OptionError(f"{self.name} must be finite, got {value!r}")
        if (self.low is not None and value < self.low) or (self.high is not None and value > self.high):
            raise OptionError(f"{self.name} must be in [{self.low}, {self.high}], got {value!r}")


def add_arguments(parser: argparse.ArgumentParser, specs: Sequence[OptionSpec]) -> None:
    """One ``--flag`` per option, with its default, range and description in ``--help``."""
    for spec in specs:
        flag = "--" + spec.name.replace("_", "-")
        bounds = "" if spec.low is None and spec.high is None else f" [{spec.low}, {spec.high}]"
        text = f"{spec.description}{bounds} (default {spec.default!r})"
        if spec.kind is bool:
            parser.add_argument(
                flag, dest=spec.name, action=argparse.BooleanOptionalAction, default=spec.default, help=text
            )
        elif spec.kind is list:
            parser.add_argument(
                flag,
                dest=spec.name,
                type=spec.items,
                nargs=spec.length or "*",
                default=list(spec.default),
                help=text,
            )
        else:
            parser.add_argument(
                flag,
                dest=spec.name,
                type=spec.kind,
                default=spec.default,
                help=text,
                choices=list(spec.choices) or None,
            )


def values_from_arguments(namespace: argparse.Namespace, specs: Sequence[OptionSpec]) -> dict[str, Any]:
    """The parsed values of ``specs``' flags, by option name."""
    return {spec.name: getattr(namespace, spec.name) for spec in specs}


def check_all(specs: Sequence[OptionSpec], values: Mapping[str, Any]) -> None:
    """``OptionSpec.check`` for every spec whose name is in ``values``."""
    for spec in specs:
        if spec.name in values:
            spec.check(values[spec.name])
