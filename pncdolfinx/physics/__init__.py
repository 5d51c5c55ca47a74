"""UFL only: PML stretches, SH and plane-strain forms, stresses, Poynting flux, sources.

Conventions (one place): time dependence e^{+i omega t}; non-dimensional units (a = 1,
mu = 1, rho = 1, c_t = 1, stress in mu); PML stretch s_j = 1 - i sigma_j/omega with
sigma_j proportional to omega (frequency-scaled), i.e. s_j = 1 - i alpha (d_j/L_j)^n, so the
stiffness and mass operators do not depend on the frequency. Complex coefficients sit on the
trial side of every form, so the assembled operators are complex-symmetric.
"""
