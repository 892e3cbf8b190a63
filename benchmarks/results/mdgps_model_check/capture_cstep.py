"""Resume seed 4 to iteration 1; keep each condition's joint fit, samples and the C-step's inputs."""
import pickle, sys
import numpy as np
from gps.traj_opt import dual
from gps.algorithms import local_controllers as lc
from gps import cli
joints, Xs = [], []
orig_fit_joint = lc.fit_joint
def fit_joint(X, U, prior, **kw):
    j = orig_fit_joint(X, U, prior, **kw); joints.append(j); Xs.append(np.asarray(X)); return j
lc.fit_joint = fit_joint
original = dual.KLConstrainedLQR.solve
def solve(self, dynamics, cost, reference, kl_target, eta_init):
    result = original(self, dynamics, cost, reference, kl_target, eta_init)
    with open('cstep2.pkl', 'wb') as f:
        pickle.dump(dict(solver=self, dynamics=list(dynamics), cost=list(cost), reference=list(reference),
                         kl_target=np.asarray(kl_target), eta_init=np.asarray(eta_init), eta=result.eta,
                         kl=result.kl, joints=joints[-len(dynamics):], X=Xs[-len(dynamics):]), f)
    return result
dual.KLConstrainedLQR.solve = solve
sys.exit(cli.main(sys.argv[1:]))
