"""Helpers shared by the experiment scripts: command line, evaluators, contexts, teachers, tables.

Generic on purpose (no experiment's settings live here): each script keeps its own constants and
calls these.  Everything random takes an explicit ``np.random.Generator``.

* ``ExperimentCLI`` / ``flag``: every script's command line (``--seed``, ``--out``, ``--quick`` and
  one option per config field declared with ``flag``), its run and what it prints.
* ``make_evaluator``: a process pool over ``workers`` processes (0: serial, in this process);
  ``plan_all``: cold plans of contexts with one θ.
* ``align_frame_axis`` / ``frame_axis_tilt``: postures with a body axis along a world direction
  (reach contexts themselves come from ``learning.synthetic.random_reach_contexts``, the one
  context generator the experiments, the benchmarks and the tests share).
* ``ScriptedTeacher``: a virtual teacher with a hidden θ* (by name) that plans contexts with it and
  turns the plans into noisy full joint demos (``learning.synthetic.noisy_joint_demo``), like
  ``bags/make_sample_bags.py`` and ``benchmarks/recover.py`` do.
* ``feasible_contexts``: draw contexts until every given θ plans them successfully.
* ``normalize_theta`` and ratio helpers: compare θ across runs up to the common scale.
* ``markdown_table``, ``write_csv``, ``history_rows``, ``mean_std``, ``fmt``: the tables of every
  experiment; ``new_figure`` / ``save_figure`` its figures; ``write_files`` its output folder.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import math
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Generic, Iterable, Literal, Mapping, Sequence, TypeVar, Union

import numpy as np

from dlmioc_ros.learning import (
    Evaluator,
    GenerationRecord,
    JointTrajectoryDemo,
    PlanJob,
    PlannerSpec,
    PlanResultLike,
    ProcessPoolEvaluator,
    SerialEvaluator,
    atomic_write_bytes,
    atomic_write_text,
)
from dlmioc_ros.learning.synthetic import noisy_joint_demo
from dlmioc_ros.planning import ParameterSpace, PlanningContext
from dlmioc_ros.robot import ArmModel

if TYPE_CHECKING:  # matplotlib is imported only by the functions that draw
    from matplotlib.figure import Figure

__all__ = [
    "ExperimentCLI",
    "ScriptedTeacher",
    "align_frame_axis",
    "feasible_contexts",
    "flag",
    "fmt",
    "frame_axis_tilt",
    "history_rows",
    "make_evaluator",
    "markdown_table",
    "mean_of",
    "mean_std",
    "new_figure",
    "normalize_theta",
    "plan_all",
    "save_figure",
    "write_csv",
    "write_files",
]


Config = TypeVar("Config")  # an experiment's frozen settings dataclass
Result = TypeVar("Result")


# ----------------------------------------------------------------------------- command line
def _shown(value: Any) -> str:
    """A config value as typed on the command line."""
    if isinstance(value, (tuple, list)):
        return " ".join(_shown(v) for v in value)
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}"
    return "none" if value is None else str(value)


def _argument_kind(hint: Any) -> dict[str, Any]:
    """``add_argument`` keywords for a config field of type ``hint``."""
    if typing.get_origin(hint) in (Union, types.UnionType):  # ``int | None``: the flag gives an int
        hint = next(arg for arg in typing.get_args(hint) if arg is not type(None))
    if hint is bool:
        return {"action": argparse.BooleanOptionalAction}
    if typing.get_origin(hint) is Literal:
        return {"choices": typing.get_args(hint)}
    if typing.get_origin(hint) is tuple:  # one or more values; a repeated flag adds to them
        return {"type": typing.get_args(hint)[0], "nargs": "+", "action": "extend"}
    return {"type": hint}


def flag(default: Any, help: str, *, names: Sequence[str] = ()) -> Any:
    """A config field the command line can set (``ExperimentCLI``): its default and its ``--help``
    text, declared once; ``names``: its option strings where they are not ``--field-name``."""
    return dataclasses.field(default=default, metadata={"help": help, "names": tuple(names)})


@dataclass(frozen=True)
class ExperimentCLI(Generic[Config, Result]):
    """The command line every experiment shares, and its run.

    ``--seed``, ``--out`` and ``--quick`` (start from ``quick`` instead of ``default``), then one
    option per config field declared with :func:`flag`, in field order, that replaces the field
    when given.  An option's type follows the field's annotation (``int | None``: int;
    ``Literal``: its choices; ``tuple[T, ...]``: one or more T, repeatable, duplicates dropped;
    ``bool``: ``--x`` / ``--no-x``); its help gets the defaults appended unless it names them
    itself.  A value the config rejects (``ValueError``) is a usage error (exit 2).

    Attributes:
        doc: the script's docstring (its first line is the description).
        default, quick: the full and the ``--quick`` settings (the same dataclass).
        out: default output folder.
        run: ``run(config, seed)``, the experiment.
        write_outputs: ``write_outputs(result, folder)``: the files written, by key.
        report: the text printed at the end (the Markdown tables).
        seed_help: help of ``--seed``.
    """

    doc: str
    default: Config
    quick: Config
    out: Path
    run: Callable[[Config, int], Result]
    write_outputs: Callable[[Result, Path], Mapping[str, Path]]
    report: Callable[[Result], str]
    seed_help: str = "seed of every random draw"

    def flags(self) -> list[dataclasses.Field[Any]]:
        """The config fields declared with :func:`flag`."""
        return [f for f in dataclasses.fields(self.default) if "help" in f.metadata]

    def parser(self) -> argparse.ArgumentParser:
        parser = argparse.ArgumentParser(description=self.doc.splitlines()[0])
        parser.add_argument("--seed", type=int, default=0, help=f"{self.seed_help} (default 0)")
        parser.add_argument("--out", type=Path, default=self.out, help=f"output folder (default {self.out})")
        changed = [
            f"{f.name} {_shown(getattr(self.quick, f.name))}"
            for f in dataclasses.fields(self.default)
            if getattr(self.quick, f.name) != getattr(self.default, f.name)
        ]
        parser.add_argument("--quick", action="store_true", help=f"a small run: {', '.join(changed)}")
        hints = typing.get_type_hints(type(self.default))
        for f in self.flags():
            text = f.metadata["help"]
            default, quick = getattr(self.default, f.name), getattr(self.quick, f.name)
            if "(default" not in text:
                also = "" if quick == default else f"; --quick {_shown(quick)}"
                text = f"{text} (default {_shown(default)}{also})"
            option = f.metadata["names"] or ("--" + f.name.replace("_", "-"),)
            parser.add_argument(
                *option, dest=f.name, default=None, help=text, **_argument_kind(hints[f.name])
            )
        return parser

    def config(self, parser: argparse.ArgumentParser, args: argparse.Namespace) -> Config:
        """The settings ``args`` ask for: ``quick`` or ``default`` with the given options replaced."""
        given = {f.name: getattr(args, f.name) for f in self.flags() if getattr(args, f.name) is not None}
        given = {name: tuple(dict.fromkeys(v)) if isinstance(v, list) else v for name, v in given.items()}
        try:
            return dataclasses.replace(self.quick if args.quick else self.default, **given)
        except ValueError as err:
            parser.error(str(err))

    def main(self, argv: Sequence[str] | None = None) -> int:
        """The script's ``main``: parse ``argv``, ``run(config, seed)``, write the outputs into
        ``--out``, print the report and what was written."""
        parser = self.parser()
        args = parser.parse_args(argv)
        result = self.run(self.config(parser, args), args.seed)
        paths = self.write_outputs(result, args.out)
        print(self.report(result))
        elapsed = getattr(result, "elapsed", None)  # seconds: hundredths for a quick run, else whole
        timing = "" if elapsed is None else f"run {elapsed:.{2 if elapsed < 10 else 0}f} s; "
        print(f"{timing}wrote {', '.join(str(p) for p in paths.values())}")
        return 0


# ----------------------------------------------------------------------------- evaluators
def make_evaluator(spec: PlannerSpec, workers: int, *, in_process_up_to: int = 0) -> Evaluator:
    """A ``ProcessPoolEvaluator`` with ``workers`` processes, or a ``SerialEvaluator`` (planning in
    this process) for ``workers <= in_process_up_to`` (V-B/C and V-E read 1 as in-process too)."""
    if workers < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    if workers <= in_process_up_to:
        return SerialEvaluator(spec.build_optimizer())
    return ProcessPoolEvaluator(spec, workers=workers)


def plan_all(
    evaluator: Evaluator, space: ParameterSpace, theta: np.ndarray, contexts: Sequence[PlanningContext]
) -> list[PlanResultLike]:
    """Cold-started plans of every context with one θ, in one batch."""
    theta = np.asarray(theta, dtype=float)
    weights = space.decode(theta)
    jobs = [PlanJob(f"c{i}", 0, c, theta, weights) for i, c in enumerate(contexts)]
    return evaluator.evaluate(jobs)


# ----------------------------------------------------------------------------- contexts
def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def frame_axis_tilt(
    model: ArmModel, q: np.ndarray, *, frame: str, axis: Sequence[float], direction: Sequence[float]
) -> np.ndarray:
    """Angle in degrees between the body ``axis`` of ``frame`` and the world ``direction`` per row of q
    (T, n)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    n = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    _, rot, _ = model.frame_pose(np.atleast_2d(np.asarray(q, dtype=float)), frame)
    return np.degrees(np.arccos(np.clip(rot @ a @ n, -1.0, 1.0)))


def align_frame_axis(
    model: ArmModel,
    q: np.ndarray,
    *,
    frame: str,
    axis: Sequence[float],
    direction: Sequence[float],
    iterations: int = 40,
    regularization: float = 1e-3,
    margin: float = 0.1,
) -> tuple[np.ndarray, float]:
    """q moved (damped Gauss-Newton) so that the body ``axis`` of ``frame`` points along the world
    ``direction``, staying close to the input; returns (q, remaining ‖direction − R axis‖).

    Minimizes ‖n − R(q) a‖² + ``regularization`` ‖q − q_in‖², joints kept ``margin`` rad inside
    their limits.
    """
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    n = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    q_ref = np.asarray(q, dtype=float)
    q = q_ref.copy()
    fid = model.frame_id(frame)
    lower, upper = model.lower + margin, model.upper - margin
    for _ in range(iterations):
        _, rot, jac = model.frame_pose(q, fid, jacobian=True)
        world_axis = rot[0] @ a
        r = n - world_axis
        # d(R a)/dq = ω × (R a) = −[R a]× J_ω  (J_ω: angular rows, world axes)
        jacobian = -_skew(world_axis) @ jac[0, 3:]
        lhs = jacobian.T @ jacobian + (regularization + 1e-3) * np.eye(model.n_joints)
        rhs = jacobian.T @ r - regularization * (q - q_ref)
        q = np.clip(q + np.linalg.solve(lhs, rhs), lower, upper)
    _, rot, _ = model.frame_pose(q, fid)
    return q, float(np.linalg.norm(n - rot[0] @ a))


def feasible_contexts(
    draw: Callable[[int], list[PlanningContext]],
    count: int,
    *,
    evaluator: Evaluator,
    space: ParameterSpace,
    thetas: Sequence[np.ndarray],
    max_rounds: int = 20,
) -> tuple[list[PlanningContext], list[list[PlanResultLike]]]:
    """``count`` contexts from ``draw(k)`` that every θ in ``thetas`` plans successfully (cold),
    and those plans as ``plans[i][j]`` for θ i and context j."""
    contexts: list[PlanningContext] = []
    plans: list[list[PlanResultLike]] = [[] for _ in thetas]
    for _ in range(max_rounds):
        if len(contexts) >= count:
            break
        batch = draw(count - len(contexts))
        results = [plan_all(evaluator, space, theta, batch) for theta in thetas]
        for j, context in enumerate(batch):
            if all(r[j].success for r in results):
                contexts.append(context)
                for i, r in enumerate(results):
                    plans[i].append(r[j])
    if len(contexts) < count:
        raise ValueError(f"only {len(contexts)} of {count} contexts were planned successfully by every θ")
    return contexts, plans


# ----------------------------------------------------------------------------- teachers
@dataclass(frozen=True)
class ScriptedTeacher:
    """A virtual teacher: plans with a hidden θ* and demonstrates the plans with noise.

    Attributes:
        name: short name (table rows, file names).
        theta: θ* entries by name (search units, |θ| × factor = raw weight); exposed entries
            missing here take ``default`` (or the space's default θ when ``default`` is None).
        description: one line for reports.
        key_point_noise: RMS key-point displacement of the demo noise in metres.
        correlation: noise correlation length as a fraction of the demo (0: white).
        samples_factor: demo rows = this × the plan's rows (exercises the resampling).
        default: θ of exposed entries not named in ``theta``.
    """

    name: str
    theta: Mapping[str, float]
    description: str = ""
    key_point_noise: float = 0.015
    correlation: float = 0.0
    samples_factor: int = 3
    default: float | None = None

    def theta_vector(self, space: ParameterSpace) -> np.ndarray:
        """θ* in ``space.names`` order."""
        unknown = sorted(set(self.theta) - set(space.names))
        if unknown:
            raise ValueError(f"teacher {self.name!r} sets {unknown}, which the space does not expose")
        base = space.default_theta() if self.default is None else np.full(space.dim, float(self.default))
        return np.array([self.theta.get(name, base[i]) for i, name in enumerate(space.names)], dtype=float)

    def demonstrate(
        self,
        model: ArmModel,
        contexts: Sequence[PlanningContext],
        trajectories: Sequence[np.ndarray],
        rng: np.random.Generator,
        *,
        prefix: str = "d",
    ) -> dict[str, JointTrajectoryDemo]:
        """Noisy full joint demos of the teacher's plans, keyed ``<prefix>00``, ``<prefix>01``, ..."""
        demos = {}
        for j, (context, trajectory) in enumerate(zip(contexts, trajectories)):
            rows = self.samples_factor * np.asarray(trajectory).shape[0]
            demo = noisy_joint_demo(
                model,
                context,
                trajectory,
                rng,
                key_point_noise=self.key_point_noise,
                samples=rows,
                correlation=self.correlation,
            )
            demos[f"{prefix}{j:02d}"] = JointTrajectoryDemo(
                context=demo.context,
                positions=demo.positions,
                joint_names=demo.joint_names,
                label=f"{self.name} teacher, context {j}",
            )
        return demos


# ----------------------------------------------------------------------------- θ comparisons
def normalize_theta(
    theta: np.ndarray, names: Sequence[str], reference: Sequence[str], *, level: float = 5.0
) -> tuple[np.ndarray, float]:
    """|θ| scaled so that the mean of the ``reference`` entries is ``level``; returns (θ̃, scale)."""
    theta = np.abs(np.asarray(theta, dtype=float))
    index = [list(names).index(name) for name in reference]
    mean = float(np.mean(theta[index]))
    scale = level / mean if mean > 0 else math.nan
    return theta * scale, scale


def mean_of(theta: np.ndarray, names: Sequence[str], chosen: Sequence[str]) -> float:
    """Mean of the ``chosen`` entries of θ."""
    return float(np.mean([abs(float(theta[list(names).index(n)])) for n in chosen]))


# ----------------------------------------------------------------------------- tables
def fmt(value: Any, digits: int = 3) -> str:
    """A number with ``digits`` significant digits ('-' for None / NaN), anything else as str."""
    if value is None:
        return "-"
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(float(value)):
            return "-" if math.isnan(float(value)) else ("∞" if value > 0 else "−∞")
        return f"{float(value):.{digits}g}"
    return str(value)


def mean_std(values: Sequence[float], digits: int = 3) -> str:
    """'mean ± std' (population std) of finite values; '-' when there are none."""
    arr = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if arr.size == 0:
        return "-"
    return f"{fmt(float(arr.mean()), digits)} ± {fmt(float(arr.std()), digits)}"


def markdown_table(
    header: Sequence[str], rows: Sequence[Sequence[Any]], *, align: str | None = None, digits: int = 3
) -> str:
    """A GitHub Markdown table; ``align`` is one char per column ('l', 'r', 'c'), default: first
    column left, the rest right."""
    align = align or ("l" + "r" * (len(header) - 1))
    marks = {"l": "---", "r": "---:", "c": ":---:"}
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(marks[a] for a in align) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(fmt(v, digits) for v in row) + " |")
    return "\n".join(lines)


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Rows of dicts as CSV (columns: union of keys in first-seen order), written atomically."""
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row.get(k, "") for k in columns})
    atomic_write_text(path, buffer.getvalue())


HISTORY_COLUMNS = ("generation", "evaluations", "best_loss", "median_loss", "mean_loss", "best_so_far")


def history_rows(
    histories: Iterable[tuple[Mapping[str, Any], Sequence[GenerationRecord]]], extra: Sequence[str]
) -> list[dict[str, Any]]:
    """One row per generation of every (label, history): the label's columns, ``HISTORY_COLUMNS``,
    then the ``extra`` fields of ``GenerationRecord``."""
    columns = (*HISTORY_COLUMNS, *extra)
    return [
        {**label, **{name: getattr(record, name) for name in columns}}
        for label, history in histories
        for record in history
    ]


# ----------------------------------------------------------------------------- figures and files
def new_figure(figsize: tuple[float, float], dpi: float | None = None) -> "Figure":
    """A matplotlib figure on the Agg canvas, outside pyplot (no global state, no GUI backend)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: "Figure", path: str | Path, *, dpi: float | None = None) -> None:
    """``fig`` laid out tightly and written as a PNG (at ``dpi``, default the figure's), atomically."""
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi="figure" if dpi is None else dpi)
    atomic_write_bytes(path, buffer.getvalue())


FileContent = Union[str, Sequence[Mapping[str, Any]], Callable[[Path], None]]
"""What ``write_files`` writes: text as is, rows of dicts as CSV, or a writer called with the path."""


def write_files(out: Path, files: Mapping[str, tuple[str, FileContent]]) -> dict[str, Path]:
    """Write every ``key: (file name, content)`` into ``out`` (created if missing), in order;
    returns the paths by key."""
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for key, (name, content) in files.items():
        path = paths[key] = out / name
        if isinstance(content, str):
            atomic_write_text(path, content)
        elif callable(content):
            content(path)
        else:
            write_csv(path, content)
    return paths
