"""Exported policies (TorchScript, ONNX, torch.export) run outside this project and match the policy."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from gps.cli import main
from gps.policy_opt import export
from gps.policy_opt.export import DEFAULT_FILES, EXPORT_FORMATS, ExportError, export_policy
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.normalization import ObservationNormalization
from gps.policy_opt.policy import GlobalPolicy, PolicyInputs

REPO = Path(__file__).resolve().parents[1]

# Runs in a fresh interpreter (-I: no cwd, no PYTHONPATH) with the project's packages made
# unimportable (the editable install's finder and the repository are dropped from the import
# system), loads the exported file with onnxruntime or torch and writes its actions.
RUNNER = textwrap.dedent("""
    import json, sys
    PROJECT = ("gps", "agents", "hyperparams")
    sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
    import os
    sys.path[:] = [p for p in sys.path if os.path.realpath(p or ".") != os.path.realpath(sys.argv[3])]
    import importlib.util
    assert all(importlib.util.find_spec(name) is None for name in PROJECT), "the project is importable"
    import numpy as np
    fmt, model = sys.argv[1:3]
    if fmt == "onnx":
        import onnxruntime
        session = onnxruntime.InferenceSession(model, providers=["CPUExecutionProvider"])
        metadata = json.loads(session.get_modelmeta().custom_metadata_map["gps_policy"])
    else:
        import warnings
        import torch
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit.load, in recent torch
        extra = {"gps_policy.json": ""}
        if fmt == "torchscript":
            function = torch.jit.load(model, _extra_files=extra)
        else:
            function = torch.export.load(model, extra_files=extra).module()
        metadata = json.loads(extra["gps_policy.json"])
    for inputs, out in zip(sys.argv[4::2], sys.argv[5::2]):
        data = np.load(inputs, allow_pickle=False)
        names = [name for name in ("image", "state", "obs") if name in data.files]
        if fmt == "onnx":
            assert [i.name for i in session.get_inputs()] == names, session.get_inputs()
            actions = session.run(["action"], {name: data[name] for name in names})[0]
        else:
            with torch.inference_mode():
                actions = function(*[torch.from_numpy(data[name]) for name in names]).numpy()
        np.save(out, actions)
    print(json.dumps({"horizon": metadata["horizon"], "covariance": metadata["covariance"],
                      "modules": sorted(m for m in sys.modules if m.split(".")[0] in PROJECT)}))
""")


def run_outside(fmt: str, model: Path, batches: list[PolicyInputs], folder: Path) -> tuple[list[np.ndarray], dict]:
    """The exported file's actions on each batch, computed in one interpreter that cannot import the project."""
    (folder / "runner.py").write_text(RUNNER)
    argv = [sys.executable, "-I", str(folder / "runner.py"), fmt, str(model), str(REPO)]
    for i, inputs in enumerate(batches):
        arrays = {"image": inputs.images, "state": inputs.obs} if inputs.images is not None else {"obs": inputs.obs}
        np.savez(folder / f"inputs{i}.npz", **{name: np.ascontiguousarray(a) for name, a in arrays.items()})
        argv += [str(folder / f"inputs{i}.npz"), str(folder / f"actions{i}.npy")]
    result = subprocess.run(argv, cwd=folder, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["modules"] == []
    return [np.load(folder / f"actions{i}.npy") for i in range(len(batches))], report


def state_policy() -> GlobalPolicy:
    policy = GlobalPolicy(NetworkConfig(kind="mlp", hidden=(32, 32)), obs_dim=6, action_dim=3, horizon=5, seed=1)
    policy.set_normalization(ObservationNormalization(np.linspace(-2.0, 3.0, 6), np.linspace(0.1, 4.0, 6)))
    policy.set_covariance(np.broadcast_to(np.diag([1.0, 2.0, 3.0]), (5, 3, 3)))
    return policy


def vision_policy() -> GlobalPolicy:
    config = NetworkConfig(kind="visuomotor", conv_channels=(4, 4), num_kp=3, hidden=(16, 16))
    policy = GlobalPolicy(config, obs_dim=4, action_dim=2, horizon=3, image_shape=(3, 12, 16), seed=2)
    policy.set_normalization(ObservationNormalization(np.array([0.5, -1.0, 0.0, 2.0]), np.array([0.2, 1.0, 3.0, 0.5])))
    return policy


POLICIES = {"state": state_policy, "vision": vision_policy}


@pytest.mark.parametrize("kind", list(POLICIES))
@pytest.mark.parametrize("fmt", EXPORT_FORMATS)
def test_exported_file_matches_the_policy_outside_the_project(tmp_path, kind, fmt):
    policy = POLICIES[kind]()
    path = export_policy(policy, tmp_path / DEFAULT_FILES[fmt], fmt)
    # Other inputs than the exporter's own check batch, and a batch size it did not see.
    inputs = export.check_inputs(policy, num=5, seed=7)
    single = PolicyInputs(inputs.obs[:1], None if inputs.images is None else inputs.images[:1])
    (actions, one), report = run_outside(fmt, path, [inputs, single], tmp_path)
    expected = policy.mean_actions(inputs)
    assert actions.shape == expected.shape and one.shape == (1, policy.action_dim)
    np.testing.assert_allclose(actions, expected, rtol=0, atol=1e-5)
    np.testing.assert_allclose(one, expected[:1], rtol=0, atol=1e-5)
    assert report["horizon"] == policy.horizon
    np.testing.assert_allclose(np.array(report["covariance"]), policy.covariance)


@pytest.mark.parametrize("fmt", EXPORT_FORMATS)
def test_export_shows_no_warnings(tmp_path, fmt):
    """Torch marks TorchScript deprecated and its exporters are chatty; none of it reaches the user."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        export_policy(state_policy(), tmp_path / DEFAULT_FILES[fmt], fmt)
    assert [f"{w.category.__name__}: {w.message}" for w in caught] == []


def test_a_mismatching_export_is_refused_and_not_written(tmp_path, monkeypatch):
    monkeypatch.setattr(export, "TOLERANCE", -1.0)  # no file can pass
    for fmt in ("onnx", "torch-export"):
        with pytest.raises(ExportError, match="differs from the policy"):
            export_policy(state_policy(), tmp_path / DEFAULT_FILES[fmt], fmt)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="export format must be one of"):
        export_policy(state_policy(), tmp_path / "policy.bin", "pickle")


def test_cli_formats_match_the_parser_choices():
    from gps.cli import build_parser

    export_parser = build_parser()._subparsers._group_actions[0].choices["export"]
    choices = next(action.choices for action in export_parser._actions if action.dest == "format")
    assert tuple(choices) == EXPORT_FORMATS


@pytest.fixture(scope="module")
def policy_run(tmp_path_factory) -> Path:
    """A one-iteration MDGPS run of the point mass."""
    root = tmp_path_factory.mktemp("export_run")
    exp = root / "exp"
    exp.mkdir()
    (exp / "experiment.toml").write_text('task = "point_mass"\nalgorithm = "mdgps"\niterations = 1\n')
    assert main(["--quiet", "run", str(exp), "--out", str(root / "run")]) == 0
    return root / "run"


def test_gps_export_with_deprecation_warnings_as_errors(policy_run, tmp_path):
    """``gps export RUN --format F`` for every format, in an interpreter that turns DeprecationWarnings
    into errors: each succeeds, prints only the line saying what it wrote, and its file runs
    outside the project."""
    lines = [f"main(['export', {str(policy_run)!r}, '--out', {str(tmp_path / DEFAULT_FILES[fmt])!r}, "
             f"'--format', {fmt!r}])" for fmt in EXPORT_FORMATS]
    script = "import sys\nfrom gps.cli import main\nsys.exit(max([" + ", ".join(lines) + "]))"
    result = subprocess.run([sys.executable, "-W", "error::DeprecationWarning", "-c", script],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert [line.split(" (")[0] for line in result.stdout.splitlines()] == \
        [f"wrote {tmp_path / DEFAULT_FILES[fmt]}" for fmt in EXPORT_FORMATS]
    obs = PolicyInputs(np.random.default_rng(3).standard_normal((4, 4)).astype(np.float32))
    (actions,), _ = run_outside("onnx", tmp_path / DEFAULT_FILES["onnx"], [obs], tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit.load, in recent torch
        import torch
        scripted = torch.jit.load(str(tmp_path / DEFAULT_FILES["torchscript"]))
    # These observations are far outside the run's data, the actions ~100: float32 resolves 8e-6 there.
    np.testing.assert_allclose(actions, scripted(torch.from_numpy(obs.obs)).detach().numpy(), rtol=1e-5, atol=1e-5)


def test_gps_export_default_names(policy_run):
    for fmt in EXPORT_FORMATS:
        assert main(["--quiet", "export", str(policy_run), "--format", fmt]) == 0
        assert (policy_run / DEFAULT_FILES[fmt]).is_file()
    assert DEFAULT_FILES["torchscript"] == "policy_torchscript.pt"  # the name before --format existed


class DataDependentBranch(torch.nn.Module):
    """A model torch.export cannot capture: Python control flow on a tensor's value."""

    def forward(self, obs):
        return obs[:, :3] if bool(obs.sum() > 0) else -obs[:, :3]


@pytest.mark.parametrize("fmt", ["onnx", "torch-export"])
def test_an_exporter_failure_is_one_line_and_writes_nothing(tmp_path, fmt, capfd):
    """The exporter's pages of explanation and printed graphs become one line naming the cause."""
    policy = state_policy()
    policy.model = DataDependentBranch()
    with pytest.raises(ExportError) as raised:
        export_policy(policy, tmp_path / DEFAULT_FILES[fmt], fmt)
    message = str(raised.value)
    assert "failed" in message and "data-dependent" in message and len(message.splitlines()) == 1
    assert "\x1b" not in message
    assert capfd.readouterr() == ("", "")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kind", list(POLICIES))
@pytest.mark.parametrize("fmt", ["torchscript"])
def test_torchscript_takes_float64_observations(tmp_path, kind, fmt):
    """numpy's default dtype: TorchScript called with float64 state gives the float32 answer (a
    torch.export program checks its input dtypes itself and names the mismatch; ONNX declares float32)."""
    policy = POLICIES[kind]()
    path = export_policy(policy, tmp_path / DEFAULT_FILES[fmt], fmt)
    inputs = export.check_inputs(policy, num=4, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit.load, in recent torch
        function = torch.jit.load(str(path)) if fmt == "torchscript" else torch.export.load(str(path)).module()
    state = torch.from_numpy(inputs.obs.astype(np.float64))
    with torch.inference_mode():
        arguments = (state,) if inputs.images is None else (torch.from_numpy(inputs.images), state)
        actions = function(*arguments)
    assert actions.dtype == torch.float32
    np.testing.assert_allclose(actions.numpy(), policy.mean_actions(inputs), rtol=0, atol=1e-5)


def test_every_exported_file_names_its_observation_and_action(policy_run, tmp_path):
    import onnx

    from gps.api import load_run

    run = load_run(policy_run)
    task = run.config.task.build()
    for fmt in EXPORT_FORMATS:
        path = tmp_path / DEFAULT_FILES[fmt]
        assert main(["--quiet", "export", str(policy_run), "--format", fmt, "--out", str(path)]) == 0
        if fmt == "onnx":
            properties = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
            metadata = json.loads(properties["gps_policy"])
        else:
            extra = {"gps_policy.json": ""}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                if fmt == "torchscript":
                    torch.jit.load(str(path), _extra_files=extra)
                else:
                    torch.export.load(str(path), extra_files=extra)
            metadata = json.loads(extra["gps_policy.json"])
        assert metadata["task"] == run.config.task_name and metadata["algorithm"] == "mdgps"
        slices = metadata["observation"]["state"]
        assert [s["name"] for s in slices] == list(run.config.algorithm.policy.observed_state or
                                                   task.agent.layout.names)
        assert [s["start"] for s in slices] == list(np.cumsum([0] + [s["size"] for s in slices[:-1]]))
        assert sum(s["size"] for s in slices) == metadata["obs_dim"] and metadata["observation"]["image"] is None
        assert metadata["action"]["units"] == "N·m" and "horizon" in metadata and "covariance" in metadata
