"""Thresholds and event names shared by the analyses and the figures.

A module without JAX: the figure process (`_app.figure_process`) imports what it
needs from here, so that drawing never loads JAX.
"""

# Growth (GROWTH_TOL) and imaginary-part (IMAG_TOL) thresholds, in time scaled by
# omega_11. Near a flutter onset (a collision) Re(lambda)/omega_11 grows like c
# sqrt(V/V_f - 1) with c ~ 1 for the seed, while round-off at the double eigenvalue
# is ~sqrt(eps) ~ 1e-8: a threshold of 1e-6 separates the two and puts the located
# onset within (1e-6 / c)^2 ~ 1e-12 relative of the true one. At a generic Hopf
# point (damped models) Re grows linearly, so the located onset is biased by 1e-6
# omega_11 / (dRe/dlnV), measured 1e-7 to 2e-7 relative for piston theory:
# critical_points refines every transition by Newton.
GROWTH_TOL = 1e-6
IMAG_TOL = 1e-7

ONSET_KINDS = ("coupled_mode_flutter", "coalescence_flutter", "hopf")
"""Oscillatory onsets: the events that start a flutter (or Hopf) interval."""
