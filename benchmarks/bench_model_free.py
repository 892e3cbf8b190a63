"""Model-free baselines against GPS: env steps to bring every ``arm_reach`` condition within 5 cm.

Stable-Baselines3's SAC and PPO train on ``gps/PandaReach-v0`` (``agents/gym_env.py``: arm_reach's
4 training conditions, one drawn per episode, T = 100 steps of 50 ms, reward = −the task's per-step
cost, the observation the state GPS's policies see). Both run with SB3's defaults and no changes:
SAC with a 10⁶-transition replay buffer, 256-sample batches, one gradient step per env step,
learning rate 3·10⁻⁴, γ = 0.99, automatic entropy tuning, 100 random steps first; PPO with 2048-step
rollouts, 10 epochs of 64-sample batches, learning rate 3·10⁻⁴, γ = 0.99, GAE λ = 0.95, clip 0.2.
Both MLPs are SB3's default sizes (SAC 256-256, PPO 64-64). The episode ends only by truncation at T
(the time limit), which SB3's buffers bootstrap through.

Every ``--eval-every`` env steps the deterministic policy (SAC's mean action, PPO's mean) runs one
episode from each training condition; a condition succeeds when the task's success test passes (the
tool centre point ends within 5 cm of the target, ``info["is_success"]``), and the evaluation records
each condition's final distance. Training stops at success — every condition succeeding on two
evaluations in a row — or at ``--steps``. "Env steps to success" is the env steps of the first of
those two evaluations. The evaluation episodes are not counted as training steps.

GPS's figures come from runs of ``experiments/arm_reach`` (TrajOpt, 12 iterations) and
``experiments/arm_reach_mdgps`` (MDGPS, 15 iterations), made here (``gps run … --seed SEED``, a few
minutes) or read from given run folders (``--trajopt-run``, ``--mdgps-run``). Their env steps are
``metrics.jsonl``'s ``env_steps_total`` (iterations × conditions × samples × T, the training rollouts
only). TrajOpt's condition succeeds at an iteration when every one of its samples (noisy rollouts of
the local controller) passes the success test (``success_rate`` = 1); MDGPS's when the global
policy's noiseless rollout does (``policy_success_rate``), the counterpart of the deterministic
evaluation above. The same two-in-a-row rule gives their env steps to success. Note that
``arm_reach_mdgps`` trains its policy on 16 targets, not arm_reach's 4: its env steps cover four
times as many conditions.

Outputs under ``--out``: ``curve_<algorithm>.jsonl`` (one line per evaluation, written as it goes, so
a cut-off run leaves its curve), ``trajopt/`` and ``mdgps/`` (the GPS runs), ``summary.json`` and
``success.png`` (success — the fraction of conditions within 5 cm — against env steps, all four
methods on one chart, log-scaled steps). ``--report-only`` trains and runs nothing: it reads what
``--out`` holds and prints and plots it.

Usage:
    python benchmarks/bench_model_free.py [--algorithms sac,ppo] [--steps 200000] [--seed 0]
        [--eval-every 5000] [--out DIR] [--trajopt-run RUN] [--mdgps-run RUN] [--no-gps] [--report-only]

It first prints the env's cost per ``env.step`` (2000 random actions). Long runs: ``OMP_NUM_THREADS=1``;
the script sets torch to one thread (``--threads``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from anywhere: the project's packages
    sys.path.insert(0, str(ROOT))

ENV_ID = "gps/PandaReach-v0"
ALGORITHMS = ("sac", "ppo")
GPS_METHODS = {  # name: (experiment, per-condition success key of metrics.jsonl)
    "trajopt": ("arm_reach", "success_rate"),
    "mdgps": ("arm_reach_mdgps", "policy_success_rate"),
}
LABELS = {"sac": "SAC (SB3 defaults)", "ppo": "PPO (SB3 defaults)", "trajopt": "TrajOpt (arm_reach)",
          "mdgps": "MDGPS policy (arm_reach_mdgps, 16 targets)"}


@dataclass(frozen=True)
class Evaluation:
    """One evaluation of a method: its env steps so far and, per condition, success and final distance.

    Args:
        env_steps: training env steps before this evaluation.
        success: per condition, whether it passed the task's success test, (n_conditions,).
        final_distance: per condition, the tool centre point's final distance to its target, metres
            (nan where the record has none).
        seconds: wall-clock seconds since training began (0 where unknown).
    """

    env_steps: int
    success: tuple[bool, ...]
    final_distance: tuple[float, ...]
    seconds: float = 0.0

    @property
    def fraction(self) -> float:
        """The fraction of conditions that succeed."""
        return float(np.mean(self.success))

    def to_json(self) -> dict:
        return {"env_steps": self.env_steps, "success": list(self.success),
                "final_distance": list(self.final_distance), "fraction": self.fraction,
                "seconds": self.seconds}

    @classmethod
    def from_json(cls, record: dict) -> "Evaluation":
        return cls(env_steps=int(record["env_steps"]), success=tuple(bool(s) for s in record["success"]),
                   final_distance=tuple(float(d) for d in record["final_distance"]),
                   seconds=float(record.get("seconds", 0.0)))


def evaluate_conditions(env, predict: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """One episode of ``predict`` from each training condition of a :class:`agents.gym_env.GPSTaskEnv`.

    Args:
        env: the environment (unwrapped or wrapped; its ``unwrapped.agent.n_conditions`` are run).
        predict: observation → action in [−1, 1]^dU (a deterministic policy).

    Returns:
        success (n_conditions,) bool, the task's success test at the last step; final_distance
        (n_conditions,), metres, from the last step's ``info``.
    """
    n_conditions = env.unwrapped.agent.n_conditions
    success = np.zeros(n_conditions, dtype=bool)
    distance = np.zeros(n_conditions)
    for condition in range(n_conditions):
        observation, _ = env.reset(options={"condition": condition})
        truncated = terminated = False
        while not (truncated or terminated):
            observation, _, terminated, truncated, info = env.step(predict(observation))
        success[condition] = info["is_success"]
        distance[condition] = info["final_distance"]
    return success, distance


def time_env_step(steps: int = 2000, seed: int = 0) -> float:
    """Milliseconds per ``env.step`` of :data:`ENV_ID` with uniformly random actions (resets not timed)."""
    import gymnasium

    import agents.gym_env  # noqa: F401  (registers the environments)

    env = gymnasium.make(ENV_ID)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (steps, env.action_space.shape[0])).astype(np.float32)
    env.reset(seed=seed)
    elapsed = 0.0
    for action in actions:
        started = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - started
        if terminated or truncated:
            env.reset()
    env.close()
    return 1e3 * elapsed / steps


def steps_to_success(curve: list[Evaluation], in_a_row: int = 2) -> int | None:
    """The env steps of the first of ``in_a_row`` consecutive evaluations at which every condition
    succeeds; None if there are none."""
    run = 0
    for i, evaluation in enumerate(curve):
        run = run + 1 if all(evaluation.success) else 0
        if run == in_a_row:
            return curve[i - in_a_row + 1].env_steps
    return None


def make_model(algorithm: str, env, seed: int, overrides: dict | None = None):
    """SB3's ``algorithm`` ("sac" or "ppo") with its defaults on ``env``, but for ``overrides`` (keyword
    arguments of SB3's constructor; the benchmark gives none, the smoke test shrinks buffers and batches)."""
    from stable_baselines3 import PPO, SAC

    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {list(ALGORITHMS)}, got {algorithm!r}")
    cls = SAC if algorithm == "sac" else PPO
    return cls("MlpPolicy", env, seed=seed, verbose=0, device="cpu", **(overrides or {}))


def train(algorithm: str, steps: int, seed: int, eval_every: int, curve_path: Path | None = None,
          stop_at_success: bool = True, log: Callable[[str], None] = print,
          overrides: dict | None = None) -> list[Evaluation]:
    """Train SB3's ``algorithm`` on :data:`ENV_ID`, evaluating every ``eval_every`` env steps.

    Each evaluation is appended to ``curve_path`` (JSON lines) as it is made. Training ends after
    ``steps`` env steps or, with ``stop_at_success``, once every condition succeeds on two
    evaluations in a row. ``overrides`` go to :func:`make_model`.

    Returns:
        the evaluations, in order (the first at 0 steps, before any training).
    """
    import gymnasium
    from stable_baselines3.common.callbacks import BaseCallback

    import agents.gym_env  # noqa: F401  (registers the environments)

    if steps < 1 or eval_every < 1:
        raise ValueError(f"steps and eval_every must be positive, got {steps} and {eval_every}")
    env = gymnasium.make(ENV_ID)
    eval_env = gymnasium.make(ENV_ID)
    eval_env.reset(seed=seed + 10_000)
    model = make_model(algorithm, env, seed, overrides)
    curve: list[Evaluation] = []
    started = time.perf_counter()
    if curve_path is not None:
        curve_path.parent.mkdir(parents=True, exist_ok=True)
        curve_path.write_text("")

    def evaluate(env_steps: int) -> bool:
        """Record one evaluation; True when training should stop."""
        success, distance = evaluate_conditions(
            eval_env, lambda observation: model.predict(observation, deterministic=True)[0])
        evaluation = Evaluation(env_steps, tuple(success.tolist()), tuple(distance.tolist()),
                                time.perf_counter() - started)
        curve.append(evaluation)
        if curve_path is not None:
            with curve_path.open("a") as stream:
                stream.write(json.dumps(evaluation.to_json()) + "\n")
        log(f"{algorithm} {env_steps:>8} steps {evaluation.seconds:>7.0f} s  success {evaluation.fraction:4.0%}  "
            f"final distance [cm] {' '.join(f'{100 * d:5.1f}' for d in distance)}")
        return stop_at_success and steps_to_success(curve) is not None

    class Evaluate(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_evaluation = eval_every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_evaluation:
                self.next_evaluation += eval_every
                return not evaluate(self.num_timesteps)
            return True

    if not evaluate(0):
        model.learn(total_timesteps=steps, callback=Evaluate())
        if curve[-1].env_steps < model.num_timesteps:
            evaluate(model.num_timesteps)
    env.close()
    eval_env.close()
    return curve


def read_curve(path: Path) -> list[Evaluation]:
    """The evaluations of a ``curve_<algorithm>.jsonl`` written so far (a half-written last line is skipped)."""
    curve = []
    for line in path.read_text().splitlines() if path.is_file() else []:
        try:
            curve.append(Evaluation.from_json(json.loads(line)))
        except (json.JSONDecodeError, KeyError):
            break
    return curve


def gps_curve(run_dir: Path, success_key: str) -> list[Evaluation]:
    """A GPS run's ``metrics.jsonl`` as evaluations: per iteration, its ``env_steps_total`` and per condition
    ``success_key`` = 1 (every sample of the iteration passes the success test)."""
    path = run_dir / "metrics.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} has no metrics.jsonl")
    distance_key = success_key.replace("success_rate", "final_distance")
    curve = []
    for line in path.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            break
        if success_key not in record:
            raise KeyError(f"{path} has no {success_key!r} (is it a run of the right algorithm?)")
        rates = record[success_key]
        distances = record.get(distance_key, [float("nan")] * len(rates))
        curve.append(Evaluation(int(record["env_steps_total"]), tuple(rate >= 1.0 for rate in rates),
                                tuple(float(d) for d in distances),
                                float(record.get("seconds", {}).get("total", 0.0))))
    return curve


def run_gps(method: str, seed: int, run_dir: Path, log: Callable[[str], None] = print) -> Path:
    """``gps run experiments/<experiment> --seed SEED --out RUN_DIR`` in its own process."""
    experiment = ROOT / "experiments" / GPS_METHODS[method][0]
    command = [sys.executable, "-m", "gps.cli", "--quiet", "run", str(experiment), "--seed", str(seed),
               "--out", str(run_dir)]
    started = time.perf_counter()
    environment = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    result = subprocess.run(command, cwd=ROOT, env=environment, capture_output=True, text=True)
    if result.returncode != 0:
        last = result.stderr.strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"{' '.join(command)} exited {result.returncode}: {last[0]}")
    log(f"{method}: {experiment.name} seed {seed} in {time.perf_counter() - started:.0f} s -> {run_dir}")
    return run_dir


def summarise(curves: dict[str, list[Evaluation]]) -> dict:
    """Per method: env steps to success (None if never), the best fraction reached and where, the
    smallest worst-condition final distance and where, the last evaluation's env steps and final distances; and SAC's and PPO's ratios to each GPS method."""
    summary: dict = {}
    for name, curve in curves.items():
        if not curve:
            continue
        best = max(curve, key=lambda e: (e.fraction, -e.env_steps))
        closest = min(curve, key=lambda e: (max(e.final_distance), e.env_steps))
        summary[name] = {"steps_to_success": steps_to_success(curve), "best_fraction": best.fraction,
                         "best_at": best.env_steps, "closest_worst_distance": max(closest.final_distance),
                         "closest_at": closest.env_steps, "last_steps": curve[-1].env_steps,
                         "last_final_distance": list(curve[-1].final_distance),
                         "evaluations": len(curve), "seconds": curve[-1].seconds if name in ALGORITHMS else
                         sum(e.seconds for e in curve)}
    ratios = {}
    for model_free in ALGORITHMS:
        for gps in GPS_METHODS:
            if model_free in summary and gps in summary and summary[gps]["steps_to_success"]:
                steps = summary[model_free]["steps_to_success"]
                bound = steps is None  # never succeeded: the ratio is at least the steps it ran / GPS's
                value = (summary[model_free]["last_steps"] if bound else steps) / summary[gps]["steps_to_success"]
                ratios[f"{model_free}/{gps}"] = {"ratio": value, "lower_bound": bound}
    summary["ratios"] = ratios
    return summary


def print_summary(summary: dict, cores: int) -> None:
    print(f"\nenv steps until every condition ends within 5 cm (two evaluations in a row; this machine: {cores} cores);"
          "\nbest: the largest fraction of conditions within 5 cm; worst: the smallest final distance of the worst condition")
    print(f"{'method':>8} {'to success':>11} {'best':>5} {'at steps':>9} {'worst [cm]':>10} {'at steps':>9} "
          f"{'ran to':>9} {'seconds':>8}  last final distances [cm]")
    for name in (*ALGORITHMS, *GPS_METHODS):
        if name not in summary:
            continue
        s = summary[name]
        to_success = "-" if s["steps_to_success"] is None else str(s["steps_to_success"])
        distances = " ".join(f"{100 * d:.1f}" for d in s["last_final_distance"][:16])
        print(f"{name:>8} {to_success:>11} {s['best_fraction']:>5.0%} {s['best_at']:>9} "
              f"{100 * s['closest_worst_distance']:>10.1f} {s['closest_at']:>9} {s['last_steps']:>9} "
              f"{s['seconds']:>8.0f}  {distances}")
    for key, ratio in summary["ratios"].items():
        prefix = "≥ " if ratio["lower_bound"] else ""
        note = " (never succeeded: the env steps it ran over GPS's)" if ratio["lower_bound"] else ""
        print(f"ratio of env steps to success {key}: {prefix}{ratio['ratio']:.1f}{note}")


def plot(curves: dict[str, list[Evaluation]], path: Path) -> None:
    """Success (fraction of conditions within 5 cm) against env steps, one line per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(8, 4.5))
    for name, curve in curves.items():
        trained = [e for e in curve if e.env_steps > 0]  # the untrained evaluation has no place on a log axis
        if trained:
            axes.step([e.env_steps for e in trained], [e.fraction for e in trained], where="post", marker=".",
                      label=LABELS[name])
    axes.set_xscale("log")
    axes.set_xlim(left=1e3)
    axes.set_xlabel("env steps (training rollouts)")
    axes.set_ylabel("fraction of conditions within 5 cm")
    axes.set_ylim(-0.03, 1.03)
    axes.set_title(f"{ENV_ID}: success against env steps")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(loc="upper left", fontsize=8)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)


def parse_algorithms(text: str) -> list[str]:
    names = [name for name in text.split(",") if name]
    unknown = [name for name in names if name not in ALGORITHMS]
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown algorithm(s) {', '.join(unknown)}; choose from {', '.join(ALGORITHMS)}")
    return names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithms", type=parse_algorithms, default=list(ALGORITHMS),
                        help="model-free methods to train, comma-separated ('' for none)")
    parser.add_argument("--steps", type=int, default=200_000, help="env-step budget of each model-free method")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=5_000, help="env steps between evaluations")
    parser.add_argument("--out", type=Path, help="output folder (default: a new temporary folder)")
    parser.add_argument("--trajopt-run", type=Path, help="read this arm_reach run instead of running one")
    parser.add_argument("--mdgps-run", type=Path, help="read this arm_reach_mdgps run instead of running one")
    parser.add_argument("--no-gps", action="store_true", help="leave out GPS's methods (unless a run is given)")
    parser.add_argument("--report-only", action="store_true",
                        help="train and run nothing: report the curves and runs --out holds")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.eval_every < 1:
        parser.error("--steps and --eval-every must be positive")
    if args.report_only and args.out is None:
        parser.error("--report-only needs --out")
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_model_free_"))
    out.mkdir(parents=True, exist_ok=True)
    cores = os.cpu_count() or 1
    print(f"{ENV_ID}: {', '.join(args.algorithms) or 'no model-free method'}, {args.steps} env steps at most, "
          f"evaluated every {args.eval_every}, seed {args.seed}; {cores} cores, torch threads {args.threads}; "
          f"output in {out}", flush=True)

    import torch

    torch.set_num_threads(args.threads)
    if not args.report_only:
        print(f"env.step: {time_env_step():.3f} ms (mean of 2000 random-action steps)", flush=True)
    log = lambda line: print(line, flush=True)  # noqa: E731
    curves: dict[str, list[Evaluation]] = {}
    for algorithm in args.algorithms if not args.report_only else ():
        curves[algorithm] = train(algorithm, args.steps, args.seed, args.eval_every, out / f"curve_{algorithm}.jsonl",
                                  log=log)
    for method, (_, success_key) in GPS_METHODS.items():
        given = getattr(args, f"{method}_run")
        run_dir = given or out / method
        if given is None and not args.report_only and not args.no_gps and not (run_dir / "metrics.jsonl").is_file():
            run_gps(method, args.seed, run_dir, log)
        if (run_dir / "metrics.jsonl").is_file():
            curves[method] = gps_curve(run_dir, success_key)
        elif given is not None:
            parser.error(f"--{method}-run {given} has no metrics.jsonl")
    for algorithm in ALGORITHMS:  # read last: another invocation may be training into the same folder
        if algorithm not in curves and (out / f"curve_{algorithm}.jsonl").is_file():
            curves[algorithm] = read_curve(out / f"curve_{algorithm}.jsonl")
    curves = {name: curves[name] for name in (*ALGORITHMS, *GPS_METHODS) if name in curves}
    summary = summarise(curves)
    summary.update({"env": ENV_ID, "seed": args.seed, "steps_budget": args.steps, "eval_every": args.eval_every,
                    "cores": cores})
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print_summary(summary, cores)
    plot(curves, out / "success.png")
    print(f"chart: {out / 'success.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
