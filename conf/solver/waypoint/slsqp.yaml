name: slsqp
ftol: 1.0e-7
max_iter: 100
feas_tol: 1.0e-4
