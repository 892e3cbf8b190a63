import pickle, numpy as np, dataclasses
from gps.traj_opt.model_check import model_spread_ratio
d = pickle.load(open('cstep2.pkl','rb'))
solver = d['solver']
for i in [0, 12, 15, 1]:
    ref = d['reference'][i]; X = d['X'][i]
    print('cond', i, 'samples', X.shape)
    for level in [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1]:
        dyn = d['joints'][i].dynamics(level)
        r_ref = model_spread_ratio(dyn, ref, X)
        res = solver.solve([dyn], [d['cost'][i]], [ref], d['kl_target'][i:i+1], d['eta_init'][i:i+1])
        print(f'   ridge {level:g}: spread(reference)/samples {r_ref:.3g}  eta {res.eta[0]:.3g} kl {res.kl[0]:.3g}')
