"""Distance penalties on a displacement d and their exact gradient and Hessian in d."""

from __future__ import annotations

import numpy as np

PENALTIES = ("l2_l1", "log")


def penalty_expansion(kind: str, d: np.ndarray, weights: np.ndarray, l1: float, l2: float,
                      alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value, gradient and Hessian of a penalty on displacements, batched over leading axes.

    With the weighted squared norm s = Σ_i w_i d_i²:

    * ``"l2_l1"``: p = 0.5·l2·s + l1·sqrt(alpha + s)  (the Berkeley "l1/l2" form;
      the sqrt term is a smooth l1 that keeps a pull near the target);
    * ``"log"``:   p = 0.5·l2·s + l1·log(alpha + s).

    The Hessians are exact (the l1 terms have a rank-one part, so they are not diagonal).

    Args:
        kind: one of ``PENALTIES``.
        d: displacements, (..., k), in the units of the state (metres for points).
        weights: per-coordinate weights w, (k,).
        l1, l2: weights of the two terms.
        alpha: smoothing constant, > 0.

    Returns:
        value (...), gradient (..., k), Hessian (..., k, k).
    """
    _check_kind(kind)
    k = d.shape[-1]
    wd = weights * d  # ∂s/∂d / 2
    s = np.einsum("...i,...i->...", wd, d)
    W = np.diag(weights)
    outer = np.einsum("...i,...j->...ij", wd, wd)
    value = 0.5 * l2 * s
    grad = l2 * wd
    hess = np.broadcast_to(l2 * W, d.shape[:-1] + (k, k)).copy()
    if kind == "l2_l1":
        r = np.sqrt(alpha + s)
        value = value + l1 * r
        grad = grad + l1 * wd / r[..., None]
        hess += l1 * (W / r[..., None, None] - outer / (r**3)[..., None, None])
    else:
        q = alpha + s
        value = value + l1 * np.log(q)
        grad = grad + 2.0 * l1 * wd / q[..., None]
        hess += l1 * (2.0 * W / q[..., None, None] - 4.0 * outer / (q**2)[..., None, None])
    return value, grad, hess


def penalty_value(kind: str, d: np.ndarray, weights: np.ndarray, l1: float, l2: float,
                  alpha: float) -> np.ndarray:
    """The value of :func:`penalty_expansion` alone (the same arithmetic, without the derivatives).

    Args:
        as :func:`penalty_expansion`.

    Returns:
        value (...).
    """
    _check_kind(kind)
    wd = weights * d
    s = np.einsum("...i,...i->...", wd, d)
    value = 0.5 * l2 * s
    if kind == "l2_l1":
        return value + l1 * np.sqrt(alpha + s)
    return value + l1 * np.log(alpha + s)


def _check_kind(kind: str) -> None:
    if kind not in PENALTIES:
        raise ValueError(f"penalty must be one of {list(PENALTIES)}, got {kind!r}")
