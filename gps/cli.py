"""The ``gps`` command line: run, resume (and, with a trained policy, eval and export).

Every failure is one line on stderr: bad input (including an OS error such as a read-only
folder) exits 2 having written nothing, a run that cannot go on exits 1 keeping its completed
iterations, and SIGINT or SIGTERM exit 130 or 143 saying what was saved.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
from pathlib import Path
from types import MappingProxyType
from typing import Iterator, Sequence

from gps import __version__
from gps.errors import RunError, RunInterrupted, Terminated, UserError, deferred_interrupts, describe_os_error
from gps.errors import interrupt_handlers, interrupt_signal

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own errors: one line naming the command, exit 2
        command = self.prog.removeprefix("gps").strip()
        raise UserError(f"{command + ': ' if command else ''}{message} (see '{self.prog} --help')")


def _int_parser(minimum: int, words: str):
    """An argparse type: an integer ≥ ``minimum``, or the error "expected {words}"."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {words}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {words}, got {value}")
        return value
    return parse


_positive_int = _int_parser(1, "a positive integer")
_non_negative_int = _int_parser(0, "a non-negative integer")


def _positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _video_size(text: str) -> tuple[int, int]:
    width, _, height = text.lower().partition("x")
    try:
        size = (int(width), int(height))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, e.g. 640x480, got {text!r}") from None
    if min(size) < 16:
        raise argparse.ArgumentTypeError(f"expected a width and height of at least 16 pixels, got {text!r}")
    return size


def _global_flags(parser: argparse.ArgumentParser, default) -> None:
    parser.add_argument("--debug", action="store_true", default=default, help="show tracebacks on errors")
    parser.add_argument("--quiet", action="store_true", default=default, help="print only errors")


def build_parser() -> argparse.ArgumentParser:
    """``gps [--debug] [--quiet] COMMAND ...``; the global flags may also follow the command."""
    parser = _Parser(prog="gps", description="Guided policy search for robot arms.")
    parser.add_argument("--version", action="version", version=f"gps {__version__}")
    _global_flags(parser, False)
    # The same flags after the command; SUPPRESS leaves the value from before it when absent.
    flags = argparse.ArgumentParser(add_help=False)
    _global_flags(flags, argparse.SUPPRESS)
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    command = lambda name, **kwargs: commands.add_parser(name, parents=[flags], **kwargs)  # noqa: E731

    run = command("run", help="train an experiment in a new run folder")
    run.add_argument("experiment", type=Path, help="experiment folder holding experiment.toml, or the name of "
                                                   "a shipped one (arm_reach for experiments/arm_reach)")
    run.add_argument("--iterations", type=_positive_int, help="number of iterations (default: the experiment's)")
    run.add_argument("--seed", type=_non_negative_int, help="random seed (default: the experiment's)")
    run.add_argument("--out", type=Path, help="run folder (default: a new folder under EXPERIMENT/runs/)")
    run.add_argument("--tensorboard", action="store_true",
                     help="also write TensorBoard event files under RUN_DIR/tensorboard/ (the tensorboard extra)")
    run.add_argument("--wandb", action="store_true",
                     help="also log to Weights & Biases under RUN_DIR/wandb/, offline unless WANDB_MODE says otherwise "
                          "(the wandb extra)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a hyperparameter, e.g. --set algorithm.local.step_size.base_kl_step=0.5")

    show = command("config", help="print an experiment's resolved configuration: every key, its type and value")
    show.add_argument("experiment", type=Path, help="experiment folder, or the name of a shipped one")
    show.add_argument("--iterations", type=_positive_int, help="as gps run's")
    show.add_argument("--seed", type=_non_negative_int, help="as gps run's")
    show.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                      help="as gps run's")

    resume = command("resume", help="continue a run from its last completed iteration")
    resume.add_argument("run_dir", type=Path)
    resume.add_argument("--iterations", type=_positive_int, help="total iterations to reach")

    _eval_arguments(command("eval", help="evaluate a run's global policy without exploration noise"))

    _export_arguments(command("export", help="write the run's global policy as TorchScript, ONNX or a torch.export program"))

    _deploy_arguments(command("deploy", help="run the run's global policy on a Franka through libfranka (the deploy extra)"))
    return parser


def _eval_arguments(evaluate: argparse.ArgumentParser) -> None:
    """``gps eval``'s arguments."""
    evaluate.add_argument("run_dir", type=Path)
    evaluate.add_argument("--conditions", choices=("train", "test", "all"),
                          help="training conditions, held-out test conditions or both (default: test, or train "
                               "for a run without a global policy)")
    evaluate.add_argument("--episodes", type=_positive_int, default=1,
                          help="episodes per condition; after the first, the start is perturbed")
    evaluate.add_argument("--seed", type=_non_negative_int, default=0, help="seeds the start perturbations")
    evaluate.add_argument("--initial-joint-noise", type=float, default=0.02,
                          help="std of the start perturbation of episodes after the first, rad")
    evaluate.add_argument("--out", type=Path, help="the evaluation's JSON file (default: RUN_DIR/eval.json)")
    evaluate.add_argument("--video", type=Path, help="write the rollouts as an .mp4 or .gif")
    evaluate.add_argument("--camera", help="camera of the video (default: the scene's workspace camera)")
    evaluate.add_argument("--video-size", type=_video_size, default=(320, 240), metavar="WxH",
                          help="the video's width and height in pixels (default 320x240)")
    evaluate.add_argument("--video-layout", choices=("sequence", "grid"), default="sequence",
                          help="the episodes one after another (default) or side by side")


def _export_arguments(export: argparse.ArgumentParser) -> None:
    """``gps export``'s arguments."""
    export.add_argument("run_dir", type=Path)
    # gps.policy_opt.export.EXPORT_FORMATS, spelt out: importing it here would load torch for every command.
    export.add_argument("--format", choices=("torchscript", "onnx", "torch-export"), default="torchscript",
                        help="torchscript (default), onnx (checked in onnxruntime) or torch-export (.pt2)")
    export.add_argument("--out", type=Path, help="output file (default: RUN_DIR/policy_torchscript.pt, "
                                                 "policy.onnx or policy.pt2)")


def _deploy_arguments(deploy: argparse.ArgumentParser) -> None:
    """``gps deploy``'s arguments."""
    deploy.add_argument("run_dir", type=Path)
    deploy.add_argument("--robot", required=True, metavar="HOST",
                        help="the robot's address (127.0.0.1 for the simulator of 'make robot-sim')")
    deploy.add_argument("--iteration", type=_non_negative_int, help="checkpoint to deploy (default: the latest)")
    deploy.add_argument("--conditions", choices=("train", "test"), default="train",
                        help="the run's training conditions (default) or its task's held-out targets")
    deploy.add_argument("--condition", type=_non_negative_int,
                        help="one of those conditions (default: each in turn)")
    deploy.add_argument("--duration", type=_positive_float,
                        help="seconds of policy control per condition (default: the task's episode)")
    deploy.add_argument("--dry-run", action="store_true",
                        help="check the run and the connection, read the robot's state, and send nothing")
    deploy.add_argument("--report", type=Path,
                        help="the report (default: RUN_DIR/deploy.json); the state and command log goes beside it "
                             "as .npz")


def _command_run(args) -> None:
    with deferred_interrupts():  # see there: heavy extension modules
        from gps.experiment import load_experiment, resolve_experiment_dir
        from gps.progress import ProgressDisplay
        from gps.run_folder import default_run_dir
        from gps.runner import start_run

    experiment = resolve_experiment_dir(args.experiment)
    overrides = (args.overrides + (["tensorboard=true"] if args.tensorboard else [])
                 + (["wandb=true"] if args.wandb else []))
    config, applied = load_experiment(experiment, overrides, args.iterations, args.seed)
    run_dir = args.out if args.out is not None else default_run_dir(experiment, config.seed)
    start_run(config, run_dir, applied, experiment, ProgressDisplay(quiet=args.quiet))


def _command_config(args) -> None:
    with deferred_interrupts():
        from gps.config import config_rows
        from gps.experiment import load_experiment, resolve_experiment_dir

    config, _ = load_experiment(resolve_experiment_dir(args.experiment), args.overrides, args.iterations, args.seed)
    rows = config_rows(config)
    key_width = max(len(key) for key, _, _ in rows)
    type_width = min(max(len(kind) for _, kind, _ in rows), 24)  # a long union type overflows its column
    print("\n".join(f"{key:<{key_width}}  {kind:<{type_width}}  {value}" for key, kind, value in rows))


def _command_resume(args) -> None:
    with deferred_interrupts():
        from gps.progress import ProgressDisplay
        from gps.runner import resume_run

    resume_run(args.run_dir, args.iterations, ProgressDisplay(quiet=args.quiet))


def _command_eval(args) -> None:
    with deferred_interrupts():
        from gps import load_run
        from gps.evaluation import EVAL_FILE
        from gps.progress import ProgressDisplay

    if not 0 <= args.initial_joint_noise < math.inf:
        raise UserError(f"--initial-joint-noise must be finite and non-negative, got {args.initial_joint_noise}")
    display = ProgressDisplay(quiet=args.quiet)
    with display.phase("evaluating"):
        record = load_run(args.run_dir).evaluate(
            conditions=args.conditions, episodes=args.episodes, seed=args.seed,
            initial_joint_noise=args.initial_joint_noise, video=args.video, camera=args.camera, out=args.out,
            video_size=args.video_size, video_layout=args.video_layout)
    display.evaluation(record)
    written = args.out if args.out is not None else args.run_dir / EVAL_FILE
    display.message(f"wrote {written}" + (f" and {args.video}" if args.video else ""))


def _command_export(args) -> None:
    with deferred_interrupts():
        from gps import load_run

    path = load_run(args.run_dir).export(args.out, args.format)
    if not args.quiet:
        how = {"torchscript": "TorchScript; load with torch.jit.load",
               "onnx": "ONNX, checked in onnxruntime; run with onnxruntime.InferenceSession",
               "torch-export": "torch.export; load with torch.export.load(path).module()"}[args.format]
        print(f"wrote {path} ({how}, normalisation included)")


def _command_deploy(args) -> None:
    with deferred_interrupts():
        from agents.franka.deploy import DeployConfig
        from agents.franka.deployment import deploy_run, dry_run, progress_line, summary_line

    config = DeployConfig(duration=args.duration)
    if args.dry_run:
        print("\n".join(dry_run(args.run_dir, args.robot, args.iteration, args.condition, config,
                                 args.conditions)))
        return
    show = None if args.quiet else (lambda report: print(progress_line(report), flush=True))
    record = deploy_run(args.run_dir, args.robot, args.iteration, args.condition, config, args.report,
                        on_condition=show, conditions=args.conditions)
    if not args.quiet:
        print(summary_line(record))
    if record["summary"]["errors"]:
        raise RunError(f"the robot stopped the deployment: {record['summary']['errors'][0]}")


COMMANDS = MappingProxyType({"run": _command_run, "config": _command_config, "resume": _command_resume,
                             "eval": _command_eval, "export": _command_export, "deploy": _command_deploy})


def _on_signal(number: int, frame) -> None:
    """While the command runs: SIGINT raises KeyboardInterrupt and SIGTERM raises Terminated."""
    if number == signal.SIGTERM:
        raise Terminated()
    raise KeyboardInterrupt()


@contextlib.contextmanager
def _signal_handlers(program: bool) -> Iterator[None]:
    """Install :func:`_on_signal` for SIGINT (even if the parent ignored it) and SIGTERM.

    In-process, the caller's handlers come back afterwards. As the program, SIGINT and SIGTERM
    are ignored once the command is done: nothing is left to save, and interpreter shutdown
    (torch, MuJoCo) can take a second, in which Python has already put back the default
    handlers — a signal then would die by it or print a traceback instead of the true status.
    """
    with interrupt_handlers(_on_signal, afterwards=signal.SIG_IGN if program else None):
        yield


def _run_command(argv: list[str]) -> int:
    """Parse ``argv``, run the command and map every failure to one line on stderr and a status."""
    debug = "--debug" in argv  # until the arguments are parsed
    try:
        args = build_parser().parse_args(argv)
        debug = args.debug
        COMMANDS[args.command](args)
    except UserError as error:
        if debug:
            raise
        print(f"gps: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # the output piped into a reader that stopped (gps config EXP | head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to flush at exit
        return EXIT_OK
    except OSError as error:  # a path that cannot be read or written, outside a run's training
        if debug:
            raise
        print(f"gps: error: {describe_os_error(error)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RunError as error:
        if debug:
            raise
        print(f"gps: run failed: {error}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except RunInterrupted as interrupted:
        print(f"gps: {interrupted}", file=sys.stderr)
        return 128 + interrupted.signal_number
    except KeyboardInterrupt as interrupt:  # before a run folder was written, or in eval/export
        number = interrupt_signal(interrupt)
        print(f"gps: interrupted ({signal.Signals(number).name}) before anything was written", file=sys.stderr)
        return 128 + number
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0, 1 run failed, 2 bad input, 128 + signal).

    Called with ``argv`` (in-process), it restores the caller's signal handlers on return; as the
    program (``argv`` None), SIGINT and SIGTERM are ignored from then on (see :func:`_signal_handlers`).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    program = argv is None
    with _signal_handlers(program):
        return _run_command(list(sys.argv[1:] if program else argv))


if __name__ == "__main__":
    sys.exit(main())
