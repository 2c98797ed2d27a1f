"""A frozen copy of the bundled autopilot (package ``autopilot``) as it was before its per-period
step was made faster (issue 9): the second implementation tests/test_autopilot_speed_equivalence.py
checks the optimised one against, on recorded inputs.  Copied unchanged from commit 52f4950 (only
this docstring added); do not edit except to follow a change of the control law, the estimator or
the messages themselves.  The modules the speed work did not touch (flight, geo, guidance, modes,
schedule) are not copied: the reference imports them from ``autopilot``, so both sides share them."""
