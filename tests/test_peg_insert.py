"""The peg insertion task: its scene and state, its metrics and success test, and a short TrajOpt run."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from agents.panda.kinematics import PandaKinematics
from agents.panda.peg import HOLE_DEPTH, HOLE_HALF_WIDTH, PandaPegConfig, PegTaskConfig
from agents.panda.peg_conditions import INSERTED, PEG_POINTS, PEG_RADIUS, TEST_HOLES, TRAINING_HOLES
from gps.cli import main
from gps.samples import SampleBatch
from tests.run_records import experiment_folder, run_experiment, straight_and_resumed


class ZeroTorque:
    def act(self, t, x, noise, observation=None):
        return np.zeros(7)


@pytest.fixture(scope="module")
def task():
    return PegTaskConfig(agent=PandaPegConfig(T=10)).build()


def test_the_peg_replaces_the_fingers_and_the_hole_is_a_mocap_body(task):
    model = task.agent.physics.model.ptr
    assert (model.nq, model.nv, model.nu, model.nmocap) == (7, 7, 7, 1)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "panda_leftfinger") < 0
    peg = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "peg")
    assert model.geom_contype[peg] == 1 and model.geom_friction[peg, 0] > 0  # it touches the blocks and table
    blocks = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"hole_block{i}") for i in range(4)]
    assert all(model.geom_conaffinity[b] == 1 for b in blocks)
    assert task.layout.fields == (("joint_pos", 7), ("joint_vel", 7), ("ee_points", 6), ("ee_point_vel", 6))


def test_initial_states_hold_the_peg_upright_above_each_hole(task):
    kinematics = PandaKinematics(PEG_POINTS)
    for c, condition in enumerate(task.agent.config.conditions):
        x0 = task.initial_state(c)
        points = x0[task.layout["ee_points"]].reshape(2, 3)
        # pinocchio's points of the same joint angles, relative to the hole's bottom and the inserted pose
        expected = kinematics.ee_points(np.array(condition.initial_qpos)) - condition.hole_bottom - INSERTED
        np.testing.assert_allclose(points, expected, atol=1e-9)
        np.testing.assert_allclose(points[0], points[1], atol=1e-5)  # the upper point straight above the tip
        assert points[0, 2] > HOLE_DEPTH  # above the rim
    train, test = np.array(TRAINING_HOLES), np.array(TEST_HOLES)
    assert np.linalg.norm(test[:, None] - train[None], axis=-1).min() >= 0.03


class PushDown:
    """A task-space PD on the peg tip (torques Jᵀ f, pinocchio's Jacobian) towards the point at the hole
    bottom's height straight below where the tip starts."""

    def __init__(self):
        self.kinematics = PandaKinematics(PEG_POINTS)
        self.goal = None

    def act(self, t, x, noise, observation=None):
        tip, velocity = x[14:17], x[20:23]  # relative to the hole's bottom, m and m/s
        if t == 0:
            self.goal = np.array([tip[0], tip[1], 0.0])
        _, jacobian = self.kinematics.points_and_jacobian(x[:7])
        force = 200.0 * (self.goal - tip) - 40.0 * velocity  # N
        return jacobian[:3].T @ force - 2.0 * x[7:14]


def test_the_peg_cannot_pass_through_the_blocks(task):
    """Driven straight down by a stiff PD, the peg swings a few mm sideways, lands on the rim of the
    bore and stays on it: without contacts the PD would take the tip to the hole's bottom."""
    agent = task.agent
    held = agent.sample(ZeroTorque(), 0, np.zeros((1, agent.T, 7)))
    assert np.abs(held.X[0, -1, :7] - held.X[0, 0, :7]).max() < 1e-3  # gravity compensated: it holds still
    pushed = PegTaskConfig(agent=PandaPegConfig(T=40, conditions=task.agent.config.conditions[:1])).build()
    batch = pushed.agent.sample(PushDown(), 0, np.zeros((1, 40, 7)))
    tip = batch.X[0, :, 14:17]  # relative to the hole's bottom, metres
    assert tip[:, 2].min() > HOLE_DEPTH - 0.002  # never below the rim...
    assert np.abs(tip[-1, :2]).max() + PEG_RADIUS > HOLE_HALF_WIDTH  # ...because the peg overlaps a block
    assert tip[-1, 2] < HOLE_DEPTH + 0.002  # and it does reach the rim, rather than stop short of it
    assert not pushed.success(batch)[0]


def test_metrics_and_success_from_the_tip_position(task):
    tips = np.array([[0.0, 0.0, 0.005],  # fully inserted: success
                     [0.0, 0.0, 0.03],  # 2 cm deep
                     [HOLE_HALF_WIDTH + 0.01, 0.0, 0.0]])  # beside the bore, at the bottom's height: no depth
    X = np.zeros((3, 2, task.agent.dX))
    X[:, -1, task.layout["ee_points"].start:task.layout["ee_points"].start + 3] = tips
    batch = SampleBatch(X=X, U=np.zeros((3, 2, 7)), noise=np.zeros((3, 2, 7)), layout=task.layout)
    metrics = task.metrics(batch)
    np.testing.assert_allclose(metrics["tip_distance"], np.linalg.norm(tips, axis=1))
    np.testing.assert_allclose(metrics["insertion_depth"], [HOLE_DEPTH - 0.005, HOLE_DEPTH - 0.03, 0.0])
    assert task.success(batch).tolist() == [True, False, False]


def test_a_short_peg_run_records_its_metrics_and_success(tmp_path):
    exp = experiment_folder(tmp_path, "peg_insert", "traj_opt", 2, {"task.samples_per_condition": 2, "task.agent.T": 30})
    run_dir = tmp_path / "run"
    records = run_experiment(exp, run_dir)
    assert len(records) == 2
    for record in records:
        assert len(record["tip_distance"]) == len(record["insertion_depth"]) == len(record["success_rate"]) == 4
        assert all(0.0 <= depth <= HOLE_DEPTH for depth in record["insertion_depth"])
        assert all(rate in (0.0, 0.5, 1.0) for rate in record["success_rate"])
    assert records[0]["success_rate"] == [0.0] * 4  # the initial controllers hold the peg above the holes
    for name in ("tip_distance.png", "insertion_depth.png", "success_rate.png", "paths.png"):
        assert (run_dir / "plots" / name).stat().st_size > 1000


def test_the_joint_centring_term_is_the_panda_one_shared_with_the_reach(task):
    """Off by default; when on, the cost gains a term 0.5 w Σ((q − mid)/half-range)², built by the same
    function as the reach task's term."""
    from agents.panda.agent import joint_centring_cost
    from agents.panda.model import urdf_joint_limits
    from agents.panda.reach import PandaReachConfig, ReachTaskConfig

    assert len(task.cost.terms) == 3
    centred = PegTaskConfig(agent=PandaPegConfig(T=10), joint_centring_weight=2.0).build()
    lower, upper = urdf_joint_limits()
    X = np.zeros((1, 10, task.agent.dX))
    X[0, :, :7] = np.array(task.agent.config.conditions[0].initial_qpos)
    batch = SampleBatch(X=X, U=np.zeros((1, 10, 7)), noise=np.zeros((1, 10, 7)), layout=task.layout)
    expected = 0.5 * 2.0 * np.sum(((X[0, 0, :7] - (lower + upper) / 2) / ((upper - lower) / 2)) ** 2)
    assert len(centred.cost.terms) == 4
    np.testing.assert_allclose(centred.cost.terms[-1][0].evaluate(batch).l, expected, rtol=1e-10)
    assert expected > 0.01
    reach = ReachTaskConfig(agent=PandaReachConfig(T=10), joint_centring_weight=2.0).build()
    reach_term, peg_term = reach.cost.terms[-1][0], centred.cost.terms[-1][0]
    assert reach_term.config == peg_term.config == joint_centring_cost(2.0).config
    with pytest.raises(ValueError, match="joint_centring_weight"):
        PegTaskConfig(joint_centring_weight=-1.0)


def test_the_joint_velocity_term_penalises_every_joint_at_every_step(task):
    damped = PegTaskConfig(agent=PandaPegConfig(T=10), joint_velocity_weight=3.0).build()
    assert len(damped.cost.terms) == 4
    X = np.zeros((2, 10, task.agent.dX))
    X[1, :, 7:14] = np.linspace(-1.0, 1.0, 7)  # rad/s; joint angles play no part
    X[1, :, :7] = 0.3
    batch = SampleBatch(X=X, U=np.zeros((2, 10, 7)), noise=np.zeros((2, 10, 7)), layout=task.layout)
    expansion = damped.cost.terms[-1][0].evaluate(batch)
    np.testing.assert_allclose(expansion.l, [[0.0] * 10, [0.5 * 3.0 * np.sum(np.linspace(-1.0, 1.0, 7) ** 2)] * 10])
    np.testing.assert_allclose(expansion.lx[1, 0, 7:14], 3.0 * np.linspace(-1.0, 1.0, 7))
    assert not expansion.lx[..., :7].any() and not expansion.lx[..., 14:].any()
    with pytest.raises(ValueError, match="joint_velocity_weight"):
        PegTaskConfig(joint_velocity_weight=float("nan"))


def _peg_conditions_literal(conditions) -> str:
    return json.dumps([{"initial_qpos": list(c.initial_qpos), "hole": list(c.hole)} for c in conditions])


def test_the_mdgps_policy_trains_and_is_evaluated_on_held_out_holes(tmp_path):
    """experiments/peg_insert_mdgps, shortened (2 of its 8 holes, 20 steps, 20 S-step gradient steps):
    the policy's metrics are recorded and ``gps eval`` runs it on held-out holes, which stay at least
    3 cm from every training hole."""
    from pathlib import Path

    import hyperparams.peg_insert_mdgps as mdgps

    holes, held_out = np.array(mdgps.HOLES), np.array([c.hole for c in mdgps.task.test_conditions])
    assert len(mdgps.task.agent.conditions) == len(holes) == 8
    assert np.linalg.norm(held_out[:, None] - holes[None], axis=-1).min() >= 0.03
    experiment = Path(__file__).resolve().parents[1] / "experiments" / "peg_insert_mdgps"
    run_dir = tmp_path / "run"
    overrides = [f"task.agent.conditions={_peg_conditions_literal(mdgps.task.agent.conditions[:2])}",
                 f"task.test_conditions={_peg_conditions_literal(mdgps.task.test_conditions[:2])}",
                 "task.agent.T=20", "task.samples_per_condition=2", "algorithm.policy.sstep.iterations=20",
                 "algorithm.policy.sstep.batch_size=32"]
    args = ["--quiet", "run", str(experiment), "--iterations", "1", "--out", str(run_dir)]
    for override in overrides:
        args += ["--set", override]
    assert main(args) == 0
    record = json.loads((run_dir / "metrics.jsonl").read_text().splitlines()[0])
    for key in ("policy_tip_distance", "policy_insertion_depth", "policy_success_rate", "policy_cost"):
        assert len(record[key]) == 2, key
    assert main(["--quiet", "eval", str(run_dir), "--conditions", "test", "--episodes", "1"]) == 0
    evaluation = json.loads((run_dir / "eval.json").read_text())
    assert 0.0 <= evaluation["overall"]["success_rate"] <= 1.0


def test_an_interrupted_peg_run_resumes_bit_identically(tmp_path):
    exp = tmp_path / "exp"
    exp.mkdir()
    (exp / "experiment.toml").write_text('task = "peg_insert"\nalgorithm = "traj_opt"\niterations = 3\n'
                                         '[set]\n"task.samples_per_condition" = 2\n"task.agent.T" = 30\n')
    straight, resumed, _ = straight_and_resumed(tmp_path, exp, 3)
    final = "checkpoints/iteration_0002/state.npz"
    with np.load(straight / final) as a, np.load(resumed / final) as b:
        assert sorted(a.files) == sorted(b.files)
        assert all(np.array_equal(a[key], b[key]) for key in a.files)


def test_peg_conditions_are_solved_once_per_process():
    from agents.panda.peg_conditions import TRAINING_HOLES, default_peg_conditions, peg_conditions

    first = default_peg_conditions()
    assert default_peg_conditions() is first
    assert peg_conditions([list(hole) for hole in TRAINING_HOLES], [(0.0, 0.0, 0.14)] * 4) is first
