"""Write tests/data/cstep_dynamics_reference.npz: small fixed C-step and dynamics-fit inputs and outputs.

The outputs were computed by the code as it stood before the C-step and dynamics refit were made
faster (commit f98da1e): tests/test_cstep_dynamics_reference.py checks that today's code still gives
them to 1e-9 relative. Rerun this script only to pin a deliberate change of results:

    .venv/bin/python tests/data/make_cstep_dynamics_reference.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from gps.controllers.linear_gaussian import LinearGaussianController  # noqa: E402
from gps.costs.base import QuadraticCost  # noqa: E402
from gps.dynamics import DynamicsPrior, DynamicsPriorConfig  # noqa: E402
from gps.dynamics.fit import fit_joint  # noqa: E402
from gps.dynamics.linear_gaussian import LinearGaussianDynamics  # noqa: E402
from gps.traj_opt import KLConstrainedLQR  # noqa: E402
from gps.traj_opt.model_check import model_spread_ratio  # noqa: E402

OUT = Path(__file__).with_name("cstep_dynamics_reference.npz")

# C-step problem: M conditions, T steps.
M, T, DX, DU = 3, 20, 6, 2
# Dynamics data: UPDATES prior updates of N trajectories each, TD steps.
UPDATES, N, TD = 4, 4, 20
PRIOR_CONFIG = dict(max_trajectories=12, min_points_per_cluster=20, max_clusters=4)
RIDGES = (1e-6, 1e-2)
# The solves: (name, solver settings, kl target factor per condition, η warm start).
SOLVES = (("cold", {}, (0.2, 0.2, 0.2), (1.0, 1.0, 1.0)),
          ("warm", {}, (0.3, 0.14, 0.26), "cold"),
          ("entropy", {"entropy_weight": 0.5}, (0.2, 0.1, 0.4), (0.1, 10.0, 1.0)),
          ("tight", {"kl_tolerance": 0.01}, (0.05, 2.0, 0.5), (1.0, 1.0, 1.0)))


def cstep_inputs(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Random stable time-varying dynamics, PD costs with a target and noisy reference controllers."""
    A0 = rng.normal(size=(M, DX, DX))
    A0 *= 0.98 / np.abs(np.linalg.eigvals(A0)).max(axis=-1)[:, None, None]
    B0 = 0.3 * rng.normal(size=(M, DX, DU))
    F = np.concatenate([A0, B0], axis=-1)[:, None] + 0.02 * rng.normal(size=(M, T, DX, DX + DU))
    F[:, -1] = 0.0
    noise = rng.normal(size=(M, T, DX, DX)) * 0.03
    weights = np.r_[np.full(DX, 1.0), np.full(DU, 1e-2)]
    C = np.broadcast_to(np.diag(weights), (M, T, DX + DU, DX + DU)).copy()
    C[:, -1, :DX, :DX] *= 10.0
    target = np.concatenate([rng.normal(size=(M, DX)), np.zeros((M, DU))], axis=-1)
    ref_cov = rng.normal(size=(M, T, DU, DU)) * 0.3
    return {"F": F, "f": 0.05 * rng.normal(size=(M, T, DX)),
            "dyn_cov": noise @ np.swapaxes(noise, -1, -2) + 1e-3 * np.eye(DX),
            "x0_mean": rng.normal(size=(M, DX)), "x0_cov": np.broadcast_to(1e-2 * np.eye(DX), (M, DX, DX)).copy(),
            "C": C, "c": -np.einsum("mtij,mj->mti", C, target), "const": rng.normal(size=(M, T)),
            "ref_K": 0.2 * rng.normal(size=(M, T, DU, DX)), "ref_k": 0.2 * rng.normal(size=(M, T, DU)),
            "ref_cov": ref_cov @ np.swapaxes(ref_cov, -1, -2) + 0.3 * np.eye(DU)}


def cstep_objects(arrays):
    """The per-condition dynamics, costs and reference controllers of :func:`cstep_inputs`' arrays."""
    dynamics = [LinearGaussianDynamics(F=arrays["F"][m], f=arrays["f"][m], cov=arrays["dyn_cov"][m],
                                       x0_mean=arrays["x0_mean"][m], x0_cov=arrays["x0_cov"][m]) for m in range(M)]
    costs = [QuadraticCost(C=arrays["C"][m], c=arrays["c"][m], const=arrays["const"][m]) for m in range(M)]
    references = [LinearGaussianController.from_covariance(arrays["ref_K"][m], arrays["ref_k"][m], arrays["ref_cov"][m])
                  for m in range(M)]
    return dynamics, costs, references


def cstep_outputs(arrays) -> dict[str, np.ndarray]:
    """Every solve's controllers, η, KL, pass counts and marginals."""
    dynamics, costs, references = cstep_objects(arrays)
    out, etas = {}, {}
    for name, settings, factors, eta_init in SOLVES:
        eta_init = etas[eta_init] if isinstance(eta_init, str) else np.array(eta_init)
        result = KLConstrainedLQR(**settings).solve(dynamics, costs, references, np.array(factors) * T, eta_init)
        etas[name] = result.eta
        for field in ("K", "k", "cov", "chol", "inv_cov"):
            out[f"{name}/{field}"] = np.stack([getattr(c, field) for c in result.controllers])
        out[f"{name}/eta"], out[f"{name}/kl"] = result.eta, result.kl
        out[f"{name}/backward_passes"] = result.backward_passes
        out[f"{name}/batched_passes"] = np.asarray(result.batched_passes)
        out[f"{name}/converged"] = result.converged
        out[f"{name}/marginals_mean"] = result.marginals.mean
    return out


def dynamics_inputs(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """UPDATES batches of N noisy trajectories of a mildly nonlinear system, and the controller that drove them."""
    A = rng.normal(size=(DX, DX)) / np.sqrt(DX)
    A *= 0.95 / np.abs(np.linalg.eigvals(A)).max()
    B = 0.3 * rng.normal(size=(DX, DU))
    gains = 0.05 * rng.normal(size=(TD, DU, DX))
    offsets = 0.3 * rng.normal(size=(TD, DU))
    X = np.zeros((UPDATES, N, TD, DX))
    U = np.zeros((UPDATES, N, TD, DU))
    X[:, :, 0] = rng.normal(size=DX) + 0.05 * rng.normal(size=(UPDATES, N, DX))
    for t in range(TD):
        U[:, :, t] = X[:, :, t] @ gains[t].T + offsets[t] + 0.5 * rng.normal(size=(UPDATES, N, DU))
        if t + 1 < TD:
            X[:, :, t + 1] = (X[:, :, t] @ A.T + U[:, :, t] @ B.T + 0.1 * np.tanh(X[:, :, t])
                              + 0.01 * rng.normal(size=(UPDATES, N, DX)))
    return {"X": X, "U": U, "gains": gains, "offsets": offsets, "controller_cov": np.broadcast_to(0.25 * np.eye(DU), (TD, DU, DU)).copy()}


def dynamics_outputs(arrays) -> dict[str, np.ndarray]:
    """After each prior update: the mixture and the NIW prior's joint fit; after the last two, the models at RIDGES."""
    prior = DynamicsPrior(DynamicsPriorConfig(**PRIOR_CONFIG))
    controller = LinearGaussianController.from_covariance(arrays["gains"], arrays["offsets"], arrays["controller_cov"])
    out = {}
    for i in range(UPDATES):
        X, U = arrays["X"][i], arrays["U"][i]
        prior = prior.update(X, U, seed=100 + i)
        out[f"update{i}/weights"] = prior.mixture.weights
        out[f"update{i}/means"] = prior.mixture.means
        out[f"update{i}/covariances"] = prior.mixture.covariances
        joint = fit_joint(X, U, prior)
        out[f"update{i}/joint_mean"] = joint.mean
        out[f"update{i}/x0_mean"], out[f"update{i}/x0_cov"] = joint.x0_mean, joint.x0_cov
        for r, ridge in enumerate(RIDGES if i >= UPDATES - 2 else ()):  # the warm-started updates
            model = joint.dynamics(ridge)
            out[f"update{i}/ridge{r}/F"], out[f"update{i}/ridge{r}/f"] = model.F, model.f
            out[f"update{i}/ridge{r}/cov"] = model.cov
            out[f"update{i}/ridge{r}/spread"] = np.asarray(model_spread_ratio(model, controller, X))
    return out


def main() -> None:
    rng = np.random.default_rng(20261214)
    cstep = cstep_inputs(rng)
    dynamics = dynamics_inputs(rng)
    arrays = {**{f"in/cstep/{k}": v for k, v in cstep.items()}, **{f"in/dynamics/{k}": v for k, v in dynamics.items()},
              **{f"out/cstep/{k}": v for k, v in cstep_outputs(cstep).items()},
              **{f"out/dynamics/{k}": v for k, v in dynamics_outputs(dynamics).items()}}
    np.savez_compressed(OUT, **arrays)
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e3:.0f} kB, {len(arrays)} arrays)")


if __name__ == "__main__":
    main()
