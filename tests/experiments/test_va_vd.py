"""V-A (motion shaping) and V-D (optimizer settings) experiments: helpers, seeded smoke runs, outputs.

What the small runs assert, and why only that:

* V-A, ``--quick`` (shoulder + forearm styles, 4 + 2 contexts, T = 10, 6 generations, serial):
  the learned θ beats the tuner's random initial θ on the held-out demos for both styles, and the
  shoulder/forearm velocity-weight ratio mean(a1, a2) / mean(a4, a5, a6) of the learned θ is lower
  for the shoulder style than for the forearm style.  Checked over seeds 0-4 of this
  configuration: both held in 5 of 5 (ratios 0.22 vs 1.43, 0.31 vs 3.25, 0.63 vs 1.58,
  0.92 vs 3.04, 0.23 vs 0.28).  The stronger form "shoulder < 1 < forearm" is NOT asserted: it
  failed in seed 4 (forearm 0.28).  Nothing about the straight / level styles is asserted at this
  size (they are not in the quick run).
* V-D, ``--quick --task level sketch-I`` (a V-A and a V-B sketch task; domains [0, 1] and
  [0, 10] plus BIPOP, 2 seeds each, 5 generations): only structure — files, one table row per
  task × setting, tests per task with p-values in [0, 1], monotone learning curves within the
  budget, the sketch task's demos really being sketches.  Whether the domain matters is what the
  full run is for.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from dlmioc_ros.planning import ParameterSpace  # noqa: E402
from dlmioc_ros.robot import default_lwr_model  # noqa: E402
from experiments import common  # noqa: E402
from experiments import va_motion_shaping as va  # noqa: E402
from experiments import vbc_sketches_elbow as vbc  # noqa: E402
from experiments import vd_optimizer_settings as vd  # noqa: E402
from dlmioc_ros.learning import SketchDemo  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


# ----------------------------------------------------------------------------- helpers
def test_align_frame_axis_levels_the_palm(rng: np.random.Generator) -> None:
    model = default_lwr_model()
    q_in = np.asarray(model.default_posture) + rng.uniform(-0.15, 0.15, model.n_joints)
    tilt_in = common.frame_axis_tilt(
        model, q_in, frame=va.PALM_FRAME, axis=va.PALM_NORMAL, direction=va.LEVEL_DIRECTION
    )
    q, residual = common.align_frame_axis(
        model, q_in, frame=va.PALM_FRAME, axis=va.PALM_NORMAL, direction=va.LEVEL_DIRECTION
    )
    tilt = common.frame_axis_tilt(
        model, q, frame=va.PALM_FRAME, axis=va.PALM_NORMAL, direction=va.LEVEL_DIRECTION
    )
    assert tilt_in[0] > 30.0 and tilt[0] < 1.0 and residual < 0.02
    assert model.within_limits(q)


def test_reach_contexts_respect_their_settings(rng: np.random.Generator) -> None:
    model = default_lwr_model()
    contexts = va.draw_contexts(model, rng, 5)
    assert len(contexts) == 5
    for context in contexts:
        ee0 = model.end_effector_positions(context.q_start[None])[0]
        goal = context.goal.position
        assert goal[0] >= 0.35 and goal[2] >= 0.15 and np.linalg.norm(goal - ee0) >= 0.25
        assert context.obstacles == ()
        tilt = common.frame_axis_tilt(
            model, context.q_start, frame=va.PALM_FRAME, axis=va.PALM_NORMAL, direction=va.LEVEL_DIRECTION
        )
        assert tilt[0] < 2.0


def test_teacher_theta_and_normalization() -> None:
    model = default_lwr_model()
    space = va.make_space(model)
    teacher = common.ScriptedTeacher("shoulder", va.STYLES["shoulder"][1])
    theta = teacher.theta_vector(space)
    assert theta[space.names.index("joint_velocity/lwr_a1_joint")] == 0.5
    normalized, scale = common.normalize_theta(theta, space.names, va.JOINT_VELOCITY)
    assert np.mean(normalized[:7]) == pytest.approx(5.0) and scale == pytest.approx(5.0 / np.mean(theta[:7]))
    # Scale-free claim metrics do not change when θ is scaled.
    assert va.ratios(3.0 * theta, space.names) == pytest.approx(va.ratios(theta, space.names))
    with pytest.raises(ValueError, match="does not expose"):
        common.ScriptedTeacher("bad", {"cylinder_radial": 1.0}).theta_vector(space)
    # Entries the teacher does not name take the space's default θ.
    partial = common.ScriptedTeacher("p", {"task_velocity": 9.0}).theta_vector(
        ParameterSpace(model.joint_names)
    )
    assert partial[ParameterSpace(model.joint_names).names.index("posture")] == pytest.approx(5.0)


def test_markdown_table_and_formatting() -> None:
    table = common.markdown_table(["a", "b"], [["x", 1.23456], ["y", math.nan]], digits=3)
    lines = table.splitlines()
    assert (
        lines[0] == "| a | b |"
        and lines[1] == "|---|---:|"
        and lines[2] == "| x | 1.23 |"
        and lines[3] == "| y | - |"
    )
    assert common.mean_std([1.0, 3.0]) == "2 ± 1" and common.mean_std([]) == "-"


def test_significance_helpers() -> None:
    assert vd._kruskal([[1.0, 1.0], [1.0, 1.0]]) == (pytest.approx(math.nan, nan_ok=True), 1.0)
    _, p_same = vd._kruskal([[1.0, 2.0, 3.0, 4.0], [1.5, 2.5, 3.5, 4.5]])
    _, p_diff = vd._kruskal([[1.0, 2.0, 3.0, 4.0], [11.0, 12.0, 13.0, 14.0]])
    assert p_same > 0.5 and p_diff < 0.05
    _, p = vd._welch([1.0, 2.0, 3.0], [10.0, 11.0, 12.0])
    assert p < 0.01
    assert vd._welch([1.0, 1.0], [1.0, 1.0])[1] == 1.0


def test_convergence_is_censored_at_the_budget() -> None:
    cfg = vd.VDConfig(domains=(1.0,), seeds=2, bipop=False)
    runs = (
        vd.Run(
            "[0, 1]",
            1.0,
            "none",
            0,
            1.0,
            1.0,
            0.0,
            300,
            None,
            0,
            "",
            ((100, 3.0), (200, 1.05), (300, 1.0)),
            0.0,
        ),
        vd.Run(
            "[0, 1]",
            1.0,
            "none",
            1,
            2.0,
            2.0,
            0.0,
            300,
            None,
            0,
            "",
            ((100, 3.0), (200, 2.5), (300, 2.0)),
            0.0,
        ),
    )
    result = vd.VDResult(cfg, 0, runs, 1.0, 1.0, 300, 0.0)
    assert result.target == pytest.approx(1.1) and result.task == "level"
    assert result.to_convergence(runs[0]) == 200 and result.to_convergence(runs[1]) == 300
    (row,) = vd.summary_rows(result)
    assert row["reached"] == 1 and row["convergence_mean"] == pytest.approx(250.0)


def test_vd_config_tasks() -> None:
    assert vd.VDConfig().tasks == ("level",)
    assert set(vd.TASK_NAMES) == set(va.STYLE_NAMES) | {"sketch-I", "sketch-II"}
    for bad in ((), ("level", "level"), ("nope",)):
        with pytest.raises(ValueError, match="tasks"):
            vd.VDConfig(tasks=bad)


def test_vd_sketch_task_reuses_the_vbc_pieces() -> None:
    cfg = vd.VDConfig(tasks=("sketch-II",), train=2, test=1, horizon=8, workers=0)
    spec, space, loss, description = vd.task_planner("sketch-II", cfg)
    assert space.names == vbc.make_space(spec.build_model()).names and "cylinder_radial" in space.names
    evaluator = common.make_evaluator(spec, 0)
    try:
        task = vd.make_task("sketch-II", cfg, 0, evaluator)
    finally:
        evaluator.close()
    assert len(task.train) == 2 and len(task.test) == 1 and not set(task.train) & set(task.test)
    assert all(
        isinstance(d, SketchDemo) and d.context.obstacles for d in (*task.train.values(), *task.test.values())
    )
    np.testing.assert_array_equal(task.theta_star, vbc.teacher_theta(space, "II"))
    assert "type II" in description


# ----------------------------------------------------------------------------- V-A smoke run
@pytest.fixture(scope="module")
def va_quick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("va")
    assert va.main(["--quick", "--workers", "0", "--seed", "0", "--out", str(out)]) == 0
    return out


def test_va_quick_learns_better_than_random_on_held_out(va_quick: Path) -> None:
    rows = {r["style"]: r for r in _rows(va_quick / va.LOSSES_CSV)}
    assert set(rows) == {"shoulder", "forearm"}
    for row in rows.values():
        assert float(row["test_learned"]) < float(row["test_random"])
        assert int(row["test_failed_learned"]) == 0
        assert float(row["test_oracle"]) > 0


def test_va_quick_favoured_joints_ordering(va_quick: Path) -> None:
    rows = {(r["style"], r["policy"]): r for r in _rows(va_quick / va.WEIGHTS_CSV)}
    shoulder = float(rows[("shoulder", "learned")]["shoulder_over_forearm"])
    forearm = float(rows[("forearm", "learned")]["shoulder_over_forearm"])
    assert shoulder < forearm
    # The teachers' own ratios are what the styles are built on.
    assert (
        float(rows[("shoulder", "teacher θ*")]["shoulder_over_forearm"])
        < 1
        < float(rows[("forearm", "teacher θ*")]["shoulder_over_forearm"])
    )


def test_va_quick_outputs(va_quick: Path) -> None:
    for name in (
        va.TABLE_MD,
        va.WEIGHTS_CSV,
        va.LOSSES_CSV,
        va.CROSS_CSV,
        va.BEHAVIOUR_CSV,
        va.HISTORY_CSV,
        va.PNG_NAME,
    ):
        assert (va_quick / name).stat().st_size > 0
    assert (va_quick / va.PNG_NAME).read_bytes()[:8] == PNG_MAGIC
    assert len(_rows(va_quick / va.WEIGHTS_CSV)) == 4  # 2 styles × (θ*, learned)
    assert len(_rows(va_quick / va.BEHAVIOUR_CSV)) == 6  # 2 styles × (oracle, learned, random)
    assert len(_rows(va_quick / va.HISTORY_CSV)) == 2 * va.QUICK.generations
    cross = {r["policy"]: r for r in _rows(va_quick / va.CROSS_CSV)}
    assert set(cross) == {"shoulder", "forearm"} and set(cross["shoulder"]) == {
        "policy",
        "shoulder",
        "forearm",
    }
    table = (va_quick / va.TABLE_MD).read_text()
    assert "| shoulder | learned |" in table and "| forearm | teacher θ* |" in table
    assert "favoured joints get lower velocity weights" in table


# ----------------------------------------------------------------------------- V-D smoke run
VD_QUICK_TASKS = ("level", "sketch-I")
VD_QUICK_SETTINGS = ["[0, 1]", "[0, 10]", "[0, 10] BIPOP"]


@pytest.fixture(scope="module")
def vd_quick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("vd")
    assert (
        vd.main(["--quick", "--workers", "0", "--seed", "0", "--task", *VD_QUICK_TASKS, "--out", str(out)])
        == 0
    )
    return out


def test_vd_quick_outputs_and_rows(vd_quick: Path) -> None:
    for name in (vd.TABLE_MD, vd.TABLE_CSV, vd.RUNS_CSV, vd.TESTS_CSV, vd.CURVES_CSV, vd.PNG_NAME):
        assert (vd_quick / name).stat().st_size > 0
    assert (vd_quick / vd.PNG_NAME).read_bytes()[:8] == PNG_MAGIC
    summary = _rows(vd_quick / vd.TABLE_CSV)
    # one row group per task, one row per setting within it
    assert [(r["task"], r["setting"]) for r in summary] == [
        (t, s) for t in VD_QUICK_TASKS for s in VD_QUICK_SETTINGS
    ]
    assert all(int(r["runs"]) == vd.QUICK.seeds for r in summary)
    for task in VD_QUICK_TASKS:
        oracle = {float(r["oracle_train"]) for r in summary if r["task"] == task}
        assert len(oracle) == 1 and min(oracle) > 0  # one teacher per task
    runs = _rows(vd_quick / vd.RUNS_CSV)
    assert len(runs) == len(VD_QUICK_TASKS) * 3 * vd.QUICK.seeds
    assert [r["task"] for r in runs] == [t for t in VD_QUICK_TASKS for _ in range(3 * vd.QUICK.seeds)]
    for run in runs:
        assert math.isfinite(float(run["final_loss"])) and float(run["final_loss"]) > 0
        assert int(run["plans_to_convergence"]) <= int(run["plans"])
    # the sketch task's loss is a sketch distance in metres (1 cm noise: a few cm at this size), not m²
    # key points
    sketch_final = [float(r["final_loss"]) for r in runs if r["task"] == "sketch-I"]
    assert all(0.005 < v < 0.2 for v in sketch_final)
    tests = _rows(vd_quick / vd.TESTS_CSV)
    assert {t["test"] for t in tests} == {"Kruskal–Wallis", "Welch t"}
    assert {t["task"] for t in tests} == set(VD_QUICK_TASKS)
    assert len([t for t in tests if t["task"] == "level"]) == len(
        [t for t in tests if t["task"] == "sketch-I"]
    )
    assert all(0.0 <= float(t["p"]) <= 1.0 for t in tests)
    table = (vd_quick / vd.TABLE_MD).read_text()
    for task in VD_QUICK_TASKS:
        assert (
            f"| {task} | [0, 10] BIPOP |" in table
            and f"| {task} | final training loss | Kruskal–Wallis |" in table
        )
    assert "- sketch-I: V-B type I sketches" in table


def test_vd_quick_curves_are_monotone_within_budget(vd_quick: Path) -> None:
    budget = vd.QUICK.generations * (4 + int(3 * math.log(len(va.EXPOSED))) + 1) * vd.QUICK.train
    curves: dict[tuple[str, str, str], list[tuple[int, float]]] = {}
    for r in _rows(vd_quick / vd.CURVES_CSV):
        curves.setdefault((r["task"], r["setting"], r["seed"]), []).append(
            (int(r["plans"]), float(r["best_so_far"]))
        )
    assert len(curves) == len(VD_QUICK_TASKS) * 3 * vd.QUICK.seeds
    for points in curves.values():
        losses = [v for _, v in points]
        assert all(b <= a for a, b in zip(losses, losses[1:]))
        # a run ends at the first generation that reaches the budget (or at CMA's stop)
        assert all(p < budget for p, _ in points[:-1])
