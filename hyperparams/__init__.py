"""The hyperparameter files, ``hyperparams/<task>.py``, and what several of them share."""


def visuomotor_policy(world_points: str, pretrain_iterations: int, convergence=None):
    """The image policy of arm_reach_vision and peg_insert_vision, a ``GlobalPolicyConfig``.

    A conv net with a spatial-softmax layer (three 16-channel 3×3 convolutions, 16 keypoints) that
    sees the camera image, the joint angles and velocities, the end-effector points' velocities and
    their world positions, first estimates the end-effector points relative to the goal
    (``predicted_state``) and acts on that estimate and the observed state through (128, 128) layers.
    The S-step (1000 steps on 1 torch thread) also regresses the estimate on 2000 random scenes, after
    ``pretrain_iterations`` steps of pretraining on them at the first S-step.

    Args:
        world_points: the state slice with the tracked points' world positions (``ee_world_points``,
            ``peg_points``).
        pretrain_iterations: the pretraining steps on the scenes.
        convergence: an ``SStepConvergence`` that ends each S-step once its held-out loss stops
            falling (1000 steps at the most), or None for 1000 steps every time.
    """
    from gps.algorithms.global_policy import GlobalPolicyConfig
    from gps.policy_opt.networks import NetworkConfig
    from gps.policy_opt.trainer import SStepConfig

    return GlobalPolicyConfig(
        network=NetworkConfig(kind="visuomotor", conv_channels=(16, 16, 16), hidden=(128, 128)),
        observed_state=("joint_pos", "joint_vel", "ee_point_vel", world_points),
        predicted_state=("ee_points",),
        scenes=2000,
        sstep=SStepConfig(iterations=1000, num_threads=1, pretrain_iterations=pretrain_iterations,
                          convergence=convergence),
    )
