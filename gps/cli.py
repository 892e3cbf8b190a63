"""The ``gps`` command line: run, resume (and, with a trained policy, eval and export)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Sequence

from gps.errors import RunError, UserError

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own errors: one line, exit 2
        self.print_usage(sys.stderr)
        raise UserError(message)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gps", description="Guided policy search for robot arms.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--quiet", action="store_true", help="print only errors")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = commands.add_parser("run", help="train an experiment in a new run folder")
    run.add_argument("experiment", type=Path, help="experiment folder holding experiment.toml")
    run.add_argument("--iterations", type=_positive_int, help="number of iterations (default: the experiment's)")
    run.add_argument("--seed", type=_non_negative_int, help="random seed (default: the experiment's)")
    run.add_argument("--out", type=Path, help="run folder (default: a new folder under EXPERIMENT/runs/)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a hyperparameter, e.g. --set algorithm.step_size.base_kl_step=0.5")

    resume = commands.add_parser("resume", help="continue a run from its last completed iteration")
    resume.add_argument("run_dir", type=Path)
    resume.add_argument("--iterations", type=_positive_int, help="total iterations to reach")

    evaluate = commands.add_parser("eval", help="evaluate a run's global policy without exploration noise")
    evaluate.add_argument("run_dir", type=Path)
    evaluate.add_argument("--conditions", choices=("train", "test", "all"), default="test",
                          help="training conditions, held-out test conditions (default) or both")
    evaluate.add_argument("--episodes", type=_positive_int, default=1,
                          help="episodes per condition; after the first, the start is perturbed")
    evaluate.add_argument("--seed", type=_non_negative_int, default=0, help="seeds the start perturbations")
    evaluate.add_argument("--initial-joint-noise", type=float, default=0.02,
                          help="std of the start perturbation of episodes after the first, rad")
    evaluate.add_argument("--video", type=Path, help="write the rollouts as an .mp4 or .gif")
    evaluate.add_argument("--camera", help="camera of the video (default: the scene's workspace camera)")

    export = commands.add_parser("export", help="write the run's global policy as TorchScript")
    export.add_argument("run_dir", type=Path)
    export.add_argument("--out", type=Path, help="output file (default: RUN_DIR/policy_torchscript.pt)")
    return parser


def _command_run(args) -> None:
    from gps.experiment import load_experiment
    from gps.progress import ProgressDisplay
    from gps.runner import default_run_dir, start_run

    config, applied = load_experiment(args.experiment, args.overrides, args.iterations, args.seed)
    run_dir = args.out if args.out is not None else default_run_dir(args.experiment, config.seed)
    start_run(config, run_dir, applied, args.experiment, ProgressDisplay(quiet=args.quiet))


def _command_resume(args) -> None:
    from gps.progress import ProgressDisplay
    from gps.runner import resume_run

    resume_run(args.run_dir, args.iterations, ProgressDisplay(quiet=args.quiet))


def _command_eval(args) -> None:
    from gps.evaluation import EVAL_FILE, evaluate_run
    from gps.progress import ProgressDisplay

    if not args.initial_joint_noise >= 0:
        raise UserError(f"--initial-joint-noise must be non-negative, got {args.initial_joint_noise}")
    display = ProgressDisplay(quiet=args.quiet)
    with display.phase("evaluating"):
        record = evaluate_run(args.run_dir, conditions=args.conditions, episodes=args.episodes, seed=args.seed,
                              initial_joint_noise=args.initial_joint_noise, video=args.video, camera=args.camera)
    display.evaluation(record)
    display.message(f"wrote {args.run_dir / EVAL_FILE}" + (f" and {args.video}" if args.video else ""))


def _command_export(args) -> None:
    from gps.evaluation import export_run

    path = export_run(args.run_dir, args.out)
    if not args.quiet:
        print(f"wrote {path} (TorchScript; load with torch.jit.load, normalisation included)")


COMMANDS = {"run": _command_run, "resume": _command_resume, "eval": _command_eval, "export": _command_export}


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
        COMMANDS[args.command](args)
    except UserError as error:
        if debug:
            raise
        print(f"gps: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RunError as error:
        if debug:
            raise
        print(f"gps: run failed: {error}", file=sys.stderr)
        return EXIT_RUN_FAILED
    except KeyboardInterrupt:
        print("gps: interrupted; completed iterations are saved (continue with 'gps resume RUN_DIR')",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
