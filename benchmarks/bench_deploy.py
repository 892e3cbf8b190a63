"""Deploy a trained arm_reach_mdgps policy on franka-sim and compare it with its own ``gps eval``.

    python benchmarks/bench_deploy.py --run RUN_DIR             # a trained run
    python benchmarks/bench_deploy.py --seed 0 [--set K=V ...]   # trains experiments/arm_reach_franka first
    python benchmarks/bench_deploy.py --experiment experiments/arm_reach_mdgps --seed 0

Starts franka-sim (the Franka protocol server, in its own environment: ``make robot-sim-venv``)
on loopback with the project's Panda, deploys the run's policy through pylibfranka on each
training (or held-out) condition in turn (``gps deploy``'s code path), and prints, per condition and over all:
the final distance in franka-sim's own state against the same policy's simulated rollout
(``gps eval --conditions train``, or ``test`` with ``--conditions test``), success within the task's radius, the loop period p50/p99/max,
missed cycles, the largest commanded torque rate and any robot error. It also prints how far the
robot side's gravity compensation is from the project's pinocchio model: franka-sim's (MuJoCo's
gravcomp of the written model) and libfranka's own FR3 model (what a real FR3 compensates).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def train(experiment: Path, seed: int, overrides: list[str], out: Path) -> Path:
    from gps.cli import main

    sets = [item for override in overrides for item in ("--set", override)]
    status = main(["--quiet", "run", str(experiment), "--seed", str(seed), "--out", str(out), *sets])
    if status != 0:
        raise SystemExit(f"training failed with status {status}")
    return out


def simulated_distances(run_dir: Path, conditions: str) -> list[float]:
    """Each condition's final distance under the same policy in the training simulator."""
    from gps.api import load_run

    record = load_run(run_dir).evaluate(conditions=conditions, out=run_dir / f"eval_{conditions}.json")
    return [float(condition["mean_final_distance"]) for condition in record["per_condition"]]


def gravity_gaps(robot, samples: int = 200, seed: int = 0) -> dict:
    """Largest |g(q) difference| (N·m) over random joint angles between the project's pinocchio model
    and (a) franka-sim's gravity compensation of the written model, (b) libfranka's FR3 model."""
    import mujoco

    from agents.franka.sim_model import franka_sim_mjcf
    from agents.panda.kinematics import PandaKinematics
    from agents.panda.model import urdf_joint_limits

    model = mujoco.MjModel.from_xml_string(franka_sim_mjcf())
    data = mujoco.MjData(model)
    kinematics, fr3 = PandaKinematics(), robot.load_model()
    state = robot.read_once()
    state.O_ddP_O = [0.0, 0.0, -9.81]  # franka-sim publishes zero gravity; the model takes it from the state
    lower, upper = urdf_joint_limits()
    rng = np.random.default_rng(seed)
    sim_gap, fr3_gap, scale = 0.0, np.zeros(7), 0.0
    for _ in range(samples):
        q = rng.uniform(lower, upper)
        gravity = kinematics.gravity_torques(q)
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        sim_gap = max(sim_gap, float(np.abs(data.qfrc_gravcomp - gravity).max()))
        state.q = q.tolist()
        fr3_gap = np.maximum(fr3_gap, np.abs(np.array(fr3.gravity(state)) - gravity))
        scale = max(scale, float(np.abs(gravity).max()))
    return {"franka_sim": sim_gap, "libfranka_fr3": fr3_gap.tolist(), "largest_gravity_torque": scale}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, help="a trained arm_reach_mdgps run (default: train one)")
    parser.add_argument("--experiment", type=Path, default=ROOT / "experiments" / "arm_reach_franka",
                        help="the experiment to train (default: arm_reach_franka, arm_reach_mdgps within the "
                             "robot's joint speed limits)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run to train")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", type=Path, help="where a trained run goes (default: a temporary folder)")
    parser.add_argument("--report", type=Path, help="the deployment report (default: RUN_DIR/deploy.json)")
    parser.add_argument("--conditions", choices=("train", "test"), default="train",
                        help="the run's training conditions (default) or its held-out targets")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")

    from agents.franka.deployment import deploy_run, progress_line
    from agents.franka.robot_sim import DEFAULT_VENV, FrankaSimServer, RobotSimConfig, ensure_robot_sim_venv
    from gps.api import load_run

    run_dir = args.run
    if run_dir is None:
        import tempfile

        run_dir = args.out or Path(tempfile.mkdtemp(prefix="bench_deploy_")) / "run"
        started = time.perf_counter()
        train(args.experiment, args.seed, args.overrides, run_dir)
        print(f"trained {run_dir} in {time.perf_counter() - started:.0f} s")
    run = load_run(run_dir)
    agent = run.config.task.agent
    print(f"run {run_dir} (iteration {run.iteration}, {run.config.algorithm_name}); simulated arm: damping "
          f"{agent.joint_damping} N·m·s/rad, armature {agent.joint_armature} kg·m², step {agent.physics_timestep} s, "
          f"control period {agent.control_period} s")
    simulated = simulated_distances(run_dir, args.conditions)
    ensure_robot_sim_venv(DEFAULT_VENV)
    config = RobotSimConfig(arm=agent.scene())
    with FrankaSimServer(config, DEFAULT_VENV) as server:
        print(f"franka-sim on {server.host}, motion limits enforced; deploying {len(simulated)} conditions")
        record = deploy_run(run_dir, server.host, report_path=args.report, conditions=args.conditions,
                            on_condition=lambda report: print("  " + progress_line(report), flush=True))
        from agents.franka.deployment import connect

        gaps = gravity_gaps(connect(server.host))
    radius = record["summary"]["success_distance"]
    print("\ncondition  franka-sim final (cm)  simulated final (cm)  reached")
    for report in record["per_condition"]:
        final = report["final_distance"]
        shown = "   -  " if final is None else f"{final * 100:6.2f}"
        print(f"{report['condition']:9d}  {shown:>21}  {simulated[report['condition']] * 100:20.2f}  "
              f"{'yes' if report['success'] else 'no'}")
    s = record["summary"]
    sim_reached = sum(d < radius for d in simulated)
    print(f"\nreached within {radius * 100:g} cm: franka-sim {round(s['success_rate'] * s['conditions'])} of "
          f"{s['conditions']}, simulated {sim_reached} of {len(simulated)}")
    print(f"loop period: p50 {s['loop_period_ms_p50']:.3f} ms (median over conditions), p99 {s['loop_period_ms_p99']:.3f} "
          f"ms (worst condition), max {max(r['loop_period_ms']['max'] for r in record['per_condition']):.3f} ms; "
          f"missed cycles {s['missed_cycles']}; largest torque rate {s['max_torque_rate']:.0f} N·m/s")
    reflexes = [e for e in s["errors"] if "controller_torque_discontinuity" in e]
    print(f"robot errors: {len(s['errors'])} ({len(reflexes)} controller_torque_discontinuity); stops: {s['stopped'] or 'none'}")
    print(f"gravity compensation vs the pinocchio model (max over 200 random q, largest |g| "
          f"{gaps['largest_gravity_torque']:.1f} N·m): franka-sim {gaps['franka_sim']:.2e} N·m; libfranka's FR3 model "
          f"per joint {np.round(gaps['libfranka_fr3'], 2).tolist()} N·m")
    print(json.dumps({"summary": s, "gravity": gaps}, indent=None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
