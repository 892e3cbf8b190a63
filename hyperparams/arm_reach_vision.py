"""Hyperparameters of arm_reach_vision: MDGPS distils the Panda reach into a visuomotor (image) policy.

The task: the arm and costs of arm_reach, but every target lies on the horizontal plane
z = 0.30 m (like objects on a table), x 0.35–0.55 m, |y| < 0.25 m. One fixed camera cannot tell
where along its ray a point lies; with the targets on a known plane the target's position in the
image determines it. Training conditions are 16 such targets (seed 7), each reachable by inverse
kinematics from its initial configuration (the 4 initial configurations of arm_reach in turn); the
8 held-out test conditions (seed 1234, ``gps eval --conditions test``) lie at least 3 cm from every
training target.

What each part sees: the local controllers (C-step) use the full state — joint angles and
velocities and the end-effector points relative to the target. The global policy sees ONLY the
48×48 RGB image of the fixed ``workspace`` camera and the joint angles and velocities; the
target position reaches it only through the image (a conv net with a spatial-softmax layer,
whose keypoints must find the red target sphere).

Sizes are chosen so the run (20 iterations, experiments/arm_reach_vision) fits well inside 30
minutes on 2 CPU cores: 48×48 images, three 16-channel 3×3 convolutions (the first with stride 2,
so 24×24 feature maps and 16 keypoints), a (128, 128) head, batch 64, 1000 S-step gradient steps
per iteration on 1 torch thread (≈17–22 ms per step; 2 threads are several times slower on a
shared 2-core machine), 5 samples per condition from the local controllers (off-policy).
Measured (seed 0, 15 iterations, load ≈2–4): ≈45 s per iteration, of which S-step ≈22 s,
sampling with rendering ≈10.5 s, policy evaluation ≈3.3 s, policy linearisation ≈2.6 s,
dynamics ≈2.2 s, C-step ≈0.7 s. The runner and ``gps eval`` run torch on one thread
(``gps.threads.single_threaded``): with torch's default of 2, the per-step policy rollouts
(``policy_eval``, ``gps eval``) were ~9x slower, contending with the software renderer.
"""

import dataclasses

from agents.camera import CameraConfig
from agents.panda.conditions import planar_reach_conditions
from gps.algorithms.global_policy import GlobalPolicyConfig
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.trainer import SStepConfig
from hyperparams import arm_reach, arm_reach_mdgps

#: The table plane and the region of it the targets are drawn from, metres (all in the camera's view).
PLANE_HEIGHT = 0.30
X_RANGE = (0.35, 0.55)
Y_RANGE = (-0.25, 0.25)
NUM_TRAIN = 16
NUM_TEST = 8

_train = planar_reach_conditions(NUM_TRAIN, seed=7, height=PLANE_HEIGHT, x_range=X_RANGE, y_range=Y_RANGE)
_test = planar_reach_conditions(NUM_TEST, seed=1234, height=PLANE_HEIGHT, x_range=X_RANGE, y_range=Y_RANGE,
                                min_separation=0.03, exclude=_train)

task = dataclasses.replace(
    arm_reach.task,
    agent=dataclasses.replace(arm_reach.task.agent, conditions=_train, camera=CameraConfig(height=48, width=48)),
    samples_per_condition=5,
    test_conditions=_test,
)

algorithms = {
    # arm_reach_mdgps's MDGPS settings; only the policy differs.
    "mdgps": dataclasses.replace(
        arm_reach_mdgps.algorithms["mdgps"],
        policy=GlobalPolicyConfig(
            network=NetworkConfig(kind="visuomotor", conv_channels=(16, 16, 16), kernel_size=3, first_stride=2,
                                  num_kp=None, hidden=(128, 128)),
            observed_state=("joint_pos", "joint_vel"),
            sstep=SStepConfig(learning_rate=1e-3, batch_size=64, iterations=1000, num_threads=1),
        ),
    ),
}
