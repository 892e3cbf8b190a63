"""Bad input of every kind is one line on stderr, exit 2, and nothing on disk changed.

Each row of ``CASES`` is a command line (``ROOT`` stands for the scratch folder, which holds a
point-mass experiment ``exp``, an MDGPS one ``mdgps_exp``, finished runs ``run`` (TrajOpt) and
``policy_run`` (MDGPS) and a regular file ``file``), the fragment its one-line message must
hold, and optionally a preparation (a file edited, a folder made read-only). The test snapshots
every file and folder under the scratch folder and checks it is the same afterwards.
"""

from __future__ import annotations

import errno
import hashlib
import io
import os
import shutil
import stat
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest

from gps.cli import main

REPO = Path(__file__).resolve().parents[1]
ARM_REACH = REPO / "experiments" / "arm_reach"
FAKE_ROOT = "ROOT"


def write_experiment(folder: Path, algorithm: str = "traj_opt", body: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "experiment.toml").write_text(f'task = "point_mass"\nalgorithm = "{algorithm}"\niterations = 2\n'
                                            + body)
    return folder


def snapshot(root: Path) -> dict[str, str]:
    """Every path under ``root``: ``dir`` for a folder, the SHA-256 of a file's bytes, its mode bits."""
    out = {}
    for path in sorted(root.rglob("*")):
        key = str(path.relative_to(root))
        mode = stat.S_IMODE(path.lstat().st_mode)
        out[key] = f"dir {mode:o}" if path.is_dir() else f"{hashlib.sha256(path.read_bytes()).hexdigest()} {mode:o}"
    return out


@pytest.fixture(scope="module")
def finished_runs(tmp_path_factory) -> Path:
    """A finished 2-iteration TrajOpt run and a 1-iteration MDGPS run of the point mass."""
    root = tmp_path_factory.mktemp("finished")
    assert main(["--quiet", "run", str(write_experiment(root / "exp")), "--out", str(root / "run")]) == 0
    mdgps = write_experiment(root / "mdgps_exp", "mdgps")
    assert main(["--quiet", "run", str(mdgps), "--out", str(root / "policy_run"), "--iterations", "1"]) == 0
    return root


@pytest.fixture
def scratch(tmp_path, finished_runs) -> Path:
    root = tmp_path / "scratch"
    root.mkdir()
    for name in ("exp", "mdgps_exp", "run", "policy_run"):
        shutil.copytree(finished_runs / name, root / name)
    (root / "file").write_text("a regular file\n")
    return root


def read_only(folder: Path, monkeypatch) -> None:
    """Make ``folder`` read-only: chmod, and where that is not enough (root), a simulated read-only mount.

    The simulation makes every call that creates, changes or removes something under ``folder``
    fail with EROFS, as on a read-only file system — which stops root too.
    """
    for path in [folder, *folder.rglob("*")]:
        path.chmod(path.stat().st_mode & ~0o222)
    probe = folder / ".probe"
    try:
        probe.write_text("x")
    except OSError:
        return  # the permissions hold
    probe.unlink()
    inside = lambda path: Path(os.fsdecode(path)).absolute().is_relative_to(folder)  # noqa: E731

    def refuse(path):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), os.fsdecode(path))

    def guard(function, writes: Callable = lambda *args, **kwargs: True):
        def guarded(path, *args, **kwargs):
            if not isinstance(path, int) and inside(path) and writes(*args, **kwargs):
                refuse(path)
            return function(path, *args, **kwargs)
        return guarded

    write_flags = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC
    writing_mode = lambda mode="r", *args, **kwargs: any(c in mode for c in "wax+")  # noqa: E731
    monkeypatch.setattr(os, "open", guard(os.open, lambda flags, *a, **k: bool(flags & write_flags)))
    monkeypatch.setattr(io, "open", guard(io.open, writing_mode))
    monkeypatch.setattr("builtins.open", guard(open, writing_mode))
    for name in ("mkdir", "unlink", "rmdir", "remove"):
        monkeypatch.setattr(os, name, guard(getattr(os, name)))
    for name in ("replace", "rename"):
        monkeypatch.setattr(os, name, guard(getattr(os, name)))


def edit(relative: str, old: str, new: str):
    def prepare(root: Path, monkeypatch) -> None:
        path = root / relative
        text = path.read_text()
        assert old in text, (relative, old)
        path.write_text(text.replace(old, new, 1))
    return prepare


def append(relative: str, text: str):
    def prepare(root: Path, monkeypatch) -> None:
        with open(root / relative, "a") as handle:
            handle.write(text)
    return prepare


def make_read_only(relative: str):
    return lambda root, monkeypatch: read_only(root / relative, monkeypatch)


def no_cuda(root: Path, monkeypatch) -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("CUDA is available here, so device='cuda' is not bad input")


@dataclass(frozen=True)
class Case:
    """One bad input: the command line, the fragment of its message, an optional preparation."""

    name: str
    argv: tuple[str, ...]
    fragment: str
    prepare: Callable[[Path, object], None] | None = None


RUN = ("run", "ROOT/exp", "--out", "ROOT/out")
MDGPS_RUN = ("run", "ROOT/mdgps_exp", "--out", "ROOT/out")
ARM_RUN = ("run", str(ARM_REACH), "--out", "ROOT/out")

CASES = [
    # Paths the run folder cannot be created at.
    Case("out under a file", ("run", "ROOT/exp", "--out", "ROOT/file/run"), "Not a directory"),
    Case("out under /proc", ("run", "ROOT/exp", "--out", "/proc/gps-bad-input/run"), "cannot create run folder"),
    Case("out in a read-only folder", ("run", "ROOT/exp", "--out", "ROOT/ro/run"), "cannot create run folder",
         lambda root, mp: ((root / "ro").mkdir(), read_only(root / "ro", mp))),
    Case("out is a file", ("run", "ROOT/exp", "--out", "ROOT/file"), "is not a folder"),
    Case("out is a run", ("run", "ROOT/exp", "--out", "ROOT/run"), "already exists and is not empty"),
    Case("default run folder in a read-only experiment", ("run", "ROOT/exp"), "cannot create run folder",
         make_read_only("exp")),
    # Read-only runs, unwritable outputs of eval and export.
    Case("resume a read-only run", ("resume", "ROOT/run", "--iterations", "3"), "is not writable",
         make_read_only("run")),
    Case("eval a read-only run", ("eval", "ROOT/policy_run", "--conditions", "train"), "is not writable",
         make_read_only("policy_run")),
    Case("export a read-only run", ("export", "ROOT/policy_run"), "is not writable", make_read_only("policy_run")),
    Case("eval --video under a file", ("eval", "ROOT/policy_run", "--conditions", "train", "--video",
                                       "ROOT/file/clip.gif"), "is not a folder"),
    Case("eval --video in a read-only folder", ("eval", "ROOT/policy_run", "--conditions", "train", "--video",
                                                "ROOT/ro/clip.gif"), "is not writable",
         lambda root, mp: ((root / "ro").mkdir(), read_only(root / "ro", mp))),
    Case("eval --video is a folder", ("eval", "ROOT/policy_run", "--video", "ROOT/exp.gif"), "is a folder",
         lambda root, mp: (root / "exp.gif").mkdir()),
    Case("eval --video of a task that renders none", ("eval", "ROOT/policy_run", "--video", "ROOT/clip.gif"),
         "--video: task 'point_mass' cannot render videos"),
    Case("eval --out an existing folder", ("eval", "ROOT/policy_run", "--out", "ROOT/exp"), "is a folder"),
    Case("eval --out under a file", ("eval", "ROOT/policy_run", "--out", "ROOT/file/eval.json"), "is not a folder"),
    Case("eval --camera without --video", ("eval", "ROOT/policy_run", "--camera", "workspace"),
         "give --video FILE too"),
    Case("export --out an existing folder", ("export", "ROOT/policy_run", "--out", "ROOT/exp"), "is a folder"),
    Case("export --out under a file", ("export", "ROOT/policy_run", "--out", "ROOT/file/policy.pt"),
         "is not a folder"),
    Case("export --format unknown", ("export", "ROOT/policy_run", "--format", "pickle"),
         "export: argument --format: invalid choice: 'pickle'"),
    Case("export a traj_opt run (no policy)", ("export", "ROOT/run"),
         "trains no global policy; export a run of mdgps, badmm or pilqr_mdgps"),
    Case("export --format onnx a traj_opt run", ("export", "ROOT/run", "--format", "onnx"), "trains no global policy"),
    Case("export --format torch-export without the policy file", ("export", "ROOT/policy_run", "--format",
                                                                  "torch-export"), "has no trained policy",
         lambda root, mp: [path.unlink() for path in root.glob("policy_run/checkpoints/*/policy.safetensors")]),
    Case("export --format onnx without onnxruntime installed", ("export", "ROOT/policy_run", "--format", "onnx"),
         "ONNX export needs onnx, onnxruntime and onnxscript (pip install -e '.[export]'); onnxruntime is missing",
         lambda root, mp: mp.setitem(sys.modules, "onnxruntime", None)),  # what a missing package looks like
    Case("eval --initial-joint-noise inf", ("eval", "ROOT/policy_run", "--initial-joint-noise", "inf"),
         "must be finite and non-negative"),
    Case("eval --initial-joint-noise nan", ("eval", "ROOT/policy_run", "--initial-joint-noise", "nan"),
         "must be finite and non-negative"),
    Case("eval a run with no completed iteration", ("eval", "ROOT/policy_run"), "no completed iteration",
         lambda root, mp: (root / "policy_run" / "metrics.jsonl").write_text("")),
    # Numbers that are not finite or do not fit.
    Case("initial_step_mult=1e999", RUN + ("--set", "algorithm.local.initial_step_mult=1e999"),
         "expected a finite number"),
    Case("stiffness=1e999", RUN + ("--set", "algorithm.local.initial_controller.stiffness=1e999"),
         "expected a finite number"),
    Case("entropy_weight=1e999", RUN + ("--set", "algorithm.local.lqr.entropy_weight=1e999"),
         "expected a finite number"),
    Case("noise_fraction=1e999", RUN + ("--set", "algorithm.local.initial_controller.noise_fraction=1e999"),
         "expected a finite number"),
    Case("initial_eta=1e999", RUN + ("--set", "algorithm.local.initial_eta=1e999"), "expected a finite number"),
    Case("initial_eta=-1e999", RUN + ("--set", "algorithm.local.initial_eta=-1e999"), "expected a finite number"),
    Case("an int beyond the float range", RUN + ("--set", "algorithm.local.initial_eta=" + "9" * 400),
         "expected a finite number"),
    Case("an int beyond 64 bits", RUN + ("--set", "task.samples_per_condition=" + "9" * 30), "out of range"),
    Case("TOML inf", ("run", "ROOT/exp", "--out", "ROOT/out"), "expected a finite number",
         append("exp/experiment.toml", '\n[set]\n"algorithm.local.initial_eta" = inf\n')),
    Case("TOML nan", ("run", "ROOT/exp", "--out", "ROOT/out"), "expected a finite number",
         append("exp/experiment.toml", '\n[set]\n"algorithm.local.step_size.base_kl_step" = nan\n')),
    Case("a table holding inf", RUN + ("--set", "algorithm.local.step_size={'base_kl_step': 1e999}"),
         "expected a finite number"),
    # Too small to run, or a device this machine lacks.
    Case("arm_reach task.agent.T=1", ARM_RUN + ("--set", "task.agent.T=1"), "too short to run"),
    Case("policy.sstep.device=cuda without CUDA", MDGPS_RUN + ("--set", "algorithm.policy.sstep.device=cuda"),
         "torch.cuda.is_available() is False", no_cuda),
    # Malformed dotted keys.
    Case("a non-ASCII digit as an index", RUN + ("--set", "task.system.initial_positions.².0=1.0"),
         "is not an index"),
    Case("a trailing dot", RUN + ("--set", "task.samples_per_condition.=4"), "needs a name between every pair"),
    Case("a double dot", RUN + ("--set", "task..samples_per_condition=4"), "needs a name between every pair"),
    Case("a leading dot", RUN + ("--set", ".task=4"), "needs a name between every pair"),
    Case("an index into a config", RUN + ("--set", "task.system.0=4"), "unknown key '0'"),
    Case("an index out of range", RUN + ("--set", "task.system.initial_positions.2.0=1.0"), "out of range"),
    # A table where a config is expected: merged field by field, so a wrong field is named.
    Case("task=5", RUN + ("--set", "task=5"), "expected PointMassTaskConfig"),
    Case("task=a table with an unknown key", RUN + ("--set", "task={'samples_per_conditon': 4}"),
         "unknown key 'samples_per_conditon'"),
    Case("task=a table with a wrong type", RUN + ("--set", "task={'samples_per_condition': 'five'}"),
         "expected an integer"),
    Case("a table with a non-string key", RUN + ("--set", "task.system={1: 2}"), "keys must be field names"),
    Case("an unquoted dotted key in [set] with a typo", ("run", "ROOT/exp", "--out", "ROOT/out"),
         "unknown key 'samples_per_conditon'",
         append("exp/experiment.toml", "\n[set]\ntask.samples_per_conditon = 4\n")),
    # The local controllers' settings are nested under algorithm.local for every algorithm.
    Case("a flat step_size key from before the local layer", RUN + ("--set", "algorithm.step_size.base_kl_step=0.5"),
         "unknown key 'step_size'"),
    Case("a flat initial_eta key in [set]", ("run", "ROOT/mdgps_exp", "--out", "ROOT/out"), "unknown key 'initial_eta'",
         append("mdgps_exp/experiment.toml", '\n[set]\n"algorithm.initial_eta" = 2.0\n')),
    Case("local.initial_eta=0", RUN + ("--set", "algorithm.local.initial_eta=0"), "initial_eta must be > 0"),
    Case("local=5", MDGPS_RUN + ("--set", "algorithm.local=5"), "expected LocalControllerConfig"),
    Case("local.prior_per_condition=1", RUN + ("--set", "algorithm.local.prior_per_condition=1"),
         "expected true or false"),
    # What picks the hyperparameter file cannot be overridden.
    Case("--set task_name", RUN + ("--set", "task_name=arm_reach"), "task_name: cannot be overridden"),
    Case("--set algorithm_name", RUN + ("--set", "algorithm_name=mdgps"), "algorithm_name: cannot be overridden"),
    Case("[set] task_name", ("run", "ROOT/exp", "--out", "ROOT/out"), "task_name: cannot be overridden",
         append("exp/experiment.toml", '\n[set]\ntask_name = "arm_reach"\n')),
    # experiment.toml.
    Case("description = 5", ("run", "ROOT/exp", "--out", "ROOT/out"), "'description' must be a string",
         append("exp/experiment.toml", "description = 5\n")),
    # config.json on resume.
    Case("an unknown key in config.json", ("resume", "ROOT/run", "--iterations", "3"), "unknown key 'extra'",
         edit("run/config.json", "{", '{"extra": 1, ')),
    Case("iterations as a string in config.json", ("resume", "ROOT/run", "--iterations", "3"),
         "iterations: expected an integer", edit("run/config.json", '"iterations": 2', '"iterations": "2"')),
    Case("a missing key in config.json", ("resume", "ROOT/run", "--iterations", "3"), "missing key 'seed'",
         edit("run/config.json", '"seed": 0,', "")),
    Case("an unknown task field in config.json", ("resume", "ROOT/run", "--iterations", "3"), "unknown key 'bogus'",
         edit("run/config.json", '"samples_per_condition"', '"bogus": 1, "samples_per_condition"')),
    Case("a checkpoint of the previous format", ("resume", "ROOT/run", "--iterations", "3"), "has format 1",
         edit("run/checkpoints/iteration_0001/state.json", '"format": 2,', "")),
    Case("metrics.jsonl not text", ("resume", "ROOT/run", "--iterations", "3"), "is not a text file",
         lambda root, mp: (root / "run" / "metrics.jsonl").write_bytes(b"\xff\xfe\x00garbage")),
    Case("metrics.jsonl out of order", ("resume", "ROOT/run", "--iterations", "3"), "expected iterations 0 to 0",
         lambda root, mp: (root / "run" / "metrics.jsonl").write_text(
             (root / "run" / "metrics.jsonl").read_text().splitlines()[1] + "\n")),
    # The command line itself (argparse): one line naming the command, no usage block.
    Case("no experiment", ("run",), "run: the following arguments are required: experiment"),
    Case("an unknown command", ("frob",), "invalid choice: 'frob'"),
    Case("an unknown flag", ("run", "ROOT/exp", "--bogus"), "unrecognized arguments: --bogus"),
    Case("a seed that is not a number", ("run", "ROOT/exp", "--seed", "a"), "expected a non-negative integer"),
    Case("episodes of zero", ("eval", "ROOT/run", "--episodes", "0"), "eval: argument --episodes"),
]


@pytest.mark.parametrize("case", CASES, ids=[case.name for case in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(case, scratch, capsys, monkeypatch):
    if case.prepare is not None:
        case.prepare(scratch, monkeypatch)
    before = snapshot(scratch)
    code = main(["--quiet"] + [arg.replace(FAKE_ROOT, str(scratch)) for arg in case.argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert case.fragment in err and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("gps: error: ")
    monkeypatch.undo()  # lift a simulated read-only mount before looking at the files
    assert snapshot(scratch) == before


def test_debug_after_the_command_shows_the_traceback(tmp_path):
    with pytest.raises(Exception, match="does not exist"):
        main(["run", str(tmp_path / "missing"), "--debug"])
