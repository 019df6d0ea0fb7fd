# Found through the goc_framework.configs entry point (Hydra search path).
name: auglag
rho: 50.0
max_outer: 20
tol: 1.0e-6
