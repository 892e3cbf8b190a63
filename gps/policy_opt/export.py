"""Exported global policies: μ_θ with its normalisation, as a file that runs without this package.

Three formats (:data:`EXPORT_FORMATS`), each a function of the same inputs — ``obs`` (B, dO) float32
for a state policy, ``image`` (B, C, H, W) uint8 and ``state`` (B, dS) float32 for a visuomotor
one — to the mean action ``action`` (B, dU) float32, any batch size B ≥ 1:

* ``torchscript``: ``torch.jit.load(path)`` (:meth:`GlobalPolicy.export_torchscript`);
* ``onnx``: torch's exporter (``torch.onnx.export(..., dynamo=True)``), for onnxruntime or any ONNX
  runtime; the inputs and output carry the names above;
* ``torch-export``: a ``torch.export`` program, ``torch.export.load(path).module()``.

Every file carries :meth:`GlobalPolicy.export_metadata` (shapes, horizon, Σ_t): ONNX as the model
metadata property ``gps_policy``, the torch formats as the extra file ``gps_policy.json``. The ONNX
and torch.export files are run on a random batch before they are written (onnxruntime, and
``torch.export.load``), and refused unless they match the policy to :data:`TOLERANCE`.
"""

from __future__ import annotations

import contextlib
import io
import logging
import re
import warnings
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterator, Mapping

import numpy as np
import torch

from gps.io import atomic_write_bytes
from gps.policy_opt.policy import GlobalPolicy, PolicyInputs

EXPORT_FORMATS = ("torchscript", "onnx", "torch-export")
#: The file each format is written to in a run folder by default.
DEFAULT_FILES = MappingProxyType({"torchscript": "policy_torchscript.pt", "onnx": "policy.onnx",
                                  "torch-export": "policy.pt2"})
#: The metadata's key: an ONNX metadata property, and (with ``.json``) the torch formats' extra file.
METADATA_KEY = "gps_policy"
#: |exported − policy| ≤ TOLERANCE · (1 + |policy|) on the check batch, element-wise (N·m for torques).
TOLERANCE = 1e-5
_CHECK_BATCH = 8
_ONNX_PACKAGES = "onnx, onnxruntime and onnxscript (pip install -e '.[export]')"


class ExportError(RuntimeError):
    """An exported file does not reproduce the policy (or the exporter failed); nothing was written."""


def input_names(policy: GlobalPolicy) -> tuple[str, ...]:
    """The exported function's inputs, in order: ``("obs",)`` or ``("image", "state")``."""
    return ("image", "state") if policy.uses_images else ("obs",)


def check_inputs(policy: GlobalPolicy, num: int = _CHECK_BATCH, seed: int = 0) -> PolicyInputs:
    """A random batch at the scale of the policy's data: vectors mean + std · N(0, 1) of its
    normalisation, (num, d); images uniform uint8, (num, C, H, W)."""
    rng = np.random.default_rng(seed)
    normalization = policy.normalization
    obs = normalization.mean + normalization.std * rng.standard_normal((num, policy.obs_dim))
    images = None
    if policy.uses_images:
        images = rng.integers(0, 256, size=(num, *policy.image_shape), dtype=np.uint8)
    return PolicyInputs(obs.astype(np.float32), images)


def _arguments(policy: GlobalPolicy, inputs: PolicyInputs) -> tuple[torch.Tensor, ...]:
    obs = torch.as_tensor(inputs.obs, dtype=torch.float32)
    return (torch.from_numpy(inputs.images), obs) if policy.uses_images else (obs,)


def _dynamic_batch(policy: GlobalPolicy) -> dict:
    batch = torch.export.Dim("batch")
    return {name: {0: batch} for name in input_names(policy)}


def _first_line(error: Exception) -> str:
    """The exporters' messages run to pages (the ONNX one names its cause under "## Exception
    summary"); the command line reports one line, without terminal colours."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(error))
    _, summary, cause = text.partition("## Exception summary")
    lines = [line.strip() for line in (cause if summary else text).splitlines() if line.strip()]
    return lines[0] if lines else type(error).__name__


@contextlib.contextmanager
def _quiet_exporter() -> Iterator[None]:
    """Keep torch's exporters from talking: their warnings (deprecations inside torch, shape-naming
    notes), log records (every torchvision operator the ONNX registry misses) and the graphs they
    print when a capture fails. The numerical check after each export is what counts."""
    logger = logging.getLogger("torch")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()), \
                contextlib.redirect_stderr(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def _check(policy: GlobalPolicy, inputs: PolicyInputs, actions: np.ndarray, what: str) -> float:
    """The largest |exported − policy| on ``inputs``; ExportError beyond :data:`TOLERANCE`."""
    expected = policy.mean_actions(inputs)
    actions = np.asarray(actions, dtype=np.float64)
    if actions.shape != expected.shape:
        raise ExportError(f"the {what} export returns shape {actions.shape}, the policy {expected.shape}")
    error = np.abs(actions - expected)
    if not (error <= TOLERANCE * (1.0 + np.abs(expected))).all():
        raise ExportError(f"the {what} export differs from the policy by up to {error.max():.3g} "
                          f"(tolerance {TOLERANCE:g}); nothing was written")
    return float(error.max())


def onnx_bytes(policy: GlobalPolicy, metadata: Mapping[str, Any] | None = None) -> tuple[bytes, float]:
    """μ_θ as an ONNX model, checked in onnxruntime: (the serialised model, its largest deviation).

    Raises:
        ImportError: onnx, onnxruntime or onnxscript is not installed (the message says how to).
        ExportError: the export fails or does not reproduce the policy.
    """
    try:
        import onnx  # noqa: F401  (torch's exporter needs it and onnxscript)
        import onnxruntime
        import onnxscript  # noqa: F401
    except ImportError as error:
        raise ImportError(f"ONNX export needs {_ONNX_PACKAGES}; {error.name} is missing") from None
    model = policy.model.cpu().eval()
    inputs = check_inputs(policy)
    try:
        with _quiet_exporter():
            program = torch.onnx.export(model, _arguments(policy, inputs), None, input_names=list(input_names(policy)),
                                        output_names=["action"], dynamic_shapes=_dynamic_batch(policy),
                                        dynamo=True, verbose=False)
    except Exception as error:  # the exporter raises its own error types
        raise ExportError(f"torch.onnx.export failed: {_first_line(error)}") from None
    program.model.metadata_props[METADATA_KEY] = policy.export_metadata(metadata)
    data = program.model_proto.SerializeToString()
    session = onnxruntime.InferenceSession(data, providers=["CPUExecutionProvider"])
    feeds = dict(zip(input_names(policy), (a.numpy() for a in _arguments(policy, inputs))))
    return data, _check(policy, inputs, session.run(["action"], feeds)[0], "ONNX")


def torch_export_bytes(policy: GlobalPolicy, metadata: Mapping[str, Any] | None = None) -> tuple[bytes, float]:
    """μ_θ as a ``torch.export`` program (``.pt2``), checked after a reload: (the file's bytes, its
    largest deviation).

    Raises:
        ExportError: the export fails or does not reproduce the policy.
    """
    model = policy.model.cpu().eval()
    inputs = check_inputs(policy)
    arguments = _arguments(policy, inputs)
    try:
        with _quiet_exporter():
            program = torch.export.export(model, arguments, dynamic_shapes=_dynamic_batch(policy))
            buffer = io.BytesIO()
            torch.export.save(program, buffer, extra_files={f"{METADATA_KEY}.json": policy.export_metadata(metadata)})
    except Exception as error:  # torch.export raises its own error types
        raise ExportError(f"torch.export failed: {_first_line(error)}") from None
    data = buffer.getvalue()
    with torch.inference_mode():
        reloaded = torch.export.load(io.BytesIO(data)).module()
        actions = reloaded(*arguments).numpy()
    return data, _check(policy, inputs, actions, "torch.export")


def export_policy(policy: GlobalPolicy, path: str | Path, format: str = "torchscript",
                  metadata: Mapping[str, Any] | None = None) -> Path:
    """Write μ_θ (normalisation included) to ``path`` in ``format`` (one of :data:`EXPORT_FORMATS`),
    with ``metadata`` added to the file's JSON metadata.

    Raises:
        ValueError: an unknown format.
        ImportError: the format's packages are missing (ONNX).
        ExportError: the exported function does not reproduce the policy; nothing was written.
        OSError: the file cannot be written.
    """
    path = Path(path)
    if format == "torchscript":
        policy.export_torchscript(path, metadata)
        return path
    if format == "onnx":
        data, _ = onnx_bytes(policy, metadata)
    elif format == "torch-export":
        data, _ = torch_export_bytes(policy, metadata)
    else:
        raise ValueError(f"export format must be one of {', '.join(EXPORT_FORMATS)}; got {format!r}")
    atomic_write_bytes(path, data)
    return path
