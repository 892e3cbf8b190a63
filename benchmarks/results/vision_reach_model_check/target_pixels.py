"""Per held-out condition of an arm_reach_vision run: how many pixels of the 48x48 policy image show the
red target along one noiseless episode (0: the arm hides it).

    python target_pixels.py RUN
"""
import sys, numpy as np, gps
from agents.gym_env import GPSTaskEnv
run = gps.load_run(sys.argv[1]); cfg = run.config
env = GPSTaskEnv(hyperparams=cfg.task_name, task_config=cfg.task, algorithm=cfg.algorithm_name, conditions="test")
policy = run.policy()
for c in range(env.agent.n_conditions):
    obs, _ = env.reset(options={"condition": c}); counts = []
    for t in range(env.agent.T):
        im = obs["image"].astype(int)
        counts.append(int(((im[0] > 150) & (im[1] < 90) & (im[2] < 90)).sum()))
        obs, _, _, _, info = env.step(policy.predict(obs))
    counts = np.array(counts)
    print(c, 'red pixels: t0 %d, min %d (t=%d), last %d' % (counts[0], counts.min(), counts.argmin(), counts[-1]))
