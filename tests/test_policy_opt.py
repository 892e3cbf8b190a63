"""Policy optimisation: networks, normalisation, the global policy and the S-step trainer."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

from gps.errors import ConfigError
from gps.policy_opt import (
    GlobalPolicy,
    MLPPolicyNetwork,
    NetworkConfig,
    ObservationNormalization,
    PolicyInputs,
    PolicyTrainer,
    SStepConfig,
    VisuomotorNetwork,
    build_network,
    covariance_from_precisions,
)

OBS_DIM, ACTION_DIM = 4, 2
HORIZON = 4
IMAGE_SHAPE = (3, 12, 16)
STATE_DIM = 5
SMALL_VISION = NetworkConfig(kind="visuomotor", conv_channels=(4, 4), num_kp=3, hidden=(16, 16))


def _linear_problem(num: int = 512, seed: int = 0):
    """obs (num, dO) with unequal scales and offsets, targets μ = A o + b, the map (A, b)."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(num, OBS_DIM)) * np.array([1.0, 5.0, 0.2, 2.0]) + np.array([0.0, 3.0, -1.0, 10.0])
    A = rng.normal(size=(ACTION_DIM, OBS_DIM)) / np.array([1.0, 5.0, 0.2, 2.0])
    b = rng.normal(size=ACTION_DIM)
    return obs, obs @ A.T + b, A, b


def _identity_precisions(num: int) -> np.ndarray:
    return np.broadcast_to(np.eye(ACTION_DIM), (num, ACTION_DIM, ACTION_DIM)).copy()


def _steps(num: int) -> np.ndarray:
    """Rows cycling through the steps 0 … HORIZON−1."""
    return np.arange(num) % HORIZON


def _state_policy(seed: int = 0) -> GlobalPolicy:
    return GlobalPolicy(NetworkConfig(kind="mlp", hidden=(32, 32)), OBS_DIM, ACTION_DIM, HORIZON, seed=seed)


def _vision_policy(seed: int = 0) -> GlobalPolicy:
    return GlobalPolicy(SMALL_VISION, STATE_DIM, ACTION_DIM, HORIZON, image_shape=IMAGE_SHAPE, seed=seed)


def _vision_inputs(num: int = 8, seed: int = 0) -> PolicyInputs:
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 256, size=(num, *IMAGE_SHAPE), dtype=np.uint8)
    return PolicyInputs(rng.normal(size=(num, STATE_DIM)), images)


FAST = SStepConfig(learning_rate=3e-3, batch_size=64, iterations=300, seed=0)


# ------------------------------------------------------------------ networks


def test_mlp_network_output_shape():
    network = MLPPolicyNetwork(OBS_DIM, ACTION_DIM, hidden=(8, 8))
    assert network.output_shape() == (ACTION_DIM,)
    assert network(torch.zeros(5, OBS_DIM)).shape == (5, ACTION_DIM)


def test_visuomotor_network_shapes_are_computed_and_gradients_reach_the_first_conv():
    network = VisuomotorNetwork(IMAGE_SHAPE, STATE_DIM, ACTION_DIM, conv_channels=(6, 5, 4), num_kp=None, hidden=(16, 16))
    assert network.backbone.output_shape() == (4, 6, 8)  # stride 2 on 12×16, padding keeps size after
    assert network.spatial_softmax.output_shape() == (4, 2)
    assert network.output_shape() == (ACTION_DIM,)
    images = torch.randint(0, 256, (3, *IMAGE_SHAPE), dtype=torch.uint8)
    out = network(images, torch.randn(3, STATE_DIM))
    assert out.shape == (3, ACTION_DIM)
    out.square().sum().backward()
    first_conv = network.backbone.layers[0]
    assert first_conv.weight.grad is not None and first_conv.weight.grad.abs().sum() > 0
    assert network.spatial_softmax.log_temperature.grad is not None


def test_visuomotor_scales_uint8_images_to_unit_range():
    network = VisuomotorNetwork(IMAGE_SHAPE, STATE_DIM, ACTION_DIM, conv_channels=(4,), hidden=(8,))
    images = torch.randint(0, 256, (2, *IMAGE_SHAPE), dtype=torch.uint8)
    state = torch.randn(2, STATE_DIM)
    assert torch.allclose(network(images, state), network(images.float() / 255.0, state))


def test_network_config_is_validated():
    with pytest.raises(ValueError, match="kind"):
        NetworkConfig(kind="cnn")
    with pytest.raises(ConfigError, match="hidden"):
        NetworkConfig(hidden=(64, "64"))
    with pytest.raises(ValueError, match="num_kp"):
        NetworkConfig(num_kp=0)
    with pytest.raises(ValueError, match="hidden_sizes"):
        NetworkConfig.from_json({"hidden_sizes": [8]})
    config = NetworkConfig(kind="visuomotor", hidden=[8, 8], num_kp=4)
    assert config.hidden == (8, 8)
    assert NetworkConfig.from_json(json.loads(json.dumps(config.to_json()))) == config


def test_build_network_checks_image_shape():
    assert isinstance(build_network(NetworkConfig(), OBS_DIM, ACTION_DIM), MLPPolicyNetwork)
    assert isinstance(build_network(SMALL_VISION, STATE_DIM, ACTION_DIM, IMAGE_SHAPE), VisuomotorNetwork)
    with pytest.raises(ValueError, match="image_shape"):
        build_network(SMALL_VISION, STATE_DIM, ACTION_DIM)
    with pytest.raises(ValueError, match="image_shape"):
        build_network(NetworkConfig(), OBS_DIM, ACTION_DIM, IMAGE_SHAPE)


# ------------------------------------------------------------- normalisation


def test_normalisation_never_divides_by_zero():
    obs = np.column_stack([np.random.default_rng(0).normal(3.0, 2.0, size=100), np.full(100, 7.0)])
    normalization = ObservationNormalization.from_data(obs)
    assert normalization.std[1] == 1.0 and normalization.mean[1] == pytest.approx(7.0)
    assert normalization.std[0] == pytest.approx(obs[:, 0].std())
    normalized = normalization.apply(obs)
    assert np.all(np.isfinite(normalized))
    assert normalized[:, 0].std() == pytest.approx(1.0)


def test_policy_with_a_constant_observation_dimension_trains_to_finite_actions():
    obs, targets, _, _ = _linear_problem(128)
    obs[:, 2] = -1.0
    policy = _state_policy()
    result = PolicyTrainer(SStepConfig(iterations=20)).train(policy, PolicyInputs(obs), targets,
                                                             _identity_precisions(128), _steps(128))
    assert np.isfinite(result.final_loss)
    assert policy.normalization.std[2] == 1.0
    assert np.all(np.isfinite(policy.mean_actions(PolicyInputs(obs))))


def test_a_dimension_that_barely_varies_is_only_shifted_above_normalization_min_std():
    # Dimension 2 varies by 1e-5 in the data and the targets ignore it. Scaled by that spread, the
    # network's untrained sensitivity to it is multiplied by 1e5: a 1 cm change moves the actions far.
    obs, targets, _, _ = _linear_problem(256)
    obs[:, 2] = -1.0 + 1e-5 * np.random.default_rng(3).standard_normal(256)
    moved = obs.copy()
    moved[:, 2] += 0.01
    change = {}
    for min_std in (1e-6, 1e-3):
        policy = _state_policy()
        PolicyTrainer(SStepConfig(iterations=200, normalization_min_std=min_std)).train(
            policy, PolicyInputs(obs), targets, _identity_precisions(256), _steps(256))
        change[min_std] = np.abs(policy.mean_actions(PolicyInputs(moved)) - policy.mean_actions(PolicyInputs(obs))).max()
        assert policy.normalization.std[2] == (1.0 if min_std == 1e-3 else pytest.approx(1e-5, rel=0.2))
    assert change[1e-3] < 0.05 and change[1e-6] > 100 * change[1e-3]


# ------------------------------------------------------------------- trainer


def test_trainer_fits_a_known_linear_map():
    obs, targets, A, b = _linear_problem(512)
    policy = _state_policy()
    config = SStepConfig(learning_rate=3e-3, batch_size=64, iterations=1500, seed=0)
    result = PolicyTrainer(config).train(policy, PolicyInputs(obs), targets, _identity_precisions(512), _steps(512))
    assert result.loss_history.shape == (1500,)
    assert result.final_loss < 1e-2 * np.mean(np.sum((targets - targets.mean(0)) ** 2, axis=1))
    test_obs, _, _, _ = _linear_problem(256, seed=1)  # fresh draws from the same distribution
    test_targets = test_obs @ A.T + b
    error = policy.mean_actions(PolicyInputs(test_obs)) - test_targets
    assert np.sqrt(np.mean(error**2)) < 0.1 * test_targets.std()


def _two_groups(offset_on_dim1: float = 4.0):
    """The same observations twice; group B's targets differ from A's on action dim 1 only."""
    obs, targets_a, _, _ = _linear_problem(256)
    targets_b = targets_a.copy()
    targets_b[:, 1] += offset_on_dim1
    return np.concatenate([obs, obs]), np.concatenate([targets_a, targets_b]), targets_a


def test_precision_weighting_ignores_a_dimension_with_near_zero_precision():
    obs, targets, targets_a = _two_groups()
    precisions = _identity_precisions(512)
    equal_policy = _state_policy()
    PolicyTrainer(FAST).train(equal_policy, PolicyInputs(obs), targets, precisions, _steps(len(obs)))
    precisions[256:, 1, 1] = 1e-6  # group B says nothing about action dim 1
    weighted_policy = _state_policy()
    PolicyTrainer(FAST).train(weighted_policy, PolicyInputs(obs), targets, precisions, _steps(len(obs)))
    inputs = PolicyInputs(obs[:256])
    equal_offset = np.mean(equal_policy.mean_actions(inputs)[:, 1] - targets_a[:, 1])
    weighted_offset = np.mean(weighted_policy.mean_actions(inputs)[:, 1] - targets_a[:, 1])
    assert equal_offset == pytest.approx(2.0, abs=0.4)  # the compromise between the groups
    assert abs(weighted_offset) < 0.4  # group A alone


def test_zero_weight_samples_are_excluded():
    obs, targets, targets_a = _two_groups()
    targets[256:, 0] = np.nan  # excluded rows may hold anything
    weights = np.concatenate([np.ones(256), np.zeros(256)])
    policy = _state_policy()
    result = PolicyTrainer(FAST).train(policy, PolicyInputs(obs), targets, _identity_precisions(512), _steps(512), weights)
    assert result.num_rows == 256
    offset = np.mean(policy.mean_actions(PolicyInputs(obs[:256]))[:, 1] - targets_a[:, 1])
    assert abs(offset) < 0.4


def test_same_seed_gives_identical_weights_and_another_seed_does_not():
    obs, targets, _, _ = _linear_problem(200)
    precisions = _identity_precisions(200)
    config = SStepConfig(iterations=50, batch_size=32, seed=3)

    def trained(policy_seed: int, trainer_config: SStepConfig) -> dict[str, torch.Tensor]:
        policy = _state_policy(seed=policy_seed)
        PolicyTrainer(trainer_config).train(policy, PolicyInputs(obs), targets, precisions, _steps(len(obs)))
        return policy.model.state_dict()

    torch.manual_seed(123)
    first = trained(0, config)
    torch.manual_seed(456)  # the global RNG must not matter
    second = trained(0, config)
    other_order = trained(0, SStepConfig(iterations=50, batch_size=32, seed=4))
    assert all(torch.equal(first[key], second[key]) for key in first)
    assert not all(torch.equal(first[key], other_order[key]) for key in first)


def test_policy_init_does_not_touch_the_global_torch_rng():
    torch.manual_seed(0)
    expected = torch.rand(3)
    torch.manual_seed(0)
    _state_policy(seed=9)
    assert torch.equal(torch.rand(3), expected)


def _varying_precisions(num: int, rng: np.random.Generator) -> np.ndarray:
    """SPD precisions (num, dU, dU) whose scale grows with the row's step (like controllers near the target)."""
    factors = rng.normal(size=(num, ACTION_DIM, ACTION_DIM))
    scale = (1.0 + 3.0 * _steps(num))[:, None, None]
    return scale * (factors @ np.swapaxes(factors, 1, 2) + 0.1 * np.eye(ACTION_DIM))


def test_covariance_at_each_step_is_the_inverse_of_that_steps_mean_precision():
    rng = np.random.default_rng(0)
    precisions = _varying_precisions(50, rng)
    order = rng.permutation(50)  # rows in any order: only their step counts
    steps = _steps(50)
    expected = np.stack([np.linalg.inv(precisions[steps == t].mean(axis=0)) for t in range(HORIZON)])
    np.testing.assert_allclose(covariance_from_precisions(precisions[order], steps[order], HORIZON), expected,
                               rtol=1e-10)
    assert not np.allclose(expected[0], expected[-1], rtol=0.5)  # the steps' covariances differ
    obs, targets, _, _ = _linear_problem(50)
    policy = _state_policy()
    PolicyTrainer(SStepConfig(iterations=2)).train(policy, PolicyInputs(obs), targets, precisions, steps)
    assert policy.covariance.shape == (HORIZON, ACTION_DIM, ACTION_DIM)
    np.testing.assert_allclose(policy.covariance, expected, rtol=1e-10)
    chol = policy.covariance_chol
    np.testing.assert_allclose(chol @ np.swapaxes(chol, 1, 2), expected, rtol=1e-10)
    np.testing.assert_allclose(policy.precision @ expected, np.broadcast_to(np.eye(ACTION_DIM), expected.shape),
                               atol=1e-9)


def test_covariance_ignores_rows_with_zero_weight():
    rng = np.random.default_rng(1)
    precisions = _varying_precisions(40, rng)
    weights = np.tile([1.0, 1.0, 0.0, 1.0], 10)  # the rows at step 2 are dropped …
    weights[np.flatnonzero(_steps(40) == 2)[:3]] = 1.0  # … but for three of them
    kept = weights > 0
    expected = covariance_from_precisions(precisions[kept], _steps(40)[kept], HORIZON)
    obs, targets, _, _ = _linear_problem(40)
    policy = _state_policy()
    PolicyTrainer(SStepConfig(iterations=2)).train(policy, PolicyInputs(obs), targets, precisions, _steps(40), weights)
    np.testing.assert_allclose(policy.covariance, expected, rtol=1e-12)
    assert not np.allclose(policy.covariance[2], covariance_from_precisions(precisions, _steps(40), HORIZON)[2])


def test_trainer_rejects_bad_inputs_with_clear_errors():
    obs, targets, _, _ = _linear_problem(10)
    trainer = PolicyTrainer(SStepConfig(iterations=1))
    with pytest.raises(ValueError, match="target_precision"):
        trainer.train(_state_policy(), PolicyInputs(obs), targets, np.ones((10, 3, 3)), _steps(10))
    with pytest.raises(ValueError, match="weight"):
        trainer.train(_state_policy(), PolicyInputs(obs), targets, _identity_precisions(10), _steps(10), np.zeros(10))
    with pytest.raises(ValueError, match="dimension"):
        trainer.train(_state_policy(), PolicyInputs(obs[:, :3]), targets, _identity_precisions(10), _steps(10))
    with pytest.raises(ValueError, match="time_steps"):
        trainer.train(_state_policy(), PolicyInputs(obs), targets, _identity_precisions(10), _steps(10)[:-1])
    with pytest.raises(ValueError, match=r"steps \[3\]"):  # no row at the last step
        trainer.train(_state_policy(), PolicyInputs(obs), targets, _identity_precisions(10), _steps(10) % 3)


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_cuda_device_without_cuda_is_a_clear_error():
    with pytest.raises(ValueError, match="cuda"):
        PolicyTrainer(SStepConfig(device="cuda"))


def test_sstep_config_is_validated():
    with pytest.raises(ValueError, match="device"):
        SStepConfig(device="tpu")
    with pytest.raises(ConfigError, match="batch_size"):
        SStepConfig(batch_size=64.0)
    with pytest.raises(ValueError, match="normalization_min_std"):
        SStepConfig(normalization_min_std=0.0)
    with pytest.raises(ConfigError, match="normalization_min_std"):
        SStepConfig(normalization_min_std=float("inf"))


def test_visuomotor_trainer_runs_and_reduces_the_loss():
    inputs = _vision_inputs(32)
    targets = np.random.default_rng(1).normal(size=(32, ACTION_DIM))
    policy = _vision_policy()
    result = PolicyTrainer(SStepConfig(learning_rate=1e-2, iterations=60, batch_size=16)).train(
        policy, inputs, targets, _identity_precisions(32), _steps(32)
    )
    assert result.loss_history[-10:].mean() < result.loss_history[:10].mean()
    assert policy.mean_actions(inputs).shape == (32, ACTION_DIM)


def test_the_sstep_returns_the_trained_policys_mean_actions_bit_for_bit():
    inputs = _vision_inputs(1100)  # more rows than one batch of the final loss
    targets = np.random.default_rng(1).normal(size=(1100, ACTION_DIM))
    policy = _vision_policy()
    trainer = PolicyTrainer(SStepConfig(iterations=3, batch_size=16))
    result = trainer.train(policy, inputs, targets, _identity_precisions(1100), _steps(1100))
    np.testing.assert_array_equal(result.mean_actions, policy.mean_actions(inputs), strict=True)
    weights = np.ones(1100)
    weights[0] = 0.0
    assert trainer.train(policy, inputs, targets, _identity_precisions(1100), _steps(1100), weights).mean_actions is None


# -------------------------------------------------------------------- acting


def test_act_at_step_t_adds_that_steps_covariance_factor_times_noise():
    obs, targets, _, _ = _linear_problem(64)
    policy = _state_policy()
    PolicyTrainer(SStepConfig(iterations=5)).train(policy, PolicyInputs(obs), targets,
                                                   _varying_precisions(64, np.random.default_rng(3)), _steps(64))
    mean = policy.mean_actions(PolicyInputs(obs[:1]))[0]
    noise = np.array([1.0, -2.0])
    for t in range(HORIZON):
        np.testing.assert_allclose(policy.act(t, np.zeros(9), noise, obs[0]), mean + policy.covariance_chol[t] @ noise,
                                   rtol=1e-6)
    assert not np.allclose(policy.act(0, np.zeros(9), noise, obs[0]), policy.act(HORIZON - 1, np.zeros(9), noise, obs[0]))
    with pytest.raises(ValueError, match="horizon"):
        policy.act(HORIZON, np.zeros(9), noise, obs[0])


def test_act_is_the_mean_plus_the_covariance_factor_times_noise():
    obs, targets, _, _ = _linear_problem(64)
    policy = _state_policy()
    precisions = _identity_precisions(64) * 4.0
    PolicyTrainer(SStepConfig(iterations=5)).train(policy, PolicyInputs(obs), targets, precisions, _steps(len(obs)))
    means = policy.mean_actions(PolicyInputs(obs[:3]))
    noise = np.array([1.0, -2.0])
    u = policy.act(0, np.zeros(9), np.zeros(ACTION_DIM), observation=obs[0])
    assert u.dtype == np.float64 and u.shape == (ACTION_DIM,)
    np.testing.assert_allclose(u, means[0], rtol=1e-6)
    np.testing.assert_allclose(policy.act(0, np.zeros(9), noise, obs[1]), means[1] + 0.5 * noise, rtol=1e-6)
    np.testing.assert_allclose(policy.act(0, np.zeros(9), np.zeros(2), {"obs": obs[2]}), means[2], rtol=1e-6)
    with pytest.raises(ValueError, match="observation"):
        policy.act(0, np.zeros(9), noise)


def test_visuomotor_act_takes_an_image_and_state_mapping_or_pair():
    inputs = _vision_inputs(2)
    policy = _vision_policy()
    means = policy.mean_actions(inputs)
    zero = np.zeros(ACTION_DIM)
    by_mapping = policy.act(0, np.zeros(9), zero, {"image": inputs.images[1], "state": inputs.obs[1]})
    by_pair = policy.act(0, np.zeros(9), zero, (inputs.images[1], inputs.obs[1]))
    np.testing.assert_allclose(by_mapping, means[1], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(by_pair, means[1], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="image"):
        policy.act(0, np.zeros(9), zero, inputs.obs[1])


# --------------------------------------------------------------- persistence


def _trained_state_policy() -> tuple[GlobalPolicy, np.ndarray]:
    obs, targets, _, _ = _linear_problem(64)
    policy = _state_policy()
    rng = np.random.default_rng(2)
    factors = rng.normal(size=(64, ACTION_DIM, ACTION_DIM))
    precisions = factors @ np.swapaxes(factors, 1, 2) + np.eye(ACTION_DIM)
    PolicyTrainer(SStepConfig(iterations=20)).train(policy, PolicyInputs(obs), targets, precisions, _steps(len(obs)))
    return policy, obs


def test_save_load_round_trip_gives_identical_actions(tmp_path):
    policy, obs = _trained_state_policy()
    path = tmp_path / "policy.safetensors"
    policy.save(path)
    loaded = GlobalPolicy.load(path)
    assert loaded.config == policy.config and loaded.normalization_fitted
    np.testing.assert_array_equal(loaded.normalization.std, policy.normalization.std)
    np.testing.assert_array_equal(loaded.normalization.mean, policy.normalization.mean)
    assert loaded.horizon == HORIZON and loaded.covariance.shape == (HORIZON, ACTION_DIM, ACTION_DIM)
    np.testing.assert_array_equal(loaded.covariance, policy.covariance)
    np.testing.assert_array_equal(loaded.covariance_chol, policy.covariance_chol)
    noise = np.array([0.3, -1.2])
    for t, row in enumerate(obs[:HORIZON]):
        np.testing.assert_array_equal(loaded.act(t, row, noise, row), policy.act(t, row, noise, row))
    fresh = _state_policy(seed=7)
    fresh.load_state(path)
    np.testing.assert_array_equal(fresh.mean_actions(PolicyInputs(obs)), policy.mean_actions(PolicyInputs(obs)))
    np.testing.assert_array_equal(fresh.covariance, policy.covariance)
    assert not list(tmp_path.glob(".*tmp*"))  # the atomic write left no temporary file
    longer = GlobalPolicy(NetworkConfig(kind="mlp", hidden=(32, 32)), OBS_DIM, ACTION_DIM, HORIZON + 1)
    with pytest.raises(ValueError, match="horizon"):
        longer.load_state(path)
    with pytest.raises(ValueError, match="horizon"):
        GlobalPolicy.load(path, horizon=HORIZON + 1)


def _as_version_1(path, covariance: np.ndarray) -> None:
    """Rewrite a saved policy as the version-1 format: one (dU, dU) covariance, no horizon in the metadata."""
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as handle:
        metadata = json.loads(handle.metadata()["gps"])
        tensors = {key: handle.get_tensor(key) for key in handle.keys()}
    metadata.pop("horizon", None)
    metadata["version"] = 1
    tensors["covariance"] = torch.from_numpy(covariance)
    save_file(tensors, str(path), metadata={"gps": json.dumps(metadata)})


def test_a_version_1_checkpoint_loads_with_its_covariance_at_every_step(tmp_path):
    policy, obs = _trained_state_policy()
    path = tmp_path / "old.safetensors"
    policy.save(path)
    stationary = np.array([[0.5, 0.1], [0.1, 0.3]])
    _as_version_1(path, stationary)
    fresh = _state_policy(seed=7)
    fresh.load_state(path)
    np.testing.assert_array_equal(fresh.covariance, np.broadcast_to(stationary, (HORIZON, ACTION_DIM, ACTION_DIM)))
    np.testing.assert_array_equal(fresh.mean_actions(PolicyInputs(obs)), policy.mean_actions(PolicyInputs(obs)))
    with pytest.raises(ValueError, match="pass horizon"):
        GlobalPolicy.load(path)
    loaded = GlobalPolicy.load(path, horizon=HORIZON + 2)
    assert loaded.covariance.shape == (HORIZON + 2, ACTION_DIM, ACTION_DIM)
    np.testing.assert_array_equal(loaded.covariance[-1], stationary)
    _as_version_1(path, np.broadcast_to(stationary, (HORIZON, ACTION_DIM, ACTION_DIM)).copy())
    with pytest.raises(ValueError, match=r"covariance has shape \(4, 2, 2\), version 1 expects \(2, 2\)"):
        _state_policy().load_state(path)


def test_visuomotor_save_load_round_trip(tmp_path):
    policy = _vision_policy()
    inputs = _vision_inputs(4)
    PolicyTrainer(SStepConfig(iterations=3, batch_size=4)).train(
        policy, inputs, np.zeros((4, ACTION_DIM)), _identity_precisions(4), _steps(4)
    )
    policy.save(tmp_path / "vision.safetensors")
    loaded = GlobalPolicy.load(tmp_path / "vision.safetensors")
    np.testing.assert_array_equal(loaded.mean_actions(inputs), policy.mean_actions(inputs))


def test_load_into_a_policy_of_another_shape_is_a_value_error(tmp_path):
    policy, _ = _trained_state_policy()
    path = tmp_path / "policy.safetensors"
    policy.save(path)
    wider = GlobalPolicy(NetworkConfig(kind="mlp", hidden=(32, 32)), OBS_DIM + 1, ACTION_DIM, HORIZON)
    with pytest.raises(ValueError, match="obs_dim"):
        wider.load_state(path)


def test_load_of_a_file_whose_tensors_do_not_match_its_metadata_is_a_value_error(tmp_path):
    policy, _ = _trained_state_policy()
    path = tmp_path / "policy.safetensors"
    policy.save(path)
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as handle:
        metadata = handle.metadata()
        tensors = {key: handle.get_tensor(key) for key in handle.keys()}
    tensors["model.network.mlp.layers.0.weight"] = torch.zeros(32, OBS_DIM + 1)
    save_file(tensors, str(path), metadata=metadata)
    with pytest.raises(ValueError, match=r"layers\.0\.weight has shape \(32, 5\)"):
        GlobalPolicy.load(path)
    (tmp_path / "junk.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError, match="not a readable"):
        GlobalPolicy.load(tmp_path / "junk.safetensors")


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # torch.jit.load is deprecated in recent torch
def test_torchscript_export_matches_the_policy(tmp_path):
    policy, obs = _trained_state_policy()
    policy.export_torchscript(tmp_path / "policy.pt")
    extra = {"gps_policy.json": ""}
    scripted = torch.jit.load(str(tmp_path / "policy.pt"), _extra_files=extra)
    out = scripted(torch.as_tensor(obs, dtype=torch.float32)).detach().numpy()
    np.testing.assert_allclose(out, policy.mean_actions(PolicyInputs(obs)), rtol=1e-6, atol=1e-6)
    metadata = json.loads(extra["gps_policy.json"])
    np.testing.assert_allclose(np.array(metadata["covariance"]), policy.covariance)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_visuomotor_torchscript_export_matches_the_policy(tmp_path):
    policy = _vision_policy()
    inputs = _vision_inputs(3)
    policy.export_torchscript(tmp_path / "vision.pt")
    scripted = torch.jit.load(str(tmp_path / "vision.pt"))
    out = scripted(torch.from_numpy(inputs.images), torch.as_tensor(inputs.obs, dtype=torch.float32))
    np.testing.assert_allclose(out.detach().numpy(), policy.mean_actions(inputs), rtol=1e-5, atol=1e-6)


def test_num_threads_is_scoped_to_the_sstep():
    before = torch.get_num_threads()
    obs, targets, _, _ = _linear_problem(16)
    PolicyTrainer(SStepConfig(iterations=2, num_threads=1)).train(
        _state_policy(), PolicyInputs(obs), targets, _identity_precisions(16), _steps(16)
    )
    assert torch.get_num_threads() == before
