"""Fig. 2 of the paper: Maximum Likelihood (Eq. 4) vs Direct Loss Minimization (Eq. 6) on a 2-D Gaussian.

    python -m experiments.fig2_ml_vs_dlm                    # 50 trials x 200 iterations
    python -m experiments.fig2_ml_vs_dlm --quick            # 8 trials x 60 iterations
    python -m experiments.fig2_ml_vs_dlm --trials 20 --iterations 100 --seed 3 --out /tmp/fig2
    python -m experiments.fig2_ml_vs_dlm --exact-gradients  # ablation: closed-form gradients, no sampling

Setup (paper, Sec. II-A):

* Policy ``p(x; w) ∝ exp(-C(x, w))``, ``C`` the negative log density of a Gaussian with mean
  ``(mu_x, mu_y)`` and principal-axis angle ``phi``, ``w = (mu_x, mu_y, phi)``; axis variances fixed
  at 1 (major) and 0.3 (minor).  Because the variances are fixed, ``det Sigma`` and hence the
  normalizer do not depend on ``w``: ``C = 1/2 (x - mu)^T Sigma(phi)^-1 (x - mu) + const``.
* Expert ``N(0, diag(0.3, 1))`` (major axis along y); ``N`` expert samples per trial.
* Loss ``L(x) = 1/2 (x - mu_e)^T Sigma_e^-1 (x - mu_e)`` with the empirical mean/covariance
  (1/N, the ML estimate) of that trial's expert samples.

Gradients (both in the paper's form ``-E_first[grad C] + E_pw[grad C]``):

* ML (Eq. 4): first term over the expert data, exact.  ``g_ml`` is the log-likelihood gradient;
  step ``w += eta_t g/|g|``.
* DLM (Eq. 6): first term over the loss-weighted policy ``p^L ∝ L(x) p_w(x)``.  The paper
  minimizes the expected loss ``E_pw[L]`` "rather than maximizing an expected reward"; with
  ``L >= 0`` the identity ``grad E_pw[L] = E_pw[L] (-E_{p^L}[grad C] + E_pw[grad C])`` is Eq. 6
  with ``R`` replaced by ``L`` (so ``g`` is ``grad log E_pw[L]``, a positive multiple of
  ``grad E_pw[L]``; the multiple drops out under normalization); step ``w -= eta_t g/|g|``.
  ``exp(-L)`` weights would instead ascend ``E_pw[exp(-L)]``, a different objective.
  ``E_{p^L}`` is self-normalized importance sampling on ``K`` samples from ``p_w``.
* ``E_pw[grad C]``: exactly 0 here (the expected score of a normalized family whose normalizer
  is constant in ``w``).  By default both methods estimate it from the same ``K`` samples of
  ``p_w`` (the paper's form, and an equal sampling budget): for DLM this is the usual baseline
  that makes the weights ``(L_k - mean L)/sum L``; for ML it is pure zero-mean noise.
  ``--ml-policy-term analytic`` uses the exact 0 for ML instead (an ML gradient without noise).
  The ``K`` standard-normal draws per iteration are shared by the two methods (common random
  numbers), so the ML - DLM difference is not swamped by independent sampling noise.
* ``--exact-gradients``: both gradients in closed form (ML: the exact Eq. 4; DLM: grad log E_pw[L]),
  to separate the objectives' shapes from Monte-Carlo noise.

Evaluation (the quantity Fig. 2 plots as "loss"): the expected loss ``E_pw[L]`` in closed form,
reported as the excess over its minimum ``min_w E_pw[L]`` (same per-trial constant for both
methods, so differences are unchanged; the excess makes convergence visible on a log axis).
The KL divergence from the true expert, ``KL(p_expert || p_w)``, is reported as a second view;
it is ML's objective with the true expert in place of the samples, so it leans towards ML as much
as ``E_pw[L]`` leans towards DLM.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from experiments import common

DEFAULT_OUT = Path("results/experiments/fig2")
PNG_NAME = "fig2_ml_vs_dlm.png"
TABLE_MD = "fig2_table.md"
TABLE_CSV = "fig2_table.csv"
CURVES_CSV = "fig2_curves.csv"


@dataclass(frozen=True)
class Fig2Config:
    """One Fig. 2 run; ``trials`` learning problems are run side by side (vectorized)."""

    trials: int = common.flag(50, "learning trials")
    iterations: int = common.flag(200, "iterations per trial")
    expert_samples: int = 20
    """N: expert data points per trial (the black points of Fig. 2, left)."""
    policy_samples: int = common.flag(
        100, "K: samples of p_w per iteration and method (both Monte-Carlo expectations)"
    )
    eta: float = 3.0
    c: float = 10.0
    """Step size eta / (t + c) on the normalized gradient, t = 0, 1, ..."""
    major_var: float = 1.0
    minor_var: float = 0.3
    start_radius: tuple[float, float] = (2.0, 4.0)
    """Initial mean uniform in this annulus around the expert mean; initial angle uniform in [0, pi)."""
    ml_policy_term: Literal["sampled", "analytic"] = common.flag(
        "sampled", "ML's E_pw[grad C]: Monte-Carlo like DLM (sampled) or its exact value 0 (analytic)"
    )
    exact_gradients: bool = common.flag(
        False,
        "ablation: closed-form gradients for both methods (no Monte-Carlo noise; ml_policy_term is moot)",
    )
    report_iterations: tuple[int, ...] = (0, 5, 10, 20, 30, 50, 100, 150, 200)

    def __post_init__(self) -> None:
        if self.trials < 1 or self.iterations < 1 or self.expert_samples < 3 or self.policy_samples < 2:
            raise ValueError(
                f"need trials >= 1, iterations >= 1, expert_samples >= 3, policy_samples >= 2; got "
                f"{self.trials}, {self.iterations}, {self.expert_samples}, {self.policy_samples}"
            )
        if not (self.eta > 0 and self.c > 0 and 0 < self.minor_var < self.major_var):
            raise ValueError(
                f"need eta, c > 0 and 0 < minor_var < major_var; got {self.eta}, {self.c}, "
                f"{self.minor_var}, {self.major_var}"
            )
        if self.ml_policy_term not in ("sampled", "analytic"):
            raise ValueError(f"ml_policy_term must be 'sampled' or 'analytic', got {self.ml_policy_term!r}")

    @property
    def table_iterations(self) -> tuple[int, ...]:
        """Report iterations that exist in this run, always including the last one."""
        its = sorted({t for t in self.report_iterations if t <= self.iterations} | {self.iterations})
        return tuple(its)


QUICK = Fig2Config(trials=8, iterations=60)


@dataclass(frozen=True)
class Fig2Result:
    """Per-trial trajectories; ``I = iterations + 1`` (index 0 is the start)."""

    config: Fig2Config
    expert_data: np.ndarray
    """(trials, N, 2) expert samples."""
    w_ml: np.ndarray
    """(trials, I, 3) hypotheses (mu_x, mu_y, phi) under ML."""
    w_dlm: np.ndarray
    """(trials, I, 3) hypotheses under DLM."""
    loss_ml: np.ndarray
    """(trials, I) excess expected loss E_pw[L] - min_w E_pw[L] under ML."""
    loss_dlm: np.ndarray
    kl_ml: np.ndarray
    """(trials, I) KL(p_expert || p_w) under ML."""
    kl_dlm: np.ndarray
    loss_floor: np.ndarray
    """(trials,) min_w E_pw[L] (added back to the excess gives the raw expected loss)."""
    elapsed: float

    @property
    def diff(self) -> np.ndarray:
        """(trials, I) loss ML - DLM: positive where DLM is ahead."""
        return self.loss_ml - self.loss_dlm

    def crossing_iteration(self) -> int | None:
        """First iteration after DLM took the lead (mean ML - DLM > 0) at which the mean
        difference is <= 0."""
        mean = self.diff.mean(axis=0)
        ahead = np.flatnonzero(mean > 0)
        if ahead.size == 0:
            return None
        after = np.flatnonzero(mean[ahead[0] :] <= 0)
        return int(ahead[0] + after[0]) if after.size else None


# --- Gaussian policy --------------------------------------------------------------------------


def _axes(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit major axis u and minor axis v for angles ``phi`` (...,) -> (..., 2) each."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c, s], axis=-1), np.stack([-s, c], axis=-1)


def covariance(phi: np.ndarray, cfg: Fig2Config) -> np.ndarray:
    """Sigma(phi) = major u u^T + minor v v^T, (...,) -> (..., 2, 2)."""
    u, v = _axes(phi)
    return (
        cfg.major_var * u[..., :, None] * u[..., None, :] + cfg.minor_var * v[..., :, None] * v[..., None, :]
    )


def grad_cost(x: np.ndarray, w: np.ndarray, cfg: Fig2Config) -> np.ndarray:
    """grad_w C(x, w) for points x (T, M, 2) and hypotheses w (T, 3) -> (T, M, 3).

    With d = x - mu, a = u.d, b = v.d: C = a^2/(2 major) + b^2/(2 minor) + const, da/dphi = b,
    db/dphi = -a, so dC/dphi = a b (1/major - 1/minor) and grad_mu C = -Sigma^-1 d.
    """
    u, v = _axes(w[:, 2])
    d = x - w[:, None, :2]
    a = np.einsum("tmi,ti->tm", d, u)
    b = np.einsum("tmi,ti->tm", d, v)
    g_mu = -((a / cfg.major_var)[..., None] * u[:, None, :] + (b / cfg.minor_var)[..., None] * v[:, None, :])
    g_phi = a * b * (1.0 / cfg.major_var - 1.0 / cfg.minor_var)
    return np.concatenate([g_mu, g_phi[..., None]], axis=-1)


def sample_policy(w: np.ndarray, z: np.ndarray, cfg: Fig2Config) -> np.ndarray:
    """x = mu + sqrt(major) z_1 u + sqrt(minor) z_2 v for standard normal z (T, K, 2)."""
    u, v = _axes(w[:, 2])
    return (
        w[:, None, :2]
        + np.sqrt(cfg.major_var) * z[..., :1] * u[:, None, :]
        + np.sqrt(cfg.minor_var) * z[..., 1:] * v[:, None, :]
    )


@dataclass(frozen=True)
class ExpertLoss:
    """L(x) = 1/2 (x - mean)^T precision (x - mean), one per trial."""

    mean: np.ndarray
    """(T, 2) empirical expert mean."""
    precision: np.ndarray
    """(T, 2, 2) inverse empirical expert covariance."""

    @classmethod
    def from_data(cls, data: np.ndarray) -> ExpertLoss:
        mean = data.mean(axis=1)
        d = data - mean[:, None, :]
        cov = np.einsum("tni,tnj->tij", d, d) / data.shape[1]
        return cls(mean=mean, precision=np.linalg.inv(cov))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        d = x - self.mean[:, None, :]
        return 0.5 * np.einsum("tmi,tij,tmj->tm", d, self.precision, d)

    def expected(self, w: np.ndarray, cfg: Fig2Config) -> np.ndarray:
        """E_{p_w}[L] = 1/2 ((mu - mean)^T P (mu - mean) + tr(P Sigma)), closed form, (T,)."""
        d = w[:, :2] - self.mean
        sigma = covariance(w[:, 2], cfg)
        return 0.5 * (
            np.einsum("ti,tij,tj->t", d, self.precision, d) + np.einsum("tij,tji->t", self.precision, sigma)
        )

    def floor(self, cfg: Fig2Config) -> np.ndarray:
        """min_w E_pw[L]: mu at the mean, major axis on P's smallest eigenvalue (rearrangement)."""
        lam = np.linalg.eigvalsh(self.precision)  # ascending
        return 0.5 * (cfg.major_var * lam[:, 0] + cfg.minor_var * lam[:, 1])


def kl_from_expert(w: np.ndarray, cfg: Fig2Config) -> np.ndarray:
    """KL(N(0, diag(minor, major)) || p_w); the log-det term is 0 (same eigenvalues)."""
    prec = np.linalg.inv(covariance(w[:, 2], cfg))
    sigma_t = np.diag([cfg.minor_var, cfg.major_var])
    mu = w[:, :2]
    return 0.5 * (np.einsum("tij,ji->t", prec, sigma_t) + np.einsum("ti,tij,tj->t", mu, prec, mu) - 2.0)


# --- the two update rules ---------------------------------------------------------------------


def _normalized(g: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(g, axis=-1, keepdims=True)
    return g / np.maximum(norm, 1e-300)


def ml_gradient(w: np.ndarray, data: np.ndarray, z: np.ndarray, cfg: Fig2Config) -> np.ndarray:
    """Eq. 4: -E_D[grad C] + E_pw[grad C] (ascent direction of the log-likelihood), (T, 3)."""
    g = -grad_cost(data, w, cfg).mean(axis=1)
    if cfg.ml_policy_term == "sampled" and not cfg.exact_gradients:
        g = g + grad_cost(sample_policy(w, z, cfg), w, cfg).mean(axis=1)
    return g


def dlm_gradient(w: np.ndarray, loss: ExpertLoss, z: np.ndarray, cfg: Fig2Config) -> np.ndarray:
    """Eq. 6 with p^L ∝ L p_w: -E_{p^L}[grad C] + E_pw[grad C] = grad log E_pw[L] (ascent), (T, 3)."""
    if cfg.exact_gradients:
        # grad E_pw[L]: P (mu - mean) and 1/2 tr(P dSigma/dphi) = (major - minor) v^T P u.
        u, v = _axes(w[:, 2])
        g_mu = np.einsum("tij,tj->ti", loss.precision, w[:, :2] - loss.mean)
        g_phi = (cfg.major_var - cfg.minor_var) * np.einsum("ti,tij,tj->t", v, loss.precision, u)
        return np.column_stack([g_mu, g_phi]) / loss.expected(w, cfg)[:, None]
    x = sample_policy(w, z, cfg)
    gc = grad_cost(x, w, cfg)
    lk = loss(x)
    weights = lk / lk.sum(axis=1, keepdims=True)  # self-normalized importance weights of p^L
    return -np.einsum("tk,tkj->tj", weights, gc) + gc.mean(axis=1)


# --- the experiment ---------------------------------------------------------------------------


def run(cfg: Fig2Config, rng: np.random.Generator) -> Fig2Result:
    """All trials at once; every random draw comes from ``rng``."""
    start = time.perf_counter()
    T, n_iterates = cfg.trials, cfg.iterations + 1
    expert_cov = np.diag([cfg.minor_var, cfg.major_var])
    data = rng.multivariate_normal(np.zeros(2), expert_cov, size=(T, cfg.expert_samples))
    loss = ExpertLoss.from_data(data)

    # Uniform in area over the annulus, so starts are not crowded at the inner radius.
    r0, r1 = cfg.start_radius
    radius = np.sqrt(rng.uniform(r0**2, r1**2, size=T))
    bearing = rng.uniform(0.0, 2.0 * np.pi, size=T)
    w0 = np.column_stack(
        [radius * np.cos(bearing), radius * np.sin(bearing), rng.uniform(0.0, np.pi, size=T)]
    )
    w0[:, :2] += loss.mean

    w_ml = np.empty((T, n_iterates, 3))
    w_dlm = np.empty((T, n_iterates, 3))
    w_ml[:, 0] = w_dlm[:, 0] = w0
    for t in range(cfg.iterations):
        eta_t = cfg.eta / (t + cfg.c)
        z = rng.standard_normal((T, cfg.policy_samples, 2))  # shared by both methods
        w_ml[:, t + 1] = w_ml[:, t] + eta_t * _normalized(ml_gradient(w_ml[:, t], data, z, cfg))
        w_dlm[:, t + 1] = w_dlm[:, t] - eta_t * _normalized(dlm_gradient(w_dlm[:, t], loss, z, cfg))

    floor = loss.floor(cfg)

    def excess(w: np.ndarray) -> np.ndarray:
        return np.stack([loss.expected(w[:, i], cfg) for i in range(n_iterates)], axis=1) - floor[:, None]

    def kl(w: np.ndarray) -> np.ndarray:
        return np.stack([kl_from_expert(w[:, i], cfg) for i in range(n_iterates)], axis=1)

    return Fig2Result(
        config=cfg,
        expert_data=data,
        w_ml=w_ml,
        w_dlm=w_dlm,
        loss_ml=excess(w_ml),
        loss_dlm=excess(w_dlm),
        kl_ml=kl(w_ml),
        kl_dlm=kl(w_dlm),
        loss_floor=floor,
        elapsed=time.perf_counter() - start,
    )


# --- reporting --------------------------------------------------------------------------------


def table_rows(result: Fig2Result) -> list[dict[str, float | int]]:
    """One row per report iteration: mean/std over trials of both losses and their difference."""
    rows: list[dict[str, float | int]] = []
    for t in result.config.table_iterations:
        ml, dlm, diff = result.loss_ml[:, t], result.loss_dlm[:, t], result.diff[:, t]
        rows.append(
            {
                "iteration": t,
                "ml_mean": float(ml.mean()),
                "ml_std": float(ml.std()),
                "dlm_mean": float(dlm.mean()),
                "dlm_std": float(dlm.std()),
                "diff_mean": float(diff.mean()),
                "diff_std": float(diff.std()),
                "dlm_ahead_fraction": float((diff > 0).mean()),
                "kl_ml_mean": float(result.kl_ml[:, t].mean()),
                "kl_dlm_mean": float(result.kl_dlm[:, t].mean()),
            }
        )
    return rows


def format_table(result: Fig2Result) -> str:
    cfg = result.config
    crossing = result.crossing_iteration()
    sampling = (
        "exact gradients (no sampling)"
        if cfg.exact_gradients
        else f"K={cfg.policy_samples} policy samples/iteration, ML E_pw term: {cfg.ml_policy_term}"
    )
    lines = [
        f"Fig. 2 — ML vs DLM, {cfg.trials} trials × {cfg.iterations} iterations, N={cfg.expert_samples} "
        f"expert samples, η/(t+c) = {cfg.eta:g}/(t+{cfg.c:g}), {sampling}",
        "",
        "Loss = excess expected loss E_pw[L] − min_w E_pw[L] (mean ± std over trials); "
        "ML − DLM > 0 means DLM is ahead.",
        "",
    ]
    header = ["iteration", "ML loss", "DLM loss", "ML − DLM", "DLM ahead", "KL ML", "KL DLM"]
    rows = [
        [
            r["iteration"],
            f"{r['ml_mean']:.4g} ± {r['ml_std']:.3g}",
            f"{r['dlm_mean']:.4g} ± {r['dlm_std']:.3g}",
            f"{r['diff_mean']:+.3g} ± {r['diff_std']:.3g}",
            f"{r['dlm_ahead_fraction']:.0%}",
            f"{r['kl_ml_mean']:.3g}",
            f"{r['kl_dlm_mean']:.3g}",
        ]
        for r in table_rows(result)
    ]
    lines += [
        common.markdown_table(header, rows, align="r" * len(header)),
        "",
        "Crossing iteration (mean ML − DLM first ≤ 0 after DLM led): "
        f"{crossing if crossing is not None else 'none'}",
        f"min_w E_pw[L] (added back gives the raw expected loss): {result.loss_floor.mean():.3f} ± "
        f"{result.loss_floor.std():.3f}; KL = KL(p_expert ‖ p_w) to the true expert (mean).",
    ]
    return "\n".join(lines) + "\n"


def csv_rows(result: Fig2Result) -> list[dict[str, float | int | str]]:
    """``table_rows`` with the crossing iteration in every row ('' for none)."""
    crossing = result.crossing_iteration()
    return [{**r, "crossing_iteration": "" if crossing is None else crossing} for r in table_rows(result)]


def curve_rows(result: Fig2Result) -> list[dict[str, int | str]]:
    """Per-iteration means/stds (the curves of the middle and right panels)."""
    curves = {"ml": result.loss_ml, "dlm": result.loss_dlm, "diff": result.diff}
    return [
        {"iteration": t}
        | {
            f"{name}_{stat}": f"{getattr(c[:, t], stat)():.6g}"
            for name, c in curves.items()
            for stat in ("mean", "std")
        }
        for t in range(result.loss_ml.shape[1])
    ]


def plot(path: Path, result: Fig2Result, trial: int = 0) -> None:
    """The three panels of Fig. 2 (ML red, DLM blue)."""
    from matplotlib.patches import Ellipse

    cfg = result.config
    fig = common.new_figure((16, 4.8))
    ax_path, ax_loss, ax_diff = fig.subplots(1, 3)

    # Left: 1-sigma ellipses along both paths for one trial.
    width, height = 2 * np.sqrt(cfg.major_var), 2 * np.sqrt(cfg.minor_var)
    shown = sorted({0, *np.unique(np.geomspace(1, cfg.iterations, 12).astype(int))})
    for w, color, label in ((result.w_ml[trial], "red", "ML"), (result.w_dlm[trial], "blue", "DLM")):
        ax_path.plot(w[:, 0], w[:, 1], color=color, lw=1.2, label=label)
        for i in shown[1:]:
            ax_path.add_patch(
                Ellipse(
                    tuple(w[i, :2]),
                    width,
                    height,
                    angle=float(np.degrees(w[i, 2])),
                    fill=False,
                    color=color,
                    lw=0.8,
                    alpha=0.25 + 0.75 * i / cfg.iterations,
                )
            )
    w0 = result.w_ml[trial, 0]
    ax_path.add_patch(
        Ellipse(
            tuple(w0[:2]),
            width,
            height,
            angle=float(np.degrees(w0[2])),
            fill=False,
            color="black",
            lw=2.0,
            label="initial hypothesis",
        )
    )
    ax_path.scatter(*result.expert_data[trial].T, s=10, color="black", label="expert samples")
    # Square view around paths and data (patches do not autoscale), padded by the major semi-axis.
    pts = np.concatenate([result.w_ml[trial, :, :2], result.w_dlm[trial, :, :2], result.expert_data[trial]])
    centre, half = (
        (pts.max(0) + pts.min(0)) / 2,
        (pts.max(0) - pts.min(0)).max() / 2 + 1.2 * np.sqrt(cfg.major_var),
    )
    ax_path.set_xlim(centre[0] - half, centre[0] + half)
    ax_path.set_ylim(centre[1] - half, centre[1] + half)
    ax_path.set_aspect("equal")
    ax_path.legend(loc="best", fontsize=8)
    ax_path.set_title(f"hypothesis paths (trial {trial}, ellipses at {len(shown) - 1} iterations)")

    # Middle: loss progressions, every trial.
    its = np.arange(cfg.iterations + 1)
    for k in range(cfg.trials):
        ax_loss.semilogy(its, result.loss_ml[k], color="red", lw=0.6, alpha=0.5)
        ax_loss.semilogy(its, result.loss_dlm[k], color="blue", lw=0.6, alpha=0.5)
    ax_loss.plot([], [], color="red", label="ML")
    ax_loss.plot([], [], color="blue", label="DLM")
    ax_loss.set_xlabel("iteration")
    ax_loss.set_ylabel("E_pw[L] − min E_pw[L]")
    ax_loss.legend()
    ax_loss.set_title(f"loss progressions ({cfg.trials} trials)")

    # Right: ML - DLM, mean and +-1 std over trials.
    mean, std = result.diff.mean(axis=0), result.diff.std(axis=0)
    for k in range(cfg.trials):
        ax_diff.plot(its, result.diff[k], color="gray", lw=0.4, alpha=0.3)
    ax_diff.plot(its, mean, color="magenta", lw=2, label="mean")
    ax_diff.plot(its, mean + std, color="red", lw=1, ls="--", label="± 1 std")
    ax_diff.plot(its, mean - std, color="red", lw=1, ls="--")
    ax_diff.axhline(0.0, color="black", lw=0.6)
    ax_diff.set_xlabel("iteration")
    ax_diff.set_ylabel("loss ML − DLM  (> 0: DLM ahead)")
    ax_diff.legend()
    ax_diff.set_title("loss difference per iteration")

    common.save_figure(fig, path, dpi=110)


def write_outputs(result: Fig2Result, out: Path) -> dict[str, Path]:
    return common.write_files(
        out,
        {
            "table_md": (TABLE_MD, format_table(result)),
            "table_csv": (TABLE_CSV, csv_rows(result)),
            "curves_csv": (CURVES_CSV, curve_rows(result)),
            "png": (PNG_NAME, lambda path: plot(path, result)),
        },
    )


def run_seeded(cfg: Fig2Config, seed: int) -> Fig2Result:
    """``run`` with a generator seeded by ``seed`` (the command line's ``--seed``)."""
    return run(cfg, np.random.default_rng(seed))


main = common.ExperimentCLI(
    __doc__, Fig2Config(), QUICK, DEFAULT_OUT, run_seeded, write_outputs, format_table
).main


if __name__ == "__main__":
    sys.exit(main())
