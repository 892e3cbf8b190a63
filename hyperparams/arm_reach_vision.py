"""Hyperparameters of arm_reach_vision: MDGPS distils the Panda reach into a visuomotor (image) policy.

The task: the arm and costs of arm_reach, but every target lies on the horizontal plane
z = 0.30 m (like objects on a table), x 0.35–0.55 m, |y| < 0.25 m. One fixed camera cannot tell
where along its ray a point lies; with the targets on a known plane the target's position in the
image determines it. Training conditions are 16 such targets (seed 7), each reachable by inverse
kinematics from its initial configuration (the 4 initial configurations of arm_reach in turn); the
8 held-out test conditions (seed 1234, ``gps eval --conditions test``) lie at least 3 cm from every
training target.

What each part sees: the local controllers (C-step) use the full state — joint angles and
velocities and the end-effector points relative to the target. The global policy sees the 48×48
RGB image of the fixed ``workspace`` camera, the joint angles and velocities, and what the arm's own
kinematics makes of them: the end-effector points' world positions (``ee_world_points``, read
because ``world_points`` is on) and velocities (the target is fixed, so ``ee_point_vel`` is that
velocity). It never sees the target's position or the points relative to it; the target reaches it
only through the image.

The network is a conv net with a spatial-softmax layer (three 16-channel 3×3 convolutions, the first
with stride 2, so 24×24 feature maps and 16 keypoints) that first estimates the end-effector points
relative to the target (``predicted_state``) from the keypoints and its observed state — an MLP plus
a linear map of the observed state, so that the estimate can be the points' world positions, carried
exactly, minus where the image puts the target — and a (128, 128) head that acts on that estimate
and the observed state alone, like arm_reach_mdgps's state policy. The estimate is regressed at every
S-step on the S-step's rows and on 2000 scenes with the target anywhere on the table plane and the
arm on its way to it (``ReachTask.random_scenes``: rendered images and states, no rollouts), after
500 steps of pretraining on them at the first S-step: the simulated counterpart of the labelled
images of random scenes with which Levine et al. (2016) pretrain their visual layers. Trained on the
16 training targets' rollouts alone, the keypoints learn to tell those targets apart rather than to
find the target wherever it is, and MDGPS's step rule then shrinks the controllers' steps to its
floor while the policy lags them (benchmarks/bench_vision_diagnosis.py shows both for a run).

The S-step takes at most 1000 gradient steps (batch 64 rows and 32 scenes) per iteration, and stops
once its loss on a tenth of its rows, held out of its minibatches, has not fallen by 1 % in two checks
50 steps apart (``SStepConvergence``): the warm-started policy of a later iteration needs far fewer
steps than the first, and the S-step is most of a run's time. It runs on 1 torch thread:
on a small machine shared with the software renderer, 2 threads are several times slower, and so
are the per-step policy rollouts (``policy_eval``, ``gps eval``), which the runner and ``gps eval``
run single-threaded (``gps.threads.single_threaded``). 5 samples per condition come from the local
controllers (off-policy).
"""

import dataclasses

from agents.camera import CameraConfig
from agents.panda.conditions import planar_reach_conditions
from gps.policy_opt import SStepConvergence
from hyperparams import arm_reach, arm_reach_mdgps, visuomotor_policy

#: The table plane and the region of it the targets are drawn from, metres (all in the camera's view).
PLANE_HEIGHT = 0.30
X_RANGE = (0.35, 0.55)
Y_RANGE = (-0.25, 0.25)
NUM_TRAIN = 16
NUM_TEST = 8
#: How far from its target a random scene's arm may be headed, metres (``ReachTaskConfig.scene_aim_spread``).
SCENE_AIM_SPREAD = 0.10

_train = planar_reach_conditions(NUM_TRAIN, seed=7, height=PLANE_HEIGHT, x_range=X_RANGE, y_range=Y_RANGE)
_test = planar_reach_conditions(NUM_TEST, seed=1234, height=PLANE_HEIGHT, x_range=X_RANGE, y_range=Y_RANGE,
                                min_separation=0.03, exclude=_train)

task = dataclasses.replace(
    arm_reach.task,
    agent=dataclasses.replace(arm_reach.task.agent, conditions=_train, camera=CameraConfig(height=48, width=48),
                              world_points=True),
    samples_per_condition=5,
    test_conditions=_test,
    scene_targets=((X_RANGE[0], Y_RANGE[0], PLANE_HEIGHT), (X_RANGE[1], Y_RANGE[1], PLANE_HEIGHT)),
    scene_aim_spread=SCENE_AIM_SPREAD,
)

algorithms = {
    # arm_reach_mdgps's MDGPS settings; only the policy differs.
    "mdgps": dataclasses.replace(
        arm_reach_mdgps.algorithms["mdgps"],
        policy=visuomotor_policy(world_points="ee_world_points", pretrain_iterations=500,
                                 convergence=SStepConvergence()),
    ),
}
