"""Fig. 2 experiment (ML vs DLM on a 2-D Gaussian): gradients, the robust parts of the claim, outputs.

The thresholds were checked over 100 seeds of the small run (8 trials x 60 iterations: loss
reduction >= 136x, mean ML - DLM > 0 at iterations 1..10 in every seed, DLM ahead in >= 75% of the
trials at iteration 5) and 30 seeds of the default run (crossing in every seed, iterations 22-72;
mean ML - DLM < 0 at every iteration >= 100).  A crossing within 60 iterations is *not* asserted
for the small run: it was missing in 2 of 100 seeds.
"""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from experiments import fig2_ml_vs_dlm as fig2  # noqa: E402

QUICK = fig2.Fig2Config(trials=8, iterations=60)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _fd(f, w: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return np.stack([(f(w + e) - f(w - e)) / (2 * h) for e in np.eye(3) * h], axis=-1)


def test_gradients_match_finite_differences(rng: np.random.Generator) -> None:
    cfg = replace(QUICK, trials=3)
    w = rng.normal(size=(3, 3))
    data = rng.multivariate_normal(np.zeros(2), np.diag([0.3, 1.0]), size=(3, 20))
    loss = fig2.ExpertLoss.from_data(data)

    def cost(x: np.ndarray, w: np.ndarray) -> np.ndarray:
        d = x - w[:, None, :2]
        return 0.5 * np.einsum("tmi,tij,tmj->tm", d, np.linalg.inv(fig2.covariance(w[:, 2], cfg)), d)

    x = rng.normal(size=(3, 5, 2))
    num = np.stack([_fd(lambda v, k=k: cost(x, v)[:, k], w) for k in range(5)], axis=1)
    np.testing.assert_allclose(fig2.grad_cost(x, w, cfg), num, atol=1e-6)

    # Eq. 4 with the exact E_pw term (0) is the log-likelihood gradient (normalizer constant in w).
    z = rng.standard_normal((3, 200_000, 2))
    ml = fig2.ml_gradient(w, data, z, replace(cfg, ml_policy_term="analytic"))
    np.testing.assert_allclose(ml, _fd(lambda v: -cost(data, v).mean(axis=1), w), atol=1e-6)
    # Eq. 6 with p^L ∝ L p_w is grad log E_pw[L]: exactly in closed form, approximately by sampling.
    target = _fd(lambda v: np.log(loss.expected(v, cfg)), w)
    np.testing.assert_allclose(
        fig2.dlm_gradient(w, loss, z, replace(cfg, exact_gradients=True)), target, atol=1e-6
    )
    np.testing.assert_allclose(fig2.dlm_gradient(w, loss, z, cfg), target, atol=0.03)
    # Closed-form expected loss against the samples behind it.
    np.testing.assert_allclose(
        loss(fig2.sample_policy(w, z, cfg)).mean(axis=1), loss.expected(w, cfg), rtol=0.02
    )


def test_small_run_shows_the_early_dlm_lead() -> None:
    result = fig2.run(QUICK, np.random.default_rng(7))
    start = result.loss_ml[:, 0].mean()
    assert start == pytest.approx(result.loss_dlm[:, 0].mean())
    # Both optimize well.
    assert start / result.loss_ml[:, -1].mean() > 50
    assert start / result.loss_dlm[:, -1].mean() > 50
    # DLM is ahead early: in the mean at every one of the first 10 iterations, in most trials at 5.
    assert np.all(result.diff[:, 1:11].mean(axis=0) > 0)
    assert (result.diff[:, 5] > 0).mean() >= 0.5


def test_default_run_ml_catches_up_late() -> None:
    result = fig2.run(fig2.Fig2Config(), np.random.default_rng(0))  # ~0.3 s
    crossing = result.crossing_iteration()
    assert crossing is not None and 10 < crossing < 100
    mean_diff = result.diff.mean(axis=0)
    assert np.all(mean_diff[100:] < 0)
    assert (result.diff[:, -1] < 0).mean() > 0.5


def test_script_writes_table_csv_and_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert fig2.main(["--quick", "--seed", "3", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    expected_iterations = [0, 5, 10, 20, 30, 50, 60]
    assert QUICK.table_iterations == tuple(expected_iterations)

    md = (tmp_path / fig2.TABLE_MD).read_text()
    assert md in printed
    body = [line for line in md.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert [int(line.split("|")[1]) for line in body] == expected_iterations
    assert "Crossing iteration" in md

    with (tmp_path / fig2.TABLE_CSV).open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["iteration"]) for r in rows] == expected_iterations
    assert {
        "ml_mean",
        "ml_std",
        "dlm_mean",
        "dlm_std",
        "diff_mean",
        "dlm_ahead_fraction",
        "crossing_iteration",
    } <= set(rows[0])
    with (tmp_path / fig2.CURVES_CSV).open() as fh:
        assert len(list(csv.reader(fh))) == QUICK.iterations + 2  # header + iterations 0..60
    assert (tmp_path / fig2.PNG_NAME).read_bytes()[:8] == PNG_MAGIC


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="minor_var"):
        fig2.Fig2Config(minor_var=1.5)
    with pytest.raises(ValueError, match="ml_policy_term"):
        fig2.Fig2Config(ml_policy_term="exact")  # type: ignore[arg-type]
