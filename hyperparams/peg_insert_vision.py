"""Hyperparameters of peg_insert_vision: MDGPS distils the peg insertion into a visuomotor (image) policy.

The arm, the costs, the 8 training holes and the local controllers are peg_insert_mdgps's; the 8
held-out holes (``gps eval --conditions test``) are peg_insert's. Every hole stands on the table
plane (its bottom at z = 0.2 m), so its position in the image of the one fixed camera determines it.

What each part sees: the local controllers (C-step) use the full state — joint angles and velocities
and the two peg points relative to the hole's bottom, and their velocities. The global policy sees
ONLY the 48×48 RGB image of the fixed ``workspace`` camera and the joint angles and velocities; the
hole reaches it only through the image (a conv net with a spatial-softmax layer, whose keypoints
must find the green blocks around the bore on the brown table). At 48×48 the blocks are a 3–4 pixel
green patch in every training and held-out condition, and neither the hand nor the peg covers it at
the start (the peg is upright above the hole and the camera looks down 40° from the front right).

The network and S-step are arm_reach_vision's (three 16-channel 3×3 convolutions, the first with
stride 2, 16 keypoints, a (128, 128) head, batch 64, 1000 gradient steps per iteration on one torch
thread); the rest of MDGPS is peg_insert_mdgps's.
Measured (seed 0, 20 iterations, 29 min on a shared 2-core machine, S-step 82 % of it): the noiseless
policy inserts the peg at all 8 training holes from iteration 14 on; ``gps eval --episodes 3``: 62 %
of training and 54 % of held-out episodes, most misses from the perturbed starts, on the rim.
"""

import dataclasses

from agents.camera import CameraConfig
from gps.algorithms.global_policy import GlobalPolicyConfig
from gps.policy_opt.networks import NetworkConfig
from gps.policy_opt.trainer import SStepConfig
from hyperparams import peg_insert_mdgps

task = dataclasses.replace(
    peg_insert_mdgps.task,
    agent=dataclasses.replace(peg_insert_mdgps.task.agent, camera=CameraConfig(height=48, width=48)),
)

algorithms = {
    # peg_insert_mdgps's MDGPS settings; only the policy differs.
    "mdgps": dataclasses.replace(
        peg_insert_mdgps.algorithms["mdgps"],
        policy=GlobalPolicyConfig(
            network=NetworkConfig(kind="visuomotor", conv_channels=(16, 16, 16), kernel_size=3, first_stride=2,
                                  num_kp=None, hidden=(128, 128)),
            observed_state=("joint_pos", "joint_vel"),
            predicted_state=("ee_points", "ee_point_vel"),
            scenes=2000,
            sstep=SStepConfig(learning_rate=1e-3, batch_size=64, iterations=1000, num_threads=1,
                              scene_batch_size=32, pretrain_iterations=2000),
        ),
    ),
}
