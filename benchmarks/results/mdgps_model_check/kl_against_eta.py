import pickle, numpy as np
d = pickle.load(open('cstep2.pkl','rb'))
solver = d['solver']
import dataclasses
print('target', d['kl_target'][:3], 'eta_init', d['eta_init'][:3], 'eta', d['eta'][:3])
for i in [0, 1, 2, 15]:
    ref = d['reference'][i]; dyn = d['dynamics'][i]
    ev = np.linalg.eigvalsh(ref.cov)
    print(f'cond {i}: ref cov eig min {ev.min():.3g} max {ev.max():.3g}; |K| max {np.abs(ref.K).max():.3g}; |k| max {np.abs(ref.k).max():.3g}')
    dX = dyn.F.shape[1]
    A = dyn.F[:, :, :dX]
    rho = [np.abs(np.linalg.eigvals(A[t])).max() for t in range(A.shape[0]-1)]
    # closed loop under reference
    B = dyn.F[:, :, dX:]
    rho_cl = [np.abs(np.linalg.eigvals(A[t] + B[t] @ ref.K[t])).max() for t in range(A.shape[0]-1)]
    print(f'   open-loop rho max {max(rho):.3g}, closed-loop rho max {max(rho_cl):.3g} median {np.median(rho_cl):.3g}; dyn cov eig max {np.linalg.eigvalsh(dyn.cov[:-1]).max():.3g}')
    for eta in [1e-1, 1, 10, 1e2, 1e3, 1e4, 5.4e4, 1e5]:
        r = dataclasses.replace(solver, max_iterations=1).solve([dyn], [d['cost'][i]], [ref], np.array([1e30]), np.array([eta]))
        print(f'   eta {eta:8.3g}: KL {r.kl[0]:.4g}  kept {r.kept_reference}')
