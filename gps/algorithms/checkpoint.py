"""Flattening algorithm state into named arrays for ``.npz`` checkpoints, and back, strictly."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from gps.controllers.linear_gaussian import LinearGaussianController
from gps.costs.base import QuadraticCost
from gps.dynamics.linear_gaussian import LinearGaussianDynamics
from gps.dynamics.prior import DynamicsPrior
from gps.errors import UserError
from gps.io import atomic_save_npz, atomic_write_json, load_json, load_npz

STATE_ARRAYS = "state.npz"
STATE_META = "state.json"
#: The layout of ``state.npz``/``state.json``; a checkpoint of another layout is refused, not guessed at.
#: 2: the local controllers' arrays under ``local/`` (:mod:`gps.algorithms.local_controllers`).
CHECKPOINT_FORMAT = 2


def write_state(folder: Path, algorithm: str, arrays: Mapping[str, np.ndarray], meta: dict) -> None:
    """Write an algorithm state as ``state.npz`` (plain arrays) and ``state.json`` into ``folder``,
    the metadata stamped with the checkpoint format and the algorithm's name."""
    atomic_save_npz(folder / STATE_ARRAYS, arrays)
    atomic_write_json(folder / STATE_META, {"format": CHECKPOINT_FORMAT, "algorithm": algorithm, **meta})


def read_state(folder: Path, algorithm: str) -> tuple[dict[str, np.ndarray], dict]:
    """Read what :func:`write_state` wrote for ``algorithm``; a missing or corrupt file, another
    format or another algorithm's checkpoint is a ``UserError``."""
    meta = load_json(folder / STATE_META, "checkpoint metadata")
    if not isinstance(meta, dict):
        raise UserError(f"checkpoint metadata {folder / STATE_META} is not a JSON object")
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"checkpoint {folder} has format {meta.get('format', 1)!r}, this version of gps reads "
                        f"format {CHECKPOINT_FORMAT} only; start a new run")
    if meta.get("algorithm") != algorithm:
        raise UserError(f"checkpoint is from algorithm {meta.get('algorithm')!r}, not {algorithm!r}")
    return load_npz(folder / STATE_ARRAYS), meta


def stored_array(arrays: Mapping[str, np.ndarray], key: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """The array ``key``, checked to exist, be finite numbers and (optionally) have ``shape``."""
    if key not in arrays:
        raise UserError(f"checkpoint is missing array {key!r}")
    value = np.asarray(arrays[key])
    if shape is not None and value.shape != tuple(shape):
        raise UserError(f"checkpoint array {key!r} has shape {value.shape}, expected {tuple(shape)} for this task")
    if value.dtype.kind == "f" and not np.isfinite(value).all():
        raise UserError(f"checkpoint array {key!r} contains NaN or inf")
    return value


def _sub(arrays: Mapping[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    return {key[len(prefix):]: value for key, value in arrays.items() if key.startswith(prefix)}


def controllers_to_arrays(controllers: Sequence[LinearGaussianController], prefix: str) -> dict[str, np.ndarray]:
    out = {}
    for m, controller in enumerate(controllers):
        out.update(controller.to_arrays(f"{prefix}/{m}/"))
    return out


def controllers_from_arrays(arrays, prefix: str, count: int, shape: tuple[int, int, int]):
    T, dU, dX = shape
    controllers = []
    for m in range(count):
        p = f"{prefix}/{m}/"
        K = stored_array(arrays, p + "K", (T, dU, dX))
        k = stored_array(arrays, p + "k", (T, dU))
        cov = stored_array(arrays, p + "cov", (T, dU, dU))
        try:
            controllers.append(LinearGaussianController.from_covariance(K, k, cov))
        except np.linalg.LinAlgError:
            raise UserError(f"checkpoint controller {m} has a covariance that is not positive definite") from None
    return tuple(controllers)


def values_to_arrays(values: Sequence, prefix: str) -> dict[str, np.ndarray]:
    """The arrays of values that write themselves (``to_arrays(prefix)``: dynamics, priors), value m under
    ``prefix/m/``."""
    out = {}
    for m, value in enumerate(values):
        out.update(value.to_arrays(f"{prefix}/{m}/"))
    return out


#: one condition's fitted dynamics each
dynamics_to_arrays = values_to_arrays


def dynamics_from_arrays(arrays, prefix: str, count: int) -> tuple[LinearGaussianDynamics, ...]:
    out = []
    for m in range(count):
        p = f"{prefix}/{m}/"
        for name in ("F", "f", "cov", "x0_mean", "x0_cov"):
            stored_array(arrays, p + name)
        try:
            out.append(LinearGaussianDynamics.from_arrays(arrays, p))
        except ValueError as error:
            raise UserError(f"checkpoint dynamics {m}: {error}") from None
    return tuple(out)


def quadratic_costs_to_arrays(costs: Sequence[QuadraticCost], prefix: str) -> dict[str, np.ndarray]:
    out = {}
    for m, cost in enumerate(costs):
        out.update({f"{prefix}/{m}/C": cost.C, f"{prefix}/{m}/c": cost.c, f"{prefix}/{m}/const": cost.const})
    return out


def quadratic_costs_from_arrays(arrays, prefix: str, count: int) -> tuple[QuadraticCost, ...]:
    return tuple(QuadraticCost(C=stored_array(arrays, f"{prefix}/{m}/C"), c=stored_array(arrays, f"{prefix}/{m}/c"),
                               const=stored_array(arrays, f"{prefix}/{m}/const")) for m in range(count))


#: one dynamics prior each (per condition, or one shared)
priors_to_arrays = values_to_arrays


def priors_from_arrays(arrays, prefix: str, count: int) -> tuple[DynamicsPrior, ...]:
    priors = []
    for m in range(count):
        p = f"{prefix}/{m}/"
        try:
            prior = DynamicsPrior.from_arrays(arrays, p)
        except (KeyError, ValueError, TypeError) as error:
            raise UserError(f"checkpoint dynamics prior {m} is malformed ({error})") from None
        priors.append(prior)
    return tuple(priors)
