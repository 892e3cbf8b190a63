"""A visuomotor policy that estimates unobserved state from its image (``predicted_state``): the
estimate's regression, its stopped gradient into the head, its targets and its checkpoints."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gps.algorithms.global_policy import GlobalPolicyConfig
from gps.policy_opt import GlobalPolicy, NetworkConfig, PolicyInputs, PolicyTrainer, SStepConfig
from gps.policy_opt.trainer import PredictionData

SIZE, STATE_DIM, ACTION_DIM, HORIZON = 16, 2, 2, 4
NETWORK = NetworkConfig(kind="visuomotor", conv_channels=(8, 8), first_stride=1, num_kp=4, hidden=(32,),
                        predicted_dim=2)


def dot_images(positions: np.ndarray) -> np.ndarray:
    """Black (3, SIZE, SIZE) uint8 images with a white 2×2 dot at each (column, row), (n, 3, SIZE, SIZE)."""
    images = np.zeros((len(positions), 3, SIZE, SIZE), dtype=np.uint8)
    for image, (column, row) in zip(images, positions.astype(int)):
        image[:, row:row + 2, column:column + 2] = 255
    return images


def rows_at(positions: np.ndarray, rng: np.random.Generator) -> tuple[PolicyInputs, np.ndarray]:
    """Inputs whose image shows the dot at ``positions`` and the dot's position in pixels, (n, 2)."""
    return PolicyInputs(rng.normal(size=(len(positions), STATE_DIM)), dot_images(positions)), positions.astype(float)


def policy(seed: int = 0) -> GlobalPolicy:
    return GlobalPolicy(NETWORK, STATE_DIM, ACTION_DIM, HORIZON, image_shape=(3, SIZE, SIZE), seed=seed)


def train(model: GlobalPolicy, inputs: PolicyInputs, prediction: PredictionData, **config) -> None:
    n = inputs.num
    settings = dict(learning_rate=3e-3, batch_size=32, iterations=400, seed=0, scene_batch_size=32)
    settings.update(config)
    PolicyTrainer(SStepConfig(**settings)).train(
        model, inputs, np.zeros((n, ACTION_DIM)), np.broadcast_to(np.eye(ACTION_DIM), (n, ACTION_DIM, ACTION_DIM)),
        np.arange(n) % HORIZON, prediction=prediction)


def estimate(model: GlobalPolicy, inputs: PolicyInputs) -> np.ndarray:
    """ŝ in the targets' units, (n, 2)."""
    network, normalize = model.model.network, model.model.normalize
    with torch.no_grad():
        normalised = network.predict(torch.as_tensor(inputs.images), normalize(torch.as_tensor(inputs.obs).float()))
        return (normalised * network.predicted_std + network.predicted_mean).numpy()


def test_scenes_teach_the_estimate_positions_the_rows_never_showed():
    """Rows show the dot at 4 places only; with 200 scenes of it anywhere, the estimate of where it is
    generalises to new places, and without them it does not."""
    rng = np.random.default_rng(0)
    corners = np.array([[3, 3], [11, 3], [3, 11], [11, 11]])
    inputs, targets = rows_at(np.repeat(corners, 16, axis=0), rng)
    scene_inputs, scene_targets = rows_at(rng.integers(1, SIZE - 2, size=(200, 2)), rng)
    held_out_inputs, held_out = rows_at(rng.integers(4, SIZE - 5, size=(50, 2)), rng)
    errors = {}
    for name, prediction in (("rows", PredictionData(targets)),
                             ("scenes", PredictionData(targets, scene_inputs, scene_targets))):
        model = policy()
        train(model, inputs, prediction)
        errors[name] = np.sqrt(np.mean((estimate(model, held_out_inputs) - held_out) ** 2))
    assert errors["scenes"] < 1.0, errors  # pixels
    assert errors["scenes"] < 0.5 * errors["rows"], errors


def test_the_action_loss_trains_the_head_and_never_the_estimate():
    rng = np.random.default_rng(1)
    inputs, targets = rows_at(rng.integers(1, SIZE - 2, size=(64, 2)), rng)
    model = policy()
    before = {name: value.clone() for name, value in model.model.network.named_parameters()}
    n = inputs.num
    PolicyTrainer(SStepConfig(learning_rate=3e-3, batch_size=32, iterations=20, prediction_weight=0.0)).train(
        model, inputs, rng.normal(size=(n, ACTION_DIM)),
        np.broadcast_to(np.eye(ACTION_DIM), (n, ACTION_DIM, ACTION_DIM)), np.arange(n) % HORIZON,
        prediction=PredictionData(targets))
    changed = {name for name, value in model.model.network.named_parameters() if not torch.equal(value, before[name])}
    assert changed and all(name.startswith("head.") for name in changed), changed


def test_pretraining_fits_the_estimate_before_the_first_sstep():
    rng = np.random.default_rng(2)
    inputs, targets = rows_at(rng.integers(1, SIZE - 2, size=(64, 2)), rng)
    errors = []
    for pretrain in (0, 300):
        model = policy()
        train(model, inputs, PredictionData(targets), iterations=1, pretrain_iterations=pretrain)
        errors.append(np.sqrt(np.mean((estimate(model, inputs) - targets) ** 2)))
    assert errors[1] < 0.5 * errors[0], errors


def test_prediction_targets_come_exactly_with_a_predictor_and_fit_the_rows():
    rng = np.random.default_rng(3)
    inputs, targets = rows_at(rng.integers(1, SIZE - 2, size=(8, 2)), rng)
    with pytest.raises(ValueError, match="prediction targets are needed exactly"):
        train(policy(), inputs, None, iterations=1)
    plain = GlobalPolicy(NetworkConfig(kind="visuomotor", conv_channels=(4,), num_kp=2, hidden=(8,)), STATE_DIM,
                         ACTION_DIM, HORIZON, image_shape=(3, SIZE, SIZE))
    with pytest.raises(ValueError, match="prediction targets are needed exactly"):
        train(plain, inputs, PredictionData(targets), iterations=1)
    with pytest.raises(ValueError, match=r"prediction rows must be \(8, 2\)"):
        train(policy(), inputs, PredictionData(targets[:4]), iterations=1)
    with pytest.raises(ValueError, match="both scene_inputs and scene_targets"):
        PredictionData(targets, inputs)
    with pytest.raises(ValueError, match="scene_targets must be"):
        PredictionData(targets, inputs, targets[:, :1])


def test_predictor_policies_save_and_load_with_their_estimate_scale(tmp_path):
    rng = np.random.default_rng(4)
    inputs, targets = rows_at(rng.integers(1, SIZE - 2, size=(32, 2)), rng)
    model = policy()
    train(model, inputs, PredictionData(targets), iterations=5)
    model.save(tmp_path / "policy.safetensors")
    loaded = GlobalPolicy.load(tmp_path / "policy.safetensors")
    assert loaded.config.predicted_dim == 2
    assert torch.equal(loaded.model.network.predicted_std, model.model.network.predicted_std)
    np.testing.assert_array_equal(loaded.mean_actions(inputs), model.mean_actions(inputs))
    np.testing.assert_array_equal(estimate(loaded, inputs), estimate(model, inputs))


def test_configs_name_the_problem():
    assert "predicted_dim" not in NetworkConfig(kind="visuomotor").to_json()  # older checkpoints read alike
    assert NetworkConfig.from_json(NETWORK.to_json()) == NETWORK
    with pytest.raises(ValueError, match="predicted_dim is for 'visuomotor'"):
        NetworkConfig(kind="mlp", predicted_dim=3)
    with pytest.raises(ValueError, match="predicted_state is for visuomotor"):
        GlobalPolicyConfig(predicted_state=("ee_points",))
    vision = NetworkConfig(kind="visuomotor")
    with pytest.raises(ValueError, match="overlaps observed_state"):
        GlobalPolicyConfig(network=vision, observed_state=("joint_pos", "ee_points"), predicted_state=("ee_points",))
    with pytest.raises(ValueError, match="name predicted_state too"):
        GlobalPolicyConfig(network=vision, scenes=10)
    with pytest.raises(ValueError, match="scenes must be >= 0"):
        GlobalPolicyConfig(network=vision, predicted_state=("ee_points",), scenes=-1)
    with pytest.raises(ValueError, match="pretrain_iterations"):
        SStepConfig(pretrain_iterations=-1)



def test_the_estimate_is_an_mlp_of_points_and_state_plus_a_linear_map_of_the_state():
    """ŝ = MLP([feature points, state]) + W·state + b: with the MLP's output layer zeroed, ŝ is that
    linear map exactly (the path that lets ŝ carry a large, exact part of the observed state, such
    as a tool's world position from which a hole's position seen in the image is subtracted), and
    the estimate's regression trains it."""
    rng = np.random.default_rng(3)
    inputs, targets = rows_at(rng.integers(1, SIZE - 2, size=(64, 2)), rng)
    model = policy()
    network = model.model.network
    with torch.no_grad():
        network.predictor.layers[-1].weight.zero_()
        network.predictor.layers[-1].bias.zero_()
        state = torch.as_tensor(inputs.obs).float()
        np.testing.assert_allclose(network.predict(torch.as_tensor(inputs.images), state).numpy(),
                                   network.predictor_linear(state).numpy(), rtol=0, atol=1e-7)
    before = network.predictor_linear.weight.clone()
    train(model, inputs, PredictionData(targets), iterations=5)
    assert not torch.equal(network.predictor_linear.weight, before)
