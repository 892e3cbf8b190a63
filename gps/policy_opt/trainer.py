"""The S-step: fit π_θ by precision-weighted regression onto the local controllers' actions.

For rows n (a sample at a time step t_n) with observation o_n, target mean μ_n
(the local controller's action mean at x_n), target precision P_n = Σ_n⁻¹ and
weight w_n ≥ 0, minimise

    L(θ) = Σ_n w_n (μ_θ(o_n) − μ_n)ᵀ P_n (μ_θ(o_n) − μ_n) / Σ_n w_n

by Adam on minibatches (for ``iterations`` steps, or until the loss on held-out rows stops
falling: :class:`SStepConvergence`), and set the policy's covariance at each step t to the
closed form Σ_t = (mean of P_n over the rows with t_n = t)⁻¹ — the minimiser
over Σ_t of the mean KL(π_t ‖ p_n) at that step. Rows with w_n = 0 are dropped
before training (they may even hold NaN targets).

A visuomotor network with a predictor (``NetworkConfig.predicted_dim``) also regresses its
estimate ŝ onto the true values s_n of the state slices it does not observe, in normalised
units, at the S-step's rows and at extra scenes (:class:`PredictionData`: images of the task's
objects placed at random, with their states), adding

    prediction_weight · (mean over rows of |ŝ_n − s_n|² + mean over scenes of |ŝ_m − s_m|²) / d_s

to L. The head acts on ŝ with its gradient stopped, so the action loss trains the head alone and
ŝ is trained by its regression alone: an estimator fitted on many placements of the objects,
rather than on the few training conditions, feeding a head that acts like a state policy.
Before the first S-step's action regression, ``pretrain_iterations`` steps fit ŝ alone.

Determinism: the minibatch order comes from a ``torch.Generator`` seeded with
(config.seed, iteration); no global RNG is read or written. The networks have
no dropout, so given the seed, the data and the starting weights, a CPU run is
bit-for-bit repeatable (CUDA kernels may not be).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from gps.checks import non_negative, positive, require
from gps.config import Config
from gps.policy_opt.normalization import CONSTANT_STD, ObservationNormalization
from gps.policy_opt.policy import GlobalPolicy, PolicyInputs, covariance_from_precisions


@dataclass(frozen=True)
class SStepConvergence(Config):
    """When an S-step stops before its ``iterations``: its loss on held-out rows no longer falls.

    A seeded fraction of the S-step's rows is kept out of its minibatches. Every ``check_every``
    gradient steps the loss on those rows (the action term, plus the estimate's term at the rows
    for a network with a predictor) is evaluated; the S-step stops once it has not fallen below
    ``(1 - min_improvement)`` times its best for ``patience`` checks in a row, and never before
    ``min_iterations``. The warm-started policy of a later iteration then takes the few steps it
    needs, and an S-step whose fit still improves runs on to ``iterations``.

    Args:
        holdout_fraction: the fraction of rows held out (at least one row; some always train).
        check_every: gradient steps between two checks.
        patience: checks in a row without improvement before it stops.
        min_improvement: the relative fall of the held-out loss that counts as improvement.
        min_iterations: gradient steps before the first stop is allowed.
    """

    holdout_fraction: float = 0.1
    check_every: int = 50
    patience: int = 2
    min_improvement: float = 0.01
    min_iterations: int = 100

    def __post_init__(self) -> None:
        super().__post_init__()
        require(0.0 < self.holdout_fraction < 1.0,
                f"SStepConvergence.holdout_fraction must lie in (0, 1), got {self.holdout_fraction}")
        for name in ("check_every", "patience"):
            positive(f"SStepConvergence.{name}", getattr(self, name))
        for name in ("min_improvement", "min_iterations"):
            non_negative(f"SStepConvergence.{name}", getattr(self, name))


@dataclass(frozen=True)
class SStepConfig(Config):
    """Optimisation settings of one S-step.

    Args:
        learning_rate: Adam step size.
        batch_size: rows per gradient step (all rows if fewer).
        iterations: gradient steps per S-step (the most it takes, with ``convergence``).
        weight_decay: L2 penalty on the weights (Adam's ``weight_decay``).
        seed: seeds the minibatch order.
        device: "cpu", or "cuda"/"cuda:N" — only when asked, and an error if
            CUDA is not available.
        refit_normalization: recompute the observation normalisation at every
            S-step; by default it is fitted once, at the first, so that later
            S-steps warm-start from weights that match it.
        num_threads: torch intra-op CPU threads during the S-step (restored
            afterwards); None leaves torch's setting. On a small machine shared
            with other processes, 1 can be many times faster than oversubscribing.
        prediction_weight: weight of the ŝ regression (networks with a predictor only).
        scene_batch_size: scenes per gradient step, besides the rows (with :class:`PredictionData` scenes).
        pretrain_iterations: gradient steps fitting ŝ alone before the first S-step's action regression.
        normalization_min_std: an observation dimension whose std over the S-step's rows is below
            this (in the state's own units) is only shifted, never scaled, so that a dimension
            that barely varies cannot give the untrained network (and so the policy's
            linearisation) gains of order 1/std. The default only catches constant dimensions; a
            larger floor also drops whatever signal the small variations carry.
        convergence: stop an S-step once its loss on held-out rows stops falling
            (:class:`SStepConvergence`); None takes ``iterations`` steps every time.
    """

    learning_rate: float = 1e-3
    batch_size: int = 64
    iterations: int = 2000
    weight_decay: float = 0.0
    seed: int = 0
    device: str = "cpu"
    refit_normalization: bool = False
    num_threads: int | None = None
    prediction_weight: float = 1.0
    scene_batch_size: int = 32
    pretrain_iterations: int = 0
    normalization_min_std: float = CONSTANT_STD
    convergence: SStepConvergence | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("learning_rate", "normalization_min_std", "batch_size", "scene_batch_size", "num_threads"):
            positive(f"SStepConfig.{name}", getattr(self, name))
        for name in ("weight_decay", "prediction_weight", "iterations", "seed", "pretrain_iterations"):
            non_negative(f"SStepConfig.{name}", getattr(self, name))
        require(self.device == "cpu" or self.device.split(":")[0] == "cuda",
                f"SStepConfig.device must be 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")


@dataclass(frozen=True)
class PredictionData:
    """What the predictor ŝ of a visuomotor network regresses onto.

    Args:
        rows: s_n, the true predicted slices at the S-step's rows, (num, d_s) (row order of the inputs).
        scene_inputs: observations of extra scenes (images and joint state), or None for none.
        scene_targets: s_m of those scenes, (num_scenes, d_s), or None.
    """

    rows: np.ndarray
    scene_inputs: PolicyInputs | None = None
    scene_targets: np.ndarray | None = None

    def __post_init__(self) -> None:
        rows = np.asarray(self.rows, dtype=np.float64)
        if rows.ndim != 2:
            raise ValueError(f"PredictionData.rows must be (num, d_s), got {rows.shape}")
        object.__setattr__(self, "rows", rows)
        if (self.scene_inputs is None) != (self.scene_targets is None):
            raise ValueError("PredictionData needs both scene_inputs and scene_targets, or neither")
        if self.scene_targets is not None:
            targets = np.asarray(self.scene_targets, dtype=np.float64)
            if targets.shape != (self.scene_inputs.num, rows.shape[1]):
                raise ValueError(f"PredictionData.scene_targets must be ({self.scene_inputs.num}, {rows.shape[1]}), "
                                 f"got {targets.shape}")
            if not np.all(np.isfinite(targets)):
                raise ValueError("PredictionData.scene_targets contain NaN or inf")
            object.__setattr__(self, "scene_targets", targets)


@dataclass(frozen=True)
class SStepResult:
    """What one S-step did.

    Args:
        loss_history: the minibatch loss at each gradient step taken, (steps,): ``iterations`` steps,
            or fewer where the convergence test stopped the S-step.
        final_loss: L(θ) over all rows with w > 0 after training (the action term).
        prediction_error: with a predictor, the RMS of ŝ − s over the rows after training, in
            normalised units (per dimension); None without one.
        num_rows: rows used (w > 0).
        seconds: wall time of the S-step.
        mean_actions: μ_θ(o) of the trained policy at every row, (num, dU) float64, bit for bit what
            ``GlobalPolicy.mean_actions`` would give (computed for ``final_loss``, in its batches,
            on the CPU); None where rows with w = 0 were dropped or the S-step ran on another device.
    """

    loss_history: np.ndarray
    final_loss: float
    num_rows: int
    seconds: float
    prediction_error: float | None = None
    mean_actions: np.ndarray | None = None


def resolve_device(name: str) -> torch.device:
    """``torch.device(name)``; ValueError if CUDA is asked for and not available."""
    if name != "cpu" and not torch.cuda.is_available():
        raise ValueError(
            f"S-step device {name!r} was requested but torch.cuda.is_available() is False "
            f"(torch {torch.__version__}); set device='cpu' or install a CUDA build of torch"
        )
    return torch.device(name)


def _weighted_quadratic(diff: torch.Tensor, precision: torch.Tensor) -> torch.Tensor:
    """dᵀ P d per row: diff (B, dU), precision (B, dU, dU) → (B,)."""
    return torch.einsum("bi,bij,bj->b", diff, precision, diff)


@dataclass(frozen=True)
class _DeviceRows:
    """The S-step's rows on its device: observations (num, d) float32, images (num, C, H, W) uint8 or
    None, target means (num, dU) and precisions (num, dU, dU) float32, and weights (num,) float32,
    scaled to mean 1."""

    obs: torch.Tensor
    images: torch.Tensor | None
    mean: torch.Tensor
    precision: torch.Tensor
    weight: torch.Tensor

    @classmethod
    def from_arrays(cls, inputs: PolicyInputs, target_mean: np.ndarray, target_precision: np.ndarray,
                    weights: np.ndarray, device: torch.device) -> _DeviceRows:
        return cls(
            obs=torch.as_tensor(inputs.obs, dtype=torch.float32, device=device),
            images=None if inputs.images is None else torch.as_tensor(inputs.images, device=device),
            mean=torch.as_tensor(target_mean, dtype=torch.float32, device=device),
            precision=torch.as_tensor(target_precision, dtype=torch.float32, device=device),
            # Weights scaled to mean 1, so the step size does not depend on their overall scale.
            weight=torch.as_tensor(weights / weights.mean(), dtype=torch.float32, device=device),
        )


class PolicyTrainer:
    """Runs S-steps: ``train(policy, inputs, target_mean, target_precision, time_steps, weights)``."""

    def __init__(self, config: SStepConfig = SStepConfig()) -> None:
        self.config = config
        self.device = resolve_device(config.device)

    def train(
        self,
        policy: GlobalPolicy,
        inputs: PolicyInputs,
        target_mean: np.ndarray,
        target_precision: np.ndarray,
        time_steps: np.ndarray,
        weights: np.ndarray | None = None,
        iteration: int = 0,
        prediction: PredictionData | None = None,
    ) -> SStepResult:
        """One S-step, updating ``policy`` in place (weights, Σ_t, and the normalisation if due).

        Args:
            policy: warm-started from its current weights; Adam starts afresh.
            inputs: observations of the num rows (obs (num, d), images (num, C, H, W) uint8).
            target_mean: μ_n, (num, dU).
            target_precision: P_n, (num, dU, dU), symmetric positive semi-definite.
            time_steps: t_n, (num,) ints in [0, policy.horizon); every step needs a row with w > 0.
            weights: w_n ≥ 0, (num,); None means all ones.
            iteration: the algorithm iteration, mixed into the minibatch seed.
            prediction: the predictor's targets; required exactly when the network has a predictor.
        """
        started = time.perf_counter()
        config, device = self.config, self.device
        num, inputs, target_mean, target_precision, time_steps, weights, predicted_rows = self._checked_rows(
            policy, inputs, target_mean, target_precision, time_steps, weights, prediction)
        first = not policy.normalization_fitted
        self._fit_statistics(policy, inputs, target_precision, time_steps, prediction, predicted_rows, first)
        tensors = _DeviceRows.from_arrays(inputs, target_mean, target_precision, weights, device)

        rows = inputs.num
        seed = int(np.random.SeedSequence([config.seed, int(iteration)]).generate_state(1)[0])
        generator = torch.Generator(device="cpu").manual_seed(seed)
        predictor = self._predictor(policy, tensors, predicted_rows, prediction, iteration)
        model = policy.model
        previous_threads = torch.get_num_threads()
        if config.num_threads is not None:
            torch.set_num_threads(config.num_threads)
        model.to(device).train()
        try:
            optimizer = torch.optim.Adam(
                model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
            )
            stopping = None if config.convergence is None else _ConvergenceTest.split(
                rows, config.convergence, stream_seed=[config.seed, int(iteration), 2])
            training_rows = None if stopping is None else stopping.training_rows
            batch_rows = rows if training_rows is None else len(training_rows)
            batches = _Minibatches(batch_rows, min(config.batch_size, batch_rows), generator, training_rows)
            loss_history = self._descend(policy, optimizer, batches, predictor, first, tensors, stopping)
            final_loss, mean_actions, prediction_error = self._full_loss(policy, tensors, predictor)
            if rows != num or device.type != "cpu":
                mean_actions = None
        finally:
            model.to("cpu").eval()
            torch.set_num_threads(previous_threads)
        return SStepResult(loss_history=loss_history, final_loss=final_loss, num_rows=rows,
                           seconds=time.perf_counter() - started, prediction_error=prediction_error,
                           mean_actions=mean_actions)

    def _checked_rows(self, policy: GlobalPolicy, inputs: PolicyInputs, target_mean: np.ndarray,
                      target_precision: np.ndarray, time_steps: np.ndarray, weights: np.ndarray | None,
                      prediction: PredictionData | None) -> tuple:
        """The arguments of :meth:`train` checked, as float64 arrays, and the rows with w > 0 of each:
        (num, inputs, target_mean, target_precision, time_steps, weights, predicted_rows), num the rows
        given; ValueError for a wrong shape, an all-zero weight or a non-finite value in a kept row."""
        policy.check_inputs(inputs)
        num, action_dim = inputs.num, policy.action_dim
        target_mean = np.asarray(target_mean, dtype=np.float64)
        target_precision = np.asarray(target_precision, dtype=np.float64)
        time_steps = np.asarray(time_steps)
        weights = np.ones(num) if weights is None else np.asarray(weights, dtype=np.float64)
        if target_mean.shape != (num, action_dim):
            raise ValueError(f"target_mean must be ({num}, {action_dim}), got {target_mean.shape}")
        if target_precision.shape != (num, action_dim, action_dim):
            raise ValueError(f"target_precision must be ({num}, {action_dim}, {action_dim}), got {target_precision.shape}")
        if time_steps.shape != (num,) or not np.issubdtype(time_steps.dtype, np.integer):
            raise ValueError(f"time_steps must be ({num},) ints, got {time_steps.dtype} {time_steps.shape}")
        if weights.shape != (num,) or not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise ValueError(f"weights must be ({num},), finite and non-negative")
        network = policy.model.network
        predicted_dim = getattr(network, "predicted_dim", 0)
        if (prediction is not None) != (predicted_dim > 0):
            raise ValueError("prediction targets are needed exactly when the network has a predictor "
                             f"(its predicted_dim is {predicted_dim})")
        if prediction is not None and prediction.rows.shape != (num, predicted_dim):
            raise ValueError(f"prediction rows must be ({num}, {predicted_dim}), got {prediction.rows.shape}")
        kept = weights > 0
        if not np.any(kept):
            raise ValueError("every S-step weight is zero: there is nothing to fit")
        inputs, target_mean, target_precision, time_steps, weights = (
            inputs.select(kept), target_mean[kept], target_precision[kept], time_steps[kept], weights[kept]
        )
        if not (np.all(np.isfinite(target_mean)) and np.all(np.isfinite(target_precision))):
            raise ValueError("S-step targets or precisions contain NaN or inf in rows with weight > 0")
        if not np.all(np.isfinite(inputs.obs)):
            raise ValueError("S-step observations contain NaN or inf in rows with weight > 0")
        predicted_rows = None if prediction is None else prediction.rows[kept]
        if predicted_rows is not None and not np.all(np.isfinite(predicted_rows)):
            raise ValueError("prediction targets contain NaN or inf in rows with weight > 0")
        return num, inputs, target_mean, target_precision, time_steps, weights, predicted_rows

    def _fit_statistics(self, policy: GlobalPolicy, inputs: PolicyInputs, target_precision: np.ndarray,
                        time_steps: np.ndarray, prediction: PredictionData | None, predicted_rows: np.ndarray | None,
                        first: bool) -> None:
        """Set the policy's per-step covariance Σ_t from the rows' precisions and, at the first S-step or
        with ``refit_normalization``, its observation normalisation (and the predictor's target scale)."""
        config, network = self.config, policy.model.network
        covariance = covariance_from_precisions(target_precision, time_steps, policy.horizon)
        if config.refit_normalization or first:
            policy.set_normalization(ObservationNormalization.from_data(inputs.obs, config.normalization_min_std))
            if prediction is not None:
                pool = predicted_rows if prediction.scene_targets is None else np.concatenate(
                    (predicted_rows, prediction.scene_targets))
                scale = ObservationNormalization.from_data(pool)
                with torch.no_grad():
                    network.predicted_mean.copy_(torch.from_numpy(scale.mean))
                    network.predicted_std.copy_(torch.from_numpy(scale.std))
        policy.set_covariance(covariance)

    def _predictor(self, policy: GlobalPolicy, tensors: _DeviceRows, predicted_rows: np.ndarray | None,
                   prediction: PredictionData | None, iteration: int) -> _PredictionLoss | None:
        """The ŝ regression of a network with a predictor, its scenes' order seeded with (seed, iteration,
        1); None without one."""
        if prediction is None:
            return None
        scene_seed = int(np.random.SeedSequence([self.config.seed, int(iteration), 1]).generate_state(1)[0])
        return _PredictionLoss(policy, tensors.obs, tensors.images, predicted_rows, prediction, self.config,
                               self.device, scene_seed)

    def _descend(self, policy: GlobalPolicy, optimizer: torch.optim.Optimizer, batches: _Minibatches,
                 predictor: _PredictionLoss | None, first: bool, tensors: _DeviceRows,
                 stopping: _ConvergenceTest | None = None) -> np.ndarray:
        """Adam's steps: at the first S-step of a network with a predictor ``pretrain_iterations`` on ŝ
        alone, then ``iterations`` on the whole loss, or fewer where ``stopping`` finds the held-out
        loss no longer falling. Returns the action loss of each step taken, (steps,)."""
        config, device = self.config, self.device
        mean_t, precision_t, weight_t = tensors.mean, tensors.precision, tensors.weight
        # Kept on the device and read once at the end: a per-step .item() would sync a GPU.
        losses = torch.empty(config.iterations, dtype=torch.float32, device=device)
        if predictor is not None and first:
            for _ in range(config.pretrain_iterations):
                loss = predictor.loss(batches.next(device))
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
        for step in range(config.iterations):
            batch = batches.next(device)
            predicted, estimate = _rows_forward(policy, predictor, tensors, batch)
            extra = 0.0 if predictor is None else predictor.loss(batch, estimate)
            quadratic = _weighted_quadratic(predicted - mean_t[batch], precision_t[batch])
            loss = (weight_t[batch] * quadratic).mean()
            optimizer.zero_grad(set_to_none=True)
            (loss + extra).backward()
            optimizer.step()
            losses[step] = loss.detach()
            if stopping is not None and stopping.converged(step + 1, lambda: self._held_out_loss(
                    policy, predictor, tensors, stopping.check_rows.to(device))):
                return losses[: step + 1].cpu().numpy().astype(np.float64)
        return losses.cpu().numpy().astype(np.float64)

    @staticmethod
    def _held_out_loss(policy: GlobalPolicy, predictor: _PredictionLoss | None, tensors: _DeviceRows,
                       rows: torch.Tensor) -> float:
        """The S-step's loss at ``rows`` (the action term, and the estimate's term at those rows), no
        gradient."""
        with torch.no_grad():
            predicted, estimate = _rows_forward(policy, predictor, tensors, rows)
            extra = 0.0 if predictor is None else float(predictor.row_loss(rows, estimate))
            quadratic = _weighted_quadratic(predicted - tensors.mean[rows], tensors.precision[rows])
            return float((tensors.weight[rows] * quadratic).mean()) + extra

    @staticmethod
    def _full_loss(policy: GlobalPolicy, tensors: _DeviceRows, predictor: _PredictionLoss | None,
                   batch_size: int = 1024) -> tuple[float, np.ndarray, float | None]:
        """After training, in one pass over all rows (in the batches of ``GlobalPolicy.mean_actions``):
        L(θ) (weights already scaled to mean 1), μ_θ at the rows, (num, dU) float64, and with a
        predictor the RMS of ŝ − s over the rows and dimensions in normalised units (None without)."""
        policy.model.eval()
        total, squared_error = 0.0, 0.0
        num = tensors.obs.shape[0]
        means = np.empty((num, tensors.mean.shape[1]), dtype=np.float64)
        with torch.inference_mode():
            for start in range(0, num, batch_size):  # batches bound memory for images
                rows = slice(start, start + batch_size)
                predicted, estimate = _rows_forward(policy, predictor, tensors, rows)
                if predictor is not None:
                    squared_error += float(((estimate - predictor.target[rows]) ** 2).sum())
                quadratic = _weighted_quadratic(predicted - tensors.mean[rows], tensors.precision[rows])
                total += float((tensors.weight[rows] * quadratic).sum())
                means[rows] = predicted.cpu().numpy()
        rms = None if predictor is None else math.sqrt(squared_error / predictor.target.numel())
        return total / num, means, rms


def _rows_forward(policy: GlobalPolicy, predictor: _PredictionLoss | None, tensors: _DeviceRows,
                  rows: torch.Tensor | slice) -> tuple[torch.Tensor, torch.Tensor | None]:
    """μ_θ at ``rows`` of the S-step, (B, dU), and with a predictor ŝ there, (B, d_s) (None without)."""
    if predictor is None:
        return policy.forward_tensors(tensors.obs[rows], None if tensors.images is None else tensors.images[rows]), None
    return predictor.forward(rows)


class _Minibatches:
    """Row indices for successive gradient steps: epochs of a seeded permutation, short tails skipped.

    ``indices`` (rows,) maps the permuted positions to the row indices drawn (the training rows of
    a held-out split); None draws 0..rows-1 themselves."""

    def __init__(self, rows: int, batch_size: int, generator: torch.Generator,
                 indices: torch.Tensor | None = None) -> None:
        self.rows, self.batch_size, self.generator, self.indices = rows, batch_size, generator, indices
        self.order = self._permutation()
        self.position = 0

    def _permutation(self) -> torch.Tensor:
        order = torch.randperm(self.rows, generator=self.generator)
        return order if self.indices is None else self.indices[order]

    def next(self, device: torch.device) -> torch.Tensor:
        if self.position + self.batch_size > self.rows:  # new epoch; the short tail of the last one is skipped
            self.order = self._permutation()
            self.position = 0
        batch = self.order[self.position : self.position + self.batch_size].to(device)
        self.position += self.batch_size
        return batch


class _ConvergenceTest:
    """The held-out split of an S-step's rows and its stopping rule (:class:`SStepConvergence`).

    Args:
        training_rows: the rows the minibatches draw, (num_train,) int64.
        check_rows: the held-out rows evaluated at each check, (num_check,) int64.
        config: the rule.
    """

    def __init__(self, training_rows: torch.Tensor, check_rows: torch.Tensor, config: SStepConvergence) -> None:
        self.training_rows, self.check_rows, self.config = training_rows, check_rows, config
        self.best = math.inf
        self.stale_checks = 0
        self.history: list[tuple[int, float]] = []

    @classmethod
    def split(cls, rows: int, config: SStepConvergence, stream_seed: list[int]) -> _ConvergenceTest:
        """Hold out ``holdout_fraction`` of ``rows`` (at least one; at least one left to train), drawn by
        a generator seeded with ``stream_seed``."""
        if rows < 2:
            raise ValueError(f"an S-step with a convergence test needs at least 2 rows, got {rows}")
        seed = int(np.random.SeedSequence(stream_seed).generate_state(1)[0])
        order = torch.randperm(rows, generator=torch.Generator(device="cpu").manual_seed(seed))
        held_out = min(max(1, round(config.holdout_fraction * rows)), rows - 1)
        return cls(torch.sort(order[held_out:]).values, torch.sort(order[:held_out]).values, config)

    def converged(self, steps: int, held_out_loss: Callable[[], float]) -> bool:
        """After ``steps`` gradient steps: True when the S-step should stop. ``held_out_loss`` is called
        only at a check."""
        config = self.config
        if steps % config.check_every:
            return False
        loss = held_out_loss()
        self.history.append((steps, loss))
        if loss < (1.0 - config.min_improvement) * self.best:
            self.best, self.stale_checks = loss, 0
        else:
            self.best = min(self.best, loss)
            self.stale_checks += 1
        return steps >= config.min_iterations and self.stale_checks >= config.patience


class _PredictionLoss:
    """The ŝ regression of a network with a predictor: at the rows, and at a minibatch of scenes.

    Targets are normalised with the network's ``predicted_mean``/``predicted_std``; the loss is
    ``prediction_weight / d_s`` times the summed squared error, averaged over each minibatch.
    """

    def __init__(self, policy: GlobalPolicy, obs: torch.Tensor, images: torch.Tensor, predicted_rows: np.ndarray,
                 prediction: PredictionData, config: SStepConfig, device: torch.device, seed: int) -> None:
        self.model, self.network = policy.model, policy.model.network
        self.obs, self.images, self.device = obs, images, device
        mean = self.network.predicted_mean.cpu().numpy().astype(np.float64)
        std = self.network.predicted_std.cpu().numpy().astype(np.float64)
        self.weight = config.prediction_weight / predicted_rows.shape[1]
        self.target = torch.as_tensor((predicted_rows - mean) / std, dtype=torch.float32, device=device)
        self.scenes = None
        if prediction.scene_inputs is not None:
            scene = prediction.scene_inputs
            self.scene_obs = torch.as_tensor(scene.obs, dtype=torch.float32, device=device)
            self.scene_images = torch.as_tensor(scene.images, device=device)
            self.scene_target = torch.as_tensor((prediction.scene_targets - mean) / std, dtype=torch.float32,
                                                device=device)
            generator = torch.Generator(device="cpu").manual_seed(seed)
            self.scenes = _Minibatches(scene.num, min(config.scene_batch_size, scene.num), generator)

    def forward(self, batch: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(action means (B, dU), ŝ (B, d_s)) at rows ``batch``."""
        return self.network.forward_with_prediction(self.images[batch], self.model.normalize(self.obs[batch]))

    def loss(self, batch: torch.Tensor, estimate: torch.Tensor | None = None) -> torch.Tensor:
        """The weighted ŝ regression at rows ``batch`` (``estimate``: ŝ there, or None to compute it)
        plus, with scenes, at the next minibatch of scenes."""
        if estimate is None:
            estimate = self.network.predict(self.images[batch], self.model.normalize(self.obs[batch]))
        total = ((estimate - self.target[batch]) ** 2).sum(dim=1).mean()
        if self.scenes is not None:
            scenes = self.scenes.next(self.device)
            scene_estimate = self.network.predict(self.scene_images[scenes], self.model.normalize(self.scene_obs[scenes]))
            total = total + ((scene_estimate - self.scene_target[scenes]) ** 2).sum(dim=1).mean()
        return self.weight * total

    def row_loss(self, batch: torch.Tensor, estimate: torch.Tensor) -> torch.Tensor:
        """The weighted ŝ regression at rows ``batch`` alone (no scenes), ``estimate`` ŝ there."""
        return self.weight * ((estimate - self.target[batch]) ** 2).sum(dim=1).mean()
