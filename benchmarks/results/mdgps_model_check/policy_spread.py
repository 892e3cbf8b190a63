import pickle, numpy as np
from gps.traj_opt.batch import ControllerBatch, DynamicsBatch
from gps.traj_opt.forward import forward_pass
d = pickle.load(open('cstep2.pkl','rb'))
for i in range(16):
    ref = d['reference'][i]; dyn = d['dynamics'][i]
    dX = dyn.F.shape[1]
    m = forward_pass(DynamicsBatch.stack([dyn]), ControllerBatch.stack([ref]))
    tr = np.trace(m.cov[0,:,:dX,:dX], axis1=-2, axis2=-1)
    print(i, f'eta {d["eta"][i]:9.3g}  state var trace under reference: t0 {tr[0]:.3g} mid {tr[len(tr)//2]:.3g} max {tr.max():.3g} at t={tr.argmax()}  mean|x| max {np.abs(m.mean[0,:,:dX]).max():.3g}')
