"""Smoke tests of the benchmarks: main() with tiny settings writes a sane --json file.

tuning_throughput.py runs tuner and planner node processes (marked ros and slow);
planner_throughput.py starts planner nodes too and is not run here.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
LWR_KEY_POINTS = "lwr_upper_arm_mid,lwr_elbow,lwr_forearm_mid,lwr_wrist,lwr_palm,lwr_fingertip"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def plan_speed():
    return _load("plan_speed")


@pytest.fixture(scope="module")
def recover():
    return _load("recover")


def _finite_positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def _check_cell(cell: dict, solves: int) -> None:
    assert cell["solves"] == solves
    assert sum(cell["status_counts"].values()) == solves
    assert cell["success_rate"] == 1.0 and cell["successful_solves"] == solves
    assert _finite_positive(cell["median_ms"]) and cell["p90_ms"] >= cell["median_ms"]
    assert cell["median_gn_steps"] >= 1
    assert 0.0 <= cell["max_violation"] <= 1e-3  # PlannerOptions.success_tolerance
    assert 0.0 <= cell["max_goal_error_mm"] <= 1.0
    assert cell["min_clearance_m"] >= 0.0


def test_plan_speed_on_the_bundled_lwr_writes_its_figures(plan_speed, tmp_path, capsys):
    out = tmp_path / "plan_speed.json"
    assert plan_speed.main(["--horizons", "20", "--contexts", "2", "--repeats", "1", "--json", str(out)]) == 0
    assert "successful solves only" in capsys.readouterr().out
    payload = json.loads(out.read_text())
    assert {"benchmark", "robot", "python", "load_average_1min", "settings", "contexts", "results"} <= set(
        payload
    )
    assert payload["load_average_1min"]["cores"] >= 1
    assert payload["benchmark"] == "plan_speed" and payload["robot"] == "kuka_lwr4"
    assert "profile" not in payload
    assert payload["settings"]["medians_over"] == "successful solves"
    assert payload["contexts"]["kept"] == 2 and payload["contexts"]["attempts"] >= 2
    assert set(payload["results"]) == {"T20"}
    figures = payload["results"]["T20"]
    for label in ("cold", "warm"):
        _check_cell(figures[label], 2)
    assert _finite_positive(figures["warm_speedup"]) and _finite_positive(figures["wall_s"])


def test_plan_speed_profile_reports_where_the_cold_time_goes(plan_speed, tmp_path, capsys):
    out = tmp_path / "profile.json"
    assert (
        plan_speed.main(
            ["--horizons", "20", "--contexts", "2", "--repeats", "1", "--profile", "--json", str(out)]
        )
        == 0
    )
    assert "by own time" in capsys.readouterr().out
    profile = json.loads(out.read_text())["profile"]
    assert profile["horizon"] == 20 and profile["solves"] == profile["successful_solves"] == 2
    assert _finite_positive(profile["plain_median_ms"]) and _finite_positive(profile["profiler_inflation"])
    assert profile["gn_steps_per_solve"]["median"] >= 1
    per_step = profile["evaluations_per_gn_step"]
    # The start and every accepted full step but a solve's last are evaluated with derivatives.
    assert per_step["with_derivatives"] >= 1.0
    assert per_step["total"] == pytest.approx(per_step["with_derivatives"] + per_step["values_only"])
    assert _finite_positive(profile["ms_per_gn_step"])
    assert profile["blocks"][0]["block"] == "solve (total)" and profile["blocks"][0][
        "share"
    ] == pytest.approx(1.0)
    assert all(0.0 <= b["share"] <= 1.0 + 1e-9 for b in profile["blocks"])
    for key, share in (("top_cumulative", "cumulative_share"), ("top_own", "own_share")):
        rows = profile[key]
        assert len(rows) == plan_speed.TOP
        assert all(0.0 <= r[share] <= 1.0 + 1e-6 for r in rows)
        assert [r[share] for r in rows] == sorted((r[share] for r in rows), reverse=True)
        assert not any("plan_speed.py" in r["function"] for r in rows)  # the harness is not profiled
    assert "optimizer.py" in profile["top_cumulative"][0]["function"]  # MotionOptimizer.solve
    assert profile["top_cumulative"][0]["cumulative_share"] > 0.95


def test_plan_speed_with_a_urdf_path_samples_reachable_goals(plan_speed, tmp_path):
    from dlmioc_ros.robot import LWR_DEFAULT_POSTURE, bundled_urdf_path

    out = tmp_path / "urdf.json"
    posture = [str(v) for v in LWR_DEFAULT_POSTURE]
    argv = [
        "--horizons",
        "20",
        "--contexts",
        "2",
        "--repeats",
        "1",
        "--urdf",
        str(bundled_urdf_path()),
        "--end-effector",
        "lwr_palm",
        "--key-points",
        LWR_KEY_POINTS,
        "--default-posture",
        *posture,
        "--json",
        str(out),
    ]
    assert plan_speed.main(argv) == 0
    payload = json.loads(out.read_text())
    assert payload["settings"]["default_posture"] == pytest.approx(list(LWR_DEFAULT_POSTURE))
    for label in ("cold", "warm"):
        _check_cell(payload["results"]["T20"][label], 2)
        assert "unreachable_goal" not in payload["results"]["T20"][label]["status_counts"]


def test_plan_speed_rejects_a_default_posture_of_the_wrong_length(plan_speed):
    from dlmioc_ros.robot import bundled_urdf_path

    with pytest.raises(SystemExit) as exit_info:
        plan_speed.main(
            ["--urdf", str(bundled_urdf_path()), "--end-effector", "lwr_palm", "--default-posture", "0", "1"]
        )
    assert exit_info.value.code == 2


@pytest.fixture(scope="module")
def vs_komo():
    return _load("vs_komo")


def test_vs_komo_planner_side_runs_without_komo_and_checks_its_solutions(vs_komo, tmp_path, capsys):
    out = tmp_path / "vs_komo.json"
    argv = ["--horizons", "20", "--contexts", "2", "--rounds", "1", "--scales", "0.1", "1", "--no-komo"]
    assert vs_komo.main([*argv, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "KOMO unavailable (--no-komo)" in text and "cold solve at overall weight scales" in text
    payload = json.loads(out.read_text())
    assert payload["benchmark"] == "vs_komo" and payload["komo"] is False
    t20 = payload["results"]["T20"]
    assert t20["komo"]["count"] == 0 and t20["planner_cold"]["count"] == 2
    for key in ("planner_cold", "planner_warm"):
        assert t20[key]["feasible"] == 2  # by the benchmark's own FK
        assert t20[key]["min_clearance_substeps_mm"] >= 1e3 * vs_komo.MARGIN - 0.5
    scales = payload["results"]["weight_scales"]
    assert scales["identical_gn_steps"] and scales["max_plan_difference_rad"] < 1e-8


def test_vs_komo_own_kinematics_match_the_planners_panda(vs_komo, rng):
    model = vs_komo.panda_model()
    assert len(model.key_points) == 28
    Q = rng.uniform(model.lower, model.upper, size=(5, 7))
    poses = vs_komo.link_poses(Q)
    tip = poses[:, 7] @ np.array([*vs_komo._GRIPPER, 1.0])
    np.testing.assert_allclose(tip[:, :3], model.end_effector_positions(Q), atol=1e-12)
    # Every capsule lies inside the union of its covering key-point spheres (sampled on its surface).
    centres = model.key_point_positions(Q)
    for name, link, centre, axis, length, radius, _ in vs_komo.CAPSULES:
        idx = [i for i, kp in enumerate(model.key_point_names) if kp.startswith(f"kp_{name}_")]
        R, p = poses[:, link, :3, :3], poses[:, link, :3, 3]
        a = np.asarray(axis)
        normal = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        normal /= np.linalg.norm(normal)
        for s in np.linspace(-length / 2, length / 2, 9):
            surface = (R @ (np.asarray(centre) + s * a + radius * normal)) + p  # (N, 3)
            gap = np.linalg.norm(centres[:, idx] - surface[:, None], axis=2) - model.key_point_radii[idx]
            assert np.all(gap.min(axis=1) <= 1e-9)  # midway between two centres it is exactly on the surface


def test_vs_komo_against_komo_when_installed(vs_komo, tmp_path):
    if not vs_komo.komo_available():
        pytest.skip("the optional 'robotic' package (KOMO) is not installed")
    out = tmp_path / "vs_komo.json"
    argv = ["--horizons", "20", "--contexts", "1", "--rounds", "2", "--scales", "--json", str(out)]
    assert vs_komo.main(argv) == 0
    payload = json.loads(out.read_text())
    assert payload["komo"] is True and payload["geometry_error_m"] < 1e-6
    t20 = payload["results"]["T20"]
    assert t20["komo"]["count"] == 2 and len(t20["per_round"]) == 2
    assert t20["cold_ratio_median"] > 0


def test_recover_has_the_three_variants(recover):
    assert recover.VARIANTS == ("full", "sketch", "final")


@pytest.mark.parametrize("variant", ["full", "sketch", "final"])
def test_recover_smallest_run_writes_its_figures(recover, variant, tmp_path, capsys):
    out = tmp_path / f"recover_{variant}.json"
    argv = [
        "--variant",
        variant,
        "--train",
        "1",
        "--test",
        "1",
        "--horizon",
        "3",
        "--max-generations",
        "1",
        "--workers",
        "0",
        "--json",
        str(out),
    ]
    assert recover.main(argv) == 0
    assert "held-out mean loss" in capsys.readouterr().out
    payload = json.loads(out.read_text())
    assert payload["benchmark"] == "recover"
    setup = payload["setup"]
    assert (setup["train"], setup["test"], setup["horizon"], setup["max_generations"], setup["workers"]) == (
        1,
        1,
        3,
        1,
        0,
    )
    assert setup["seeds"] == [1]
    (row,) = payload["results"]
    assert row["variant"] == variant and row["seed"] == 1 and row["dim"] == 12
    assert row["generations"] == 1 and row["evaluations"] >= 1 and row["failed_plans"] <= row["evaluations"]
    for key in (
        "oracle_test_loss",
        "learned_test_loss",
        "heldout_ratio",
        "heldout_ratio_cma_mean",
        "random_heldout_ratio",
        "train_ratio",
        "tuner_seconds",
        "wall_seconds",
        "parameter_rms_error",
    ):
        assert _finite_positive(row[key]), key
    assert math.isfinite(row["scale"])
    assert (
        len(row["theta_star"])
        == len(row["theta_learned_normalized"])
        == len(row["parameter_abs_error"])
        == 12
    )
    assert all(1.0 <= v <= 9.0 for v in row["theta_star"].values())
    assert isinstance(row["reached_1.1x"], bool)
    assert (row["evaluations_to_1.1x"] is None) == (not row["reached_1.1x"])
    # one held-out context: its own ratio is the held-out ratio
    (per_demo,) = row["heldout_ratio_per_demo"].values()
    assert per_demo == pytest.approx(row["heldout_ratio"])
    assert "heldout_ratio_best_mean" not in row  # only with --trace-means


def test_recover_trace_means_scores_every_generations_mean(recover, tmp_path, capsys):
    out = tmp_path / "recover_trace.json"
    argv = ["--variant", "full", "--train", "1", "--test", "2", "--horizon", "3"]
    argv += ["--max-generations", "2", "--workers", "0", "--trace-means", "--json", str(out)]
    assert recover.main(argv) == 0
    assert "best CMA mean of the run" in capsys.readouterr().out
    (row,) = json.loads(out.read_text())["results"]
    ratios = row["heldout_ratio_of_means"]
    assert len(ratios) == 2 and all(_finite_positive(r) for r in ratios)
    # generation 0's mean is the random initial policy
    assert ratios[0] == pytest.approx(row["random_heldout_ratio"])
    assert row["heldout_ratio_best_mean"] == min(ratios) == ratios[row["best_mean_generation"]]
    assert len(row["heldout_ratio_per_demo"]) == 2


def test_recover_rejects_an_empty_training_set(recover):
    with pytest.raises(SystemExit) as exit_info:
        recover.main(["--train", "0", "--workers", "0"])
    assert exit_info.value.code == 2


def test_advice_smallest_run_follows_the_advice_and_returns(tmp_path, capsys):
    advice = _load("advice")
    out = tmp_path / "advice.json"
    argv = ["--horizon", "10", "--converge", "3", "--half-life", "1", "--after", "2"]
    argv += [
        "--search-plans",
        "30",
        "--bounded-generations",
        "2",
        "--max-generations",
        "30",
        "--json",
        str(out),
    ]
    assert advice.main(argv) in (0, 1)  # 1 = a target missed, which tiny settings may do
    assert "gap closed" in capsys.readouterr().out
    payload = json.loads(out.read_text())
    run = payload["inprocess/seed1"]
    summary, rows = run["summary"], run["generations"]
    assert summary["entered_generation"] == 3 and summary["reachable_gap"] > 0
    active = [r for r in rows if r["advice_active"]]
    # log2(100) ≈ 6.6 half-lives of 1 generation: active in generations 3..9, then dropped
    assert [r["generation"] for r in active] == list(range(3, 10))
    assert summary["faded_after_generation"] == 9
    # By design: never worse than 3 × the pre-advice loss while active; at the fade the best permanent
    # θ: the pre-advice one (the same plan) or one the episode found with a lower permanent loss.
    assert all(r["permanent_ratio"] <= 3.0 for r in active)
    back = active[-1]
    assert back["to_original_cm"] == 0.0 or back["permanent_ratio"] < 1.0, back
    assert summary["permanent_ratio_at_fade"] == back["permanent_ratio"] <= 1.0
    assert max(r["gap_closed"] for r in active) > 0.0  # the published plan moved toward the advice
    # within the 3x bound no θ closes more than the unbounded search's gap, and θ0 itself is feasible
    assert 0.0 <= summary["bounded_closure"] <= 1.0 + 1e-9


def test_timing_benchmark_writes_its_figures(tmp_path, capsys):
    timing = _load("timing")
    out = tmp_path / "timing.json"
    argv = ["--seed", "4", "--generations", "2", "--train", "4", "--test", "2", "--json", str(out)]
    assert timing.main(argv) == 0
    payload = json.loads(out.read_text())
    rows = {r["timing"]: r for r in payload["rows"]}
    assert set(rows) == {"learned", "fixed"}
    assert rows["fixed"]["intercept_s"] is None
    # 4 demos of a 0.6 s + 2.5 s/m teacher: the fit is close, and it times the held-out plans
    assert rows["learned"]["intercept_s"] + 0.5 * rows["learned"]["slope_s_per_m"] == pytest.approx(
        1.85, rel=0.1
    )
    assert rows["learned"]["test_timed_cm"] < rows["fixed"]["test_timed_cm"]
    assert payload["summary"]["median_timed_over_path_learned"] == rows["learned"]["timed_over_path"]
    assert "median timed/path, learned" in capsys.readouterr().out


@pytest.mark.ros
@pytest.mark.slow
def test_tuning_throughput_runs_the_tuner_in_process_and_with_a_planner_node(
    ros_env, ros_domain_id, tmp_path, capsys
):
    """The real tuner loop (node processes), 2 generations: identical histories, sane figures."""
    throughput = _load("tuning_throughput")
    out = tmp_path / "throughput.json"
    argv = ["--generations", "2", "--configs", "inprocess_1", "planners_1", "--domain-id", str(ros_domain_id)]
    assert throughput.main([*argv, "--json", str(out)]) == 0  # 0: identical histories, clean exits
    assert "identical histories in every configuration: yes" in capsys.readouterr().out
    payload = json.loads(out.read_text())
    assert payload["identical_histories"] is True
    assert set(payload["exit_codes"]) == {"inprocess_1", "planners_1"}
    assert all(code == 0 for codes in payload["exit_codes"].values() for code in codes)
    assert all(
        len(walls) == 2 and all(_finite_positive(w) for w in walls)
        for walls in payload["wall_times"].values()
    )
    (target,) = payload["targets"]  # only planners_1 vs inprocess_1 of the three can be judged here
    assert (target["config"], target["baseline"], target["target"]) == ("planners_1", "inprocess_1", 0.9)
    assert target["ratio"] == pytest.approx(
        payload["median_s_per_generation"]["inprocess_1"] / payload["median_s_per_generation"]["planners_1"]
    )
    assert len(target["per_round"]) == 1 and target["median_per_round"] == target["per_round"][0]
