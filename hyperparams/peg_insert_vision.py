"""Hyperparameters of peg_insert_vision: MDGPS distils the peg insertion into a visuomotor (image) policy.

The arm, the costs, the 8 training holes and the local controllers are peg_insert_mdgps's; each hole
is trained from two starts (its own and one perturbed, so 16 conditions); the 8 held-out holes
(``gps eval --conditions test``) are peg_insert's. Every hole stands on the table plane (its bottom
at z = 0.2 m), so its position in the image of the one fixed camera determines it.

What each part sees: the local controllers (C-step) use the full state — joint angles and velocities
and the two peg points relative to the hole's bottom, and their velocities. The global policy sees
the 48×48 RGB image of the fixed ``workspace`` camera, the joint angles and velocities, and what the
arm's own kinematics makes of them: the peg points' world positions (``peg_points``, read because
``world_points`` is on) and velocities (the hole is fixed, so ``ee_point_vel`` is that velocity). It
never sees the hole's position or the peg relative to it; the hole reaches it only through the
image. The camera frames the table where holes go, so a hole's green blocks are a 5–6 pixel patch,
and neither the hand nor the peg covers it at the start (the camera looks down 40° from the front right).

The network is arm_reach_vision's conv net with a spatial-softmax layer (three 16-channel 3×3
convolutions, the first with stride 2, 16 keypoints, (128, 128) layers), with one change: it first
estimates the peg points relative to the hole (``predicted_state``) from the keypoints and its
observed state — an MLP plus a linear map of the observed state, so the estimate is the peg's world
position, carried exactly, minus where the image puts the hole — and its head acts on that estimate
and the observed state only. Trained on the 8 holes alone, a head on the keypoints tells the training
holes apart rather than locating the hole: an offline regression of the hole's position from such
images misses held-out holes by 39 mm (median), and by 7 mm once 192 random hole positions are in its
training set (benchmarks/bench_hole_localisation.py, the unframed camera). So the estimate is also
regressed, at every S-step, on 2000 scenes with the hole anywhere on the table and the peg above or
in it (``PegTask.random_scenes``: images and states, no rollouts — the simulated counterpart of the
labelled pose images with which Levine et al. (2016) pretrain their visual features), after 2000
steps of pretraining on them at the first S-step. On held-out scenes this estimate misses the tip's
position relative to the hole by 2.5 mm (median; 4 mm of clearance each side); with the camera
framing the whole arm, by 4.7 mm, and there by 8.5 mm without the linear path and 9.4 mm from the
joints alone (benchmarks/bench_peg_estimate.py, ``--whole-arm-camera`` for the latter three).
"""

import dataclasses

from agents.camera import CameraConfig
from agents.panda.agent import choose_conditions
from hyperparams import peg_insert_mdgps, visuomotor_policy

#: Each hole is trained from two starts: peg_insert_mdgps's, and one with the joints perturbed by
#: N(0, 0.02²) rad (seeded), as ``gps eval`` perturbs its second and later episodes.
CONDITIONS = choose_conditions(peg_insert_mdgps.task.agent.conditions, (), "train", episodes=2, seed=1,
                               initial_joint_noise=0.02)

#: The fixed camera keeps the default's position (front right, looking down 40°) but frames the
#: table where holes go (``scene_holes``: its corners 2–4 pixels inside the 48×48 image) instead of
#: the whole arm: a hole's green blocks are a 5–6 pixel patch instead of 3–4.
CAMERA_LOOKAT = (0.53, -0.04, 0.25)
CAMERA_FOVY = 30.0

task = dataclasses.replace(
    peg_insert_mdgps.task,
    agent=dataclasses.replace(peg_insert_mdgps.task.agent, conditions=CONDITIONS,
                              camera=CameraConfig(height=48, width=48), world_points=True,
                              camera_lookat=CAMERA_LOOKAT, camera_fovy=CAMERA_FOVY),
)

algorithms = {
    # peg_insert_mdgps's MDGPS settings; only the policy differs.
    "mdgps": dataclasses.replace(
        peg_insert_mdgps.algorithms["mdgps"],
        policy=visuomotor_policy(world_points="peg_points", pretrain_iterations=2000),
    ),
}
