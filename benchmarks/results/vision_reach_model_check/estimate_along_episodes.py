"""Per held-out condition of an arm_reach_vision run: one noiseless episode through gps.load_run, and the
error of the policy's estimate of the tool centre point relative to the target along it (cm).

    python estimate_along_episodes.py RUN
"""
import sys, numpy as np, torch, gps
from agents.gym_env import GPSTaskEnv
run = gps.load_run(sys.argv[1]); cfg = run.config
env = GPSTaskEnv(hyperparams=cfg.task_name, task_config=cfg.task, algorithm=cfg.algorithm_name, conditions="test")
policy = run.policy(); gp = policy.global_policy; net = gp.model.network
layout = env.agent.layout; sl = layout["ee_points"]
mean = net.predicted_mean.numpy(); std = net.predicted_std.numpy()
for c in range(env.agent.n_conditions):
    obs, _ = env.reset(options={"condition": c}); errs = []
    for t in range(env.agent.T):
        with torch.inference_mode():
            s = gp.model.normalize(torch.as_tensor(obs["state"][None], dtype=torch.float32))
            est = net.predict(torch.from_numpy(obs["image"][None]), s).numpy()[0] * std + mean
        true = env._x[sl]
        errs.append(np.linalg.norm(est[:3] - true[:3]))
        obs, _, _, _, info = env.step(policy.predict(obs))
    errs = np.array(errs)
    print(c, np.round(env.agent.config.conditions[c].target, 3), 'final %.1f cm' % (100*info['final_distance']),
          'estimate error cm: start %.1f  mean %.1f  last10 %.1f  max %.1f (t=%d)' % (100*errs[0], 100*errs.mean(), 100*errs[-10:].mean(), 100*errs.max(), errs.argmax()))
