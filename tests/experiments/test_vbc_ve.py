"""V-B/V-C (sketches + elbow) and V-E (reach and grasp) experiments: helpers, small seeded runs, outputs.

The small runs check only what a run of this size shows reliably (thresholds chosen from seeds
0-4 of the same configurations, see the comments); the full runs' claims are in docs/EXPERIMENTS.md.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from experiments import common  # noqa: E402
from experiments import sketch_helpers as helpers  # noqa: E402
from experiments import vbc_sketches_elbow as vbc  # noqa: E402
from experiments import ve_reach_grasp as ve  # noqa: E402

from dlmioc_ros.planning import PlannerOptions, PlanningContext  # noqa: E402
from dlmioc_ros.planning.objective import Problem  # noqa: E402
from dlmioc_ros.robot import default_lwr_model  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def arm():
    return default_lwr_model()


# ---------------------------------------------------------------------- helpers
def test_scaled_space_overrides_only_the_named_factor(arm) -> None:
    space = ve.make_space(arm.joint_names)
    theta = np.full(space.dim, 5.0)
    weights = space.decode(theta)
    assert weights.grasp_surface_scale == pytest.approx(5.0 * 0.01)
    assert weights.grasp_center == pytest.approx(5.0 * 2.0)  # registry factor
    assert weights.grasp_axis == pytest.approx(3000.0)  # fixed raw default
    np.testing.assert_allclose(weights.grasp_surface, [0.0, 0.0, 0.0])  # θ = 5 is α = 0 (signed)
    np.testing.assert_allclose(
        space.encode({"grasp_surface_scale": 0.05})[space.names.index("grasp_surface_scale")], 5.0
    )
    np.testing.assert_allclose(space.decode(ve.teacher_theta(space)).grasp_surface, [2.0, 0.0, 0.0])
    np.testing.assert_allclose(space.decode(ve.teacher_theta(space, "bulge")).grasp_surface, [-1.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        helpers.ScaledParameterSpace(arm.joint_names, ("grasp_center",), factors={"posture": 1.0})


def test_signed_alpha_decodes_negative_below_5_and_positive_above(arm) -> None:
    space = ve.make_space(arm.joint_names)
    surface = [space.names.index(n) for n in ve.SURFACE]
    others = [i for i in range(space.dim) if i not in surface]
    for k, i in enumerate(surface):
        alphas = []
        for value in (0.0, 2.0, 4.9, 5.0, 5.1, 8.0, 10.0):
            theta = np.full(space.dim, 5.0)
            theta[i] = value
            alphas.append(space.decode(theta).grasp_surface[k])
        np.testing.assert_allclose(
            alphas, [ve.ALPHA_FACTOR * (v - 5.0) for v in (0.0, 2.0, 4.9, 5.0, 5.1, 8.0, 10.0)]
        )
        assert alphas[0] < alphas[1] < alphas[2] < 0.0 == alphas[3] < alphas[4] < alphas[5] < alphas[6]
    # A function of |θ| like every entry (the tuner plans |mean|): θ and −θ decode alike.
    theta = np.array([3.0, 7.0, 4.0, 1.5, 6.0, 9.0])
    np.testing.assert_allclose(space.decode(-theta).grasp_surface, space.decode(theta).grasp_surface)
    np.testing.assert_allclose(space.decode(theta).grasp_surface, [-1.75, 0.5, 2.0])
    # The other entries stay |θ| × factor, and encode inverts decode.
    raw = space.exposed_raw(theta)
    np.testing.assert_allclose(raw[others], np.abs(theta[others]) * space.factors[others])
    np.testing.assert_allclose(space.encode(dict(zip(space.names, raw))), theta)
    assert [r["encoding"] for r in space.describe()] == ["|θ| × factor"] * 3 + ["factor × (|θ| − 5)"] * 3
    with pytest.raises(ValueError):  # α below −5 × factor has no θ
        space.encode({"grasp_surface/width": -3.0})
    with pytest.raises(ValueError):  # a weight that must stay >= 0 cannot be signed
        helpers.ScaledParameterSpace(arm.joint_names, ("grasp_center",), signed=("grasp_center",))
    # Without ``signed`` the space decodes as the package does (V-B/C).
    plain = helpers.ScaledParameterSpace(arm.joint_names, ve.EXPOSED)
    np.testing.assert_allclose(plain.decode(theta).grasp_surface, np.abs(theta[surface]) * 0.2)


def _grasp_context(arm, rng):
    base = np.array([0.8, 0.05, 0.0])
    obj = ve.grasp_object("bottle", base)
    return PlanningContext(q_start=np.asarray(arm.default_posture), goal=None, grasp_object=obj)


def test_upward_potential_adds_a_linear_term_with_the_right_gradient(arm, rng) -> None:
    options = PlannerOptions(horizon=6)
    context = _grasp_context(arm, rng)
    weights = ve.make_space(arm.joint_names).decode(np.full(6, 5.0))
    Q = np.asarray(arm.default_posture) + 0.2 * rng.standard_normal((options.horizon + 1, arm.n_joints))
    plain = Problem(arm, options, context, weights)
    upward = helpers._UpwardProblem(arm, options, context, weights)
    upward.upward = 1.7
    palm = arm.end_effector_positions(Q[-1:])[0]
    z = float(palm[2] - context.grasp_object.base[2])
    e0 = plain.evaluate(Q, derivatives=True)
    e1 = upward.evaluate(Q, derivatives=True)
    assert e1.terms["grasp"] - e0.terms["grasp"] == pytest.approx(1.7 * (ve.HEIGHT - z))
    # Gradient of the added term against central differences in q_T.
    h = 1e-6
    fd = np.zeros(arm.n_joints)
    for j in range(arm.n_joints):
        Qp, Qm = Q.copy(), Q.copy()
        Qp[-1, j] += h
        Qm[-1, j] -= h

        def diff(P):
            return upward.evaluate(P, derivatives=False).cost - plain.evaluate(P, derivatives=False).cost

        fd[j] = (diff(Qp) - diff(Qm)) / (2 * h)
    np.testing.assert_allclose(
        e1.system.grad[-1] - e0.system.grad[-1], fd, atol=1e-6 * max(1.0, np.abs(fd).max())
    )
    assert np.abs(fd).max() > 0.1


def test_upward_spec_builds_the_modified_planner() -> None:
    spec = helpers.UpwardPlannerSpec.from_spec(vbc.PlannerSpec.bundled_lwr(PlannerOptions(horizon=5)), 0.5)
    optimizer = spec.build_optimizer()
    assert isinstance(optimizer, helpers.UpwardPotentialOptimizer) and optimizer.upward == 0.5


def _radius(name: str, z: float) -> float:
    radii, _ = ve.OBJECTS[name]
    return float(np.interp(z, ve._Z, radii))


def test_teacher_heights_sit_at_the_narrow_sections_near_the_centre_of_mass(arm) -> None:
    options = PlannerOptions(collision_key_points=ve.ARM_KEY_POINTS)
    space = ve.make_space(arm.joint_names)
    heights = {name: ve.teacher_height(arm, options, space, name) for name in ve.OBJECTS}
    assert 0.33 < heights["bottle"] < 0.36  # below the neck step at 0.36
    assert 0.33 < heights["vase"] < 0.37  # between the bulge (0.22) and the neck (0.40)
    assert 0.26 < heights["waisted cylinder"] < 0.29  # the waist at 0.27
    assert 0.31 < heights["gourd"] < 0.36  # above the bulb (0.24), past the centre of mass (0.30)
    for name, z in heights.items():
        assert abs(z - ve.OBJECTS[name][1]) > 0.03  # not simply the centre of mass
        assert (
            _radius(name, z) < _radius(name, ve.OBJECTS[name][1]) - 0.002
        )  # narrower than at the centre of mass


def test_bulge_teacher_heights_sit_at_the_wide_sections_near_the_centre_of_mass(arm) -> None:
    options = PlannerOptions(collision_key_points=ve.ARM_KEY_POINTS)
    space = ve.make_space(arm.joint_names)
    assert ve.TEACHERS["bulge"].raw["grasp_surface"][0] < 0  # the width α is negative
    heights = {name: ve.teacher_height(arm, options, space, name, "bulge") for name in ve.OBJECTS}
    assert 0.22 < heights["bottle"] < 0.30  # on the body (radius 4.5 cm up to ~0.33), far below the neck
    assert _radius("bottle", heights["bottle"]) > 0.0445
    assert 0.22 <= heights["vase"] < 0.26  # between the bulge crest (0.22) and the centre of mass (0.26)
    assert (
        0.32 < heights["waisted cylinder"] < 0.36
    )  # moved up from the centre of mass (0.31), away from the waist
    assert 0.24 < heights["gourd"] < 0.28  # on the bulb (crest 0.24), 3 cm from the centre of mass (0.30)
    for name, z in heights.items():
        com = ve.OBJECTS[name][1]
        if name == "bottle":  # its body is flat around the centre of mass: as wide as there
            assert _radius(name, z) > _radius(name, com) - 1e-4
        else:  # wider than at the centre of mass (the vase only slightly: its bulge crest is 4 cm away)
            assert _radius(name, z) > _radius(name, com) + 0.0002
    assert (
        heights["waisted cylinder"] - 0.31 > 0.015 and 0.30 - heights["gourd"] > 0.02
    )  # not simply the centre of mass
    assert (
        _radius("waisted cylinder", heights["waisted cylinder"]) > _radius("waisted cylinder", 0.31) + 0.003
    )
    assert _radius("gourd", heights["gourd"]) > _radius("gourd", 0.30) + 0.005


def test_fig6_bars_and_markdown(tmp_path) -> None:
    from dlmioc_ros.learning import CrossValidationRow, CrossValidationTable

    rows = tuple(
        CrossValidationRow(p, s, 0.03, {"sketch": 0.01, "elbow_height": 0.02}, 0, 4)
        for s in vbc.SETS
        for p in vbc.POLICIES
    )
    path = tmp_path / "bars.png"
    helpers.fig6_bars(
        path, CrossValidationTable(rows), sets=vbc.SETS, policies=vbc.POLICIES, trained_on_elbow=("B",)
    )
    assert path.read_bytes()[:8] == PNG_MAGIC
    table = common.markdown_table(["a", "b"], [["x", "1"]])  # the one table writer of the experiments
    assert table.splitlines() == ["| a | b |", "|---|---:|", "| x | 1 |"]


# ---------------------------------------------------------------------- small seeded runs
# Seeds 0-4 of SMALL_VBC, sketch distance on the type I held-out sketches, policy A vs random (mm):
# 24/39, 32/33, 29/46, 17/38, 23/35 with waypoint-only clearance; 39/39, 24/26, 29/45, 20/36, 21/33
# since obstacle constraints also hold between waypoints (seed 0 became a tie; 8 generations do not
# change it).  The test runs seed 3.  Policy C vs random on type II was mixed at this size (2 of 5).
SMALL_VBC = vbc.VBCConfig(demos_per_type=7, test_per_type=3, horizon=10, generations=4, workers=1)


def test_vbc_small_run(tmp_path) -> None:
    result = vbc.run(SMALL_VBC, seed=3, log=lambda *_: None)
    paths = vbc.write_outputs(result, tmp_path)
    for key in ("fig6_png", "sketches_png"):
        assert paths[key].read_bytes()[:8] == PNG_MAGIC
    with paths["table_csv"].open() as fh:
        rows = list(csv.DictReader(fh))
    assert {(r["policy"], r["set"]) for r in rows} == {
        (p, s) for p in (*vbc.POLICIES, *vbc.REFERENCES) for s in vbc.SETS
    }
    assert {"sketch", "elbow_height"} <= set(rows[0])
    with paths["per_demo_csv"].open() as fh:
        per_demo = list(csv.DictReader(fh))
    assert len(per_demo) == 7 * 2 * len(vbc.POLICIES + vbc.REFERENCES)  # every policy on every demo
    text = paths["table_md"].read_text()
    for p in (*vbc.POLICIES, *vbc.REFERENCES):
        assert f"\n| {p} |" in text
    # Each sketch set has the requested size; the two styles differ by more than the noise.
    assert [len(result.demo_sets[s]) for s in vbc.SETS] == [4, 3, 4, 3]
    assert result.teacher_distance > 0.02
    # The type I imitation policy beats the random one on type I's held-out sketches.
    assert result.sketch("A", "I-test") < result.sketch("random", "I-test")
    # The teachers' own θ* sit at the sketch noise floor (1 cm noise -> well under 2 cm) on their sets.
    assert (
        result.median_sketch("teacher I", "I-test") < 0.02
        and result.median_sketch("teacher II", "II-test") < 0.02
    )
    assert all(np.isfinite(t).all() for t in result.thetas.values())


# Seeds 0-4 of SMALL_VE (both concepts, signed α, four objects), mean grasp-point error on the training
# placements (mm), learned vs random: narrow 6/34, 30/67, 29/47, 18/59, 29/31; bulge 13/67, 18/119,
# 16/100, 16/111, 30/78.  With the upward potential the learned θ got worse in every seed and concept
# (narrow 78, 85, 87, 95, 106; bulge 43, 44, 42, 42, 71).  Held-out errors and the recalibration were
# mixed at this size.
SMALL_VE = ve.VEConfig(train_per_object=1, test_per_object=1, generations=12, workers=1)


def test_ve_small_run(tmp_path) -> None:
    run = ve.run(SMALL_VE, seed=0, log=lambda *_: None)
    paths = ve.write_outputs(run, tmp_path)
    assert paths["png"].read_bytes()[:8] == PNG_MAGIC
    with paths["table_csv"].open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["concept"], r["phase"], r["set"]) for r in rows] == [
        (c, p, s) for c in ve.TEACHERS for p in ve.PHASES for s in ve.SETS
    ]
    assert all(int(r["demos"]) == len(ve.OBJECTS) for r in rows)
    with paths["per_demo_csv"].open() as fh:
        assert len(list(csv.DictReader(fh))) == len(ve.TEACHERS) * len(ve.PHASES) * 2 * len(ve.OBJECTS)
    for concept in ve.TEACHERS:
        result = run[concept]
        assert result.mean_error("learned", "train") < result.mean_error("random", "train")
        assert result.mean_error("learned, system changed", "train") > result.mean_error("learned", "train")
        assert set(result.claims()) >= {
            "learned beats random on train",
            "system change raises the error on train",
        }
    # Both concepts on the same placements; the demo points differ by the concepts' heights.
    narrow, bulge = run["narrow"], run["bulge"]
    assert [d.context.grasp_object.base.tolist() for d in narrow.demos["train"].values()] == [
        d.context.grasp_object.base.tolist() for d in bulge.demos["train"].values()
    ]
    text = paths["table_md"].read_text()
    assert "| recalibrated | test |" in text and "Concept 'bulge'" in text


# ---------------------------------------------------------------------- the scripts' --quick runs
# docs/EXPERIMENTS.md: "each script's --quick variant runs as a smoke test".  These go through
# main() (argument parsing, config, run, write_outputs) with the documented --quick config, in
# process (--workers 1); only structure is asserted.  ~30 s (V-B/C) and ~10 s (V-E) on 2 cores.
def test_vbc_main_quick(tmp_path, capsys) -> None:
    assert vbc.main(["--quick", "--workers", "1", "--seed", "0", "--out", str(tmp_path)]) == 0
    for name in ("vbc_table.md", "vbc_table.csv", "vbc_per_demo.csv", "vbc_theta.csv", "vbc_history.csv"):
        assert (tmp_path / name).stat().st_size > 0
    for name in ("vbc_fig6.png", "vbc_sketches.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_MAGIC
    policies = (*vbc.POLICIES, *vbc.REFERENCES)
    with (tmp_path / "vbc_table.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["policy"], r["set"]) for r in rows] == [(p, s) for s in vbc.SETS for p in policies]
    train, test = vbc.QUICK.demos_per_type - vbc.QUICK.test_per_type, vbc.QUICK.test_per_type
    assert [int(r["demos"]) for r in rows] == [n for n in (train, test, train, test) for _ in policies]
    with (tmp_path / "vbc_per_demo.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 2 * vbc.QUICK.demos_per_type * len(policies)
    with (tmp_path / "vbc_theta.csv").open() as fh:
        assert [r["policy"] for r in csv.DictReader(fh)] == [*vbc.REFERENCES, *vbc.POLICIES]
    with (tmp_path / "vbc_history.csv").open() as fh:
        history = list(csv.DictReader(fh))
    assert {r["policy"] for r in history} == set(vbc.LEARNED)
    assert all(sum(r["policy"] == p for r in history) == vbc.QUICK.generations for p in vbc.LEARNED)
    text = (tmp_path / "vbc_table.md").read_text()
    for p in policies:
        assert f"\n| {p} |" in text
    assert f"{vbc.QUICK.demos_per_type} sketches per type" in text and "Claims:" in text
    assert "wrote" in capsys.readouterr().out


def test_ve_main_quick(tmp_path, capsys) -> None:
    assert ve.main(["--quick", "--workers", "1", "--seed", "0", "--out", str(tmp_path)]) == 0
    for name in ("ve_table.md", "ve_table.csv", "ve_per_demo.csv", "ve_theta.csv", "ve_history.csv"):
        assert (tmp_path / name).stat().st_size > 0
    assert (tmp_path / "ve_grasp.png").read_bytes()[:8] == PNG_MAGIC
    with (tmp_path / "ve_table.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    concepts = ve.QUICK.concepts
    assert concepts == tuple(ve.TEACHERS) == ("narrow", "bulge")
    assert [(r["concept"], r["phase"], r["set"]) for r in rows] == [
        (c, p, s) for c in concepts for p in ve.PHASES for s in ve.SETS
    ]
    per_set = {"train": ve.QUICK.train_per_object, "test": ve.QUICK.test_per_object}
    assert all(int(r["demos"]) == len(ve.OBJECTS) * per_set[r["set"]] for r in rows)
    assert all(float(r["error_mm"]) >= 0 for r in rows)
    with (tmp_path / "ve_per_demo.csv").open() as fh:
        per_demo = list(csv.DictReader(fh))
    assert len(per_demo) == len(concepts) * len(ve.PHASES) * len(ve.OBJECTS) * sum(per_set.values())
    with (tmp_path / "ve_history.csv").open() as fh:
        history = list(csv.DictReader(fh))
    assert len(history) == len(concepts) * 2 * ve.QUICK.generations  # learning + recalibration per concept
    with (tmp_path / "ve_theta.csv").open() as fh:
        theta = {(r["concept"], r["policy"]): r for r in csv.DictReader(fh)}
    assert float(theta[("bulge", "teacher θ*")]["raw:grasp_surface/width"]) == pytest.approx(-1.0)
    assert float(theta[("bulge", "teacher θ*")]["theta:grasp_surface/width"]) == pytest.approx(3.0)
    text = (tmp_path / "ve_table.md").read_text()
    assert "| learned | train |" in text and "| recalibrated | test |" in text
    assert "Concept 'narrow'" in text and "Concept 'bulge'" in text
    assert "wrote" in capsys.readouterr().out


def test_ve_main_one_concept(tmp_path) -> None:
    assert (
        ve.main(
            ["--quick", "--workers", "1", "--generations", "1", "--concept", "bulge", "--out", str(tmp_path)]
        )
        == 0
    )
    with (tmp_path / "ve_table.csv").open() as fh:
        assert {r["concept"] for r in csv.DictReader(fh)} == {"bulge"}
    with pytest.raises(SystemExit):
        ve.main(["--concept", "handle", "--out", str(tmp_path)])
