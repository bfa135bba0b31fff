"""The motion reference ``(x_r, ẋ_r, ẍ_r)`` a run follows, in joint space.

:mod:`.kinds` holds the reference kinds (hold, sinusoid, quintic, csv,
cartesian-circle) and the ``cases`` config section; :mod:`.sample_kernels` their
compiled per-time formulas; :mod:`.choice` which reference ``stoftsmc run``
follows (a case, a trajectory file, or hold).
"""
